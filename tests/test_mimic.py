"""Mimic joints: on the base->tip chain, or mimicking a chain joint, they raise UnsupportedJoint on every entry
point (a URDF path, a Pinocchio model built with or without mimic=True, `Solver`, `morphik solve`); mimic joints
elsewhere (gripper fingers) are fine.

The test robot is a 9-joint serial arm j1..j9 (links l0..l9, frame 'tool' on l9) where
- j2 mimics j1 (a mimic joint on the chain from the root),
- 'probe_joint' on a branch off l5 mimics j9 (a mimic joint off the chain whose leader is on it),
- 'finger_b' mimics 'finger_a', both on l9 (a gripper: off every chain here).
"""
import numpy as np
import pinocchio as pin
import pytest
import torch

from morphik import Chain, UnsupportedJoint, robots
from morphik.pinocchio_import import chain_from_pinocchio, import_chain, model_mimic_joints, urdf_mimic_joints

LIMIT = '<limit lower="-2" upper="2" effort="1" velocity="1"/>'
AXES = ["0 0 1", "0 1 0", "0 0 1", "0 1 0", "0 0 1", "0 1 0", "0 0 1", "1 0 0", "0 0 1"]


def mimic_arm_urdf() -> str:
    links = "".join(f'<link name="l{k}"/>' for k in range(10))
    joints = []
    for k in range(1, 10):
        mimic = '<mimic joint="j1" multiplier="-1.5" offset="0.2"/>' if k == 2 else ""
        joints.append(f'<joint name="j{k}" type="revolute"><parent link="l{k - 1}"/><child link="l{k}"/>'
                      f'<origin xyz="0.03 0.01 0.12" rpy="0.1 0 0"/><axis xyz="{AXES[k - 1]}"/>{LIMIT}{mimic}</joint>')
    extra = f"""
  <link name="tool"/><link name="probe"/><link name="finger_a_link"/><link name="finger_b_link"/>
  <joint name="tool_joint" type="fixed"><parent link="l9"/><child link="tool"/><origin xyz="0 0 0.1"/></joint>
  <joint name="probe_joint" type="revolute"><parent link="l5"/><child link="probe"/><origin xyz="0.1 0 0"/>
    <axis xyz="0 1 0"/>{LIMIT}<mimic joint="j9" multiplier="1" offset="0"/></joint>
  <joint name="finger_a" type="revolute"><parent link="l9"/><child link="finger_a_link"/><origin xyz="0 0.02 0.05"/>
    <axis xyz="1 0 0"/>{LIMIT}</joint>
  <joint name="finger_b" type="revolute"><parent link="l9"/><child link="finger_b_link"/><origin xyz="0 -0.02 0.05"/>
    <axis xyz="1 0 0"/>{LIMIT}<mimic joint="finger_a" multiplier="-1" offset="0"/></joint>
"""
    return f'<?xml version="1.0"?>\n<robot name="mimic_arm">\n  {links}\n  ' + "\n  ".join(joints) + extra + "</robot>\n"


@pytest.fixture(scope="module")
def urdf(tmp_path_factory):
    path = tmp_path_factory.mktemp("mimic") / "mimic_arm.urdf"
    path.write_text(mimic_arm_urdf())
    return str(path)


ON_CHAIN = dict(tip="tool", base=None)  # j1..j9: j2 is a mimic joint
LEADER_ON_CHAIN = dict(tip="tool", base="l2")  # j3..j9: probe_joint mimics j9
FINE = dict(tip="l8", base="l2")  # j3..j8: fingers and probe are off the chain, their leaders too


def tiny_net():
    from morphik.model import ModelConfig, MorphIK

    torch.manual_seed(0)
    return MorphIK(ModelConfig.tiny()).eval()


def test_urdf_and_model_mimic_maps(urdf):
    """The URDF's <mimic> tags and a mimic=True model both give {follower: leader}; a mimic=False model none."""
    want = {"j2": "j1", "probe_joint": "j9", "finger_b": "finger_a"}
    assert urdf_mimic_joints(urdf) == want
    assert model_mimic_joints(pin.buildModelFromUrdf(urdf, mimic=True)) == want
    assert model_mimic_joints(pin.buildModelFromUrdf(urdf)) == {}  # mimic=False cannot carry it


def _models(urdf):
    """Every way in: the path, a mimic=True model, a mimic=False model with the URDF's mimic map."""
    return {
        "Chain.from_urdf": lambda tip, base: Chain.from_urdf(urdf, tip=tip, base=base),
        "import_chain(path)": lambda tip, base: import_chain(urdf, tip, base, dof=(1, 9))[1],
        "from_pinocchio(mimic=True)": lambda tip, base: Chain.from_pinocchio(
            pin.buildModelFromUrdf(urdf, mimic=True), tip=tip, base=base),
        "import_chain(mimic=True model)": lambda tip, base: import_chain(
            pin.buildModelFromUrdf(urdf, mimic=True), tip, base, dof=(1, 9))[1],
        "from_pinocchio(mimic=False, mimic_joints)": lambda tip, base: Chain.from_pinocchio(
            pin.buildModelFromUrdf(urdf), tip=tip, base=base, mimic_joints=urdf_mimic_joints(urdf)),
    }


@pytest.mark.parametrize("entry", list(_models("x")))
def test_mimic_joint_on_the_chain(urdf, entry):
    """A mimic joint on the chain raises UnsupportedJoint naming it and its leader, in one line."""
    with pytest.raises(UnsupportedJoint, match=r"joint 'j2' \(mimic of 'j1'\)") as exc:
        _models(urdf)[entry](**ON_CHAIN)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("entry", list(_models("x")))
def test_mimic_joint_whose_leader_is_on_the_chain(urdf, entry):
    """A mimic joint off the chain whose leader is a chain joint raises UnsupportedJoint naming both."""
    with pytest.raises(UnsupportedJoint, match=r"'probe_joint' mimics chain joint 'j9'") as exc:
        _models(urdf)[entry](**LEADER_ON_CHAIN)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("entry", list(_models("x")))
def test_mimic_joints_off_the_chain_are_fine(urdf, entry):
    """Mimic joints whose follower and leader are both off the chain do not matter."""
    chain = _models(urdf)[entry](**FINE)
    assert chain.joint_names == [f"j{k}" for k in range(3, 9)]


def test_mimic_true_model_maps_q_and_fk(urdf):
    """With mimic=True (mimic joints have no q of their own), the chain's q map and FK still match Pinocchio."""
    model = pin.buildModelFromUrdf(urdf, mimic=True)
    data = model.createData()
    chain = chain_from_pinocchio(model, **FINE)
    th = chain.random_q(10, np.random.default_rng(0))
    q = chain.to_pinocchio_q(th)
    assert q.shape == (10, model.nq)
    np.testing.assert_allclose(chain.from_pinocchio_q(q), th, atol=1e-15)
    b, t = model.getFrameId(FINE["base"]), model.getFrameId(FINE["tip"])
    for k in range(10):
        pin.framesForwardKinematics(model, data, q[k])
        np.testing.assert_allclose(chain.fk(th[k])[0], data.oMf[b].actInv(data.oMf[t]).homogeneous, atol=1e-12)


def test_mimic_on_chain_through_a_plain_model_is_caught_by_the_path():
    """The panda's finger mimic joint is off the arm chain: fine from a path and from a mimic=True model."""
    e = robots.get("panda")
    assert import_chain(e.urdf, e.tip, e.base)[1].n == 7
    assert Chain.from_pinocchio(pin.buildModelFromUrdf(e.urdf, mimic=True), tip=e.tip, base=e.base).n == 7


# Solver and `morphik solve`: they run import_chain ------------------------------------------------------
@pytest.mark.parametrize("case, culprit", [(ON_CHAIN, "'j2'"), (LEADER_ON_CHAIN, "'probe_joint'")])
def test_solver_rejects_mimic_joints(urdf, case, culprit):
    """Solver(path) and Solver(mimic=True model) raise UnsupportedJoint; today a path is solved as free joints."""
    from morphik import Solver

    net = tiny_net()
    for model in (urdf, pin.buildModelFromUrdf(urdf, mimic=True)):
        with pytest.raises(UnsupportedJoint, match=culprit):
            Solver(model, tip=case["tip"], base=case["base"], checkpoint=net)


def test_solver_accepts_mimic_joints_off_the_chain(urdf):
    """Solver(path) on the 6-joint chain with every mimic joint off it works, from the path and a mimic=True model."""
    from morphik import Solver

    net = tiny_net()
    for model in (urdf, pin.buildModelFromUrdf(urdf, mimic=True)):
        assert Solver(model, tip=FINE["tip"], base=FINE["base"], checkpoint=net).chain.n == 6


def test_cli_solve_rejects_mimic_joints(urdf, capsys):
    """`morphik solve` on a chain with a mimic joint prints one UnsupportedJoint line and exits 2."""
    from morphik import cli

    argv = ["solve", "--urdf", urdf, "--tip", "tool", "--xyz", "0.1", "0.1", "0.8", "--quat", "0", "0", "0", "1",
            "--samples", "2", "--explore", "2", "--seed", "0"]
    assert cli.main(argv) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("morphik: error")]
    assert len(err) == 1 and "UnsupportedJoint" in err[0] and "'j2'" in err[0]
