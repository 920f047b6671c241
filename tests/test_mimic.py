"""Mimic joints: on the base->tip chain, or mimicking a chain joint, they raise UnsupportedJoint on every entry
point of the import layer (a URDF path, a Pinocchio model built with or without mimic=True, `import_chain`, which
`Solver` and `morphik solve` run: tests/test_entry_points.py); mimic joints elsewhere (gripper fingers) are fine.

The test robot is a 9-joint serial arm j1..j9 (links l0..l9, frame 'tool' on l9) where
- j2 mimics j1 (a mimic joint on the chain from the root),
- 'probe_joint' on a branch off l5 mimics j9 (a mimic joint off the chain whose leader is on it),
- 'finger_b' mimics 'finger_a', both on l9 (a gripper: off every chain here).
"""
import numpy as np
import pinocchio as pin
import pytest

from morphik import Chain, UnsupportedJoint
from morphik.robots import real as robots
from morphik.robot.importers import chain_from_pinocchio, import_chain
from morphik.robot.pinocchio import model_mimic_joints, urdf_mimic_joints
from urdf_samples import FINE, LEADER_ON_CHAIN, ON_CHAIN, mimic_arm_urdf


@pytest.fixture(scope="module")
def urdf(tmp_path_factory):
    path = tmp_path_factory.mktemp("mimic") / "mimic_arm.urdf"
    path.write_text(mimic_arm_urdf())
    return str(path)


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


def test_panda_fingers_are_fine():
    """The panda's finger mimic joint is off the arm chain: fine from a path and from a mimic=True model."""
    e = robots.get("panda")
    assert import_chain(e.urdf, e.tip, e.base)[1].n == 7
    assert Chain.from_pinocchio(pin.buildModelFromUrdf(e.urdf, mimic=True), tip=e.tip, base=e.base).n == 7
