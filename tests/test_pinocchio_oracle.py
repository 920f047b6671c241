"""Oracle tests: imported chains against Pinocchio on every real 6- to 9-DoF chain we have.

The robots are the catalogue (example-robot-data arms and torso chains, the wrist composites, and
../shared/robots when present) plus a few mirror-image arms that only this test uses. Each URDF is loaded once.
"""
import functools
import os
import tempfile
import zlib

import numpy as np
import pinocchio as pin
import pytest

from morphik import Chain
from morphik.robots import real as robots
from morphik.robot.importers import chain_from_pinocchio

TOL = 1e-10
N_CONFIGS = 100

# right arms and other variants of example-robot-data, in addition to the catalogue: (name, urdf, base, tip)
EXTRA = [
    ("baxter_right_arm", "baxter_description/urdf/baxter.urdf", "right_arm_mount", "right_gripper"),
    ("talos_right_arm", "talos_data/robots/talos_reduced.urdf", "torso_2_link", "arm_right_7_link"),
    ("talos_torso_right_arm", "talos_data/robots/talos_reduced.urdf", "base_link", "arm_right_7_link"),
    ("tiago_dual_right_arm", "tiago_description/robots/tiago_dual.urdf", "torso_lift_link", "arm_right_tool_link"),
    ("tiago_pro_right_arm", "tiago_pro_description/robots/tiago_pro.urdf", "torso_lift_link", "arm_right_tool_link"),
    ("pr2_right_arm", "pr2_description/urdf/pr2.urdf", "torso_lift_link", "r_gripper_tool_frame"),
    ("icub_right_arm", "icub_description/robots/icub_reduced.urdf", "chest", "r_hand"),
    ("g1_waist_right_arm", "g1_description/urdf/g1_29dof_rev_1_0.urdf", "waist_yaw_link", "right_wrist_yaw_link"),
    ("romeo_trunk_right_arm", "romeo_description/urdf/romeo.urdf", "body", "r_wrist"),
    ("ur5_gripper", "ur_description/urdf/ur5_gripper.urdf", "base_link", "tool0"),
    ("panda_collision", "panda_description/urdf/panda_collision.urdf", "panda_link0", "panda_hand_tcp"),
]


@functools.lru_cache(maxsize=None)
def _cases():
    cases = {e.name: e for e in robots.catalogue()}
    root = robots.example_robot_data_dir()
    for name, rel, base, tip in EXTRA:
        if (root / rel).is_file():
            cases[name] = robots.RobotEntry(name, 0, "test", base, tip, _urdf=str(root / rel))
    return cases


NAMES = list(_cases())
MANIFEST = [n for n, e in _cases().items() if e.reference_fk]


@functools.lru_cache(maxsize=None)
def loaded(name):
    """(entry, full model, chain, base frame id, tip frame id), once per robot."""
    e = _cases()[name]
    model = e.pinocchio_model()
    chain = e.chain() if e.source != "test" else Chain.from_urdf(e.urdf, tip=e.tip, base=e.base)
    return e, model, chain, model.getFrameId(e.base), model.getFrameId(e.tip)


def pin_pose_and_jacobian(model, data, q, base_id, tip_id, chain):
    """Pinocchio's tip pose in the base frame and its LOCAL_WORLD_ALIGNED Jacobian rotated into the base frame."""
    pin.framesForwardKinematics(model, data, q)
    oMb, oMt = data.oMf[base_id], data.oMf[tip_id]
    pin.computeJointJacobians(model, data, q)
    J = pin.getFrameJacobian(model, data, tip_id, pin.LOCAL_WORLD_ALIGNED)[:, chain.pinocchio_map.idx_v]
    Rb = oMb.rotation
    return oMb.actInv(oMt).homogeneous, np.vstack([Rb.T @ J[:3], Rb.T @ J[3:]])


@pytest.mark.parametrize("name", NAMES)
def test_fk_and_jacobian_match_pinocchio(name):
    """fk and jacobian equal Pinocchio's base->tip pose and LOCAL_WORLD_ALIGNED frame Jacobian at 100 random in-limit configurations."""
    e, model, chain, b, t = loaded(name)
    assert 1 <= chain.n and (e.dof == 0 or chain.n == e.dof)
    th = chain.random_q(N_CONFIGS, np.random.default_rng(zlib.crc32(name.encode())))
    T, J = chain.fk(th), chain.jacobian(th)
    T2, J2 = chain.fk_jacobian(th)
    Q = chain.to_pinocchio_q(th)
    data = model.createData()
    for k in range(N_CONFIGS):
        Tp, Jp = pin_pose_and_jacobian(model, data, Q[k], b, t, chain)
        np.testing.assert_allclose(T[k], Tp, rtol=0, atol=TOL)
        np.testing.assert_allclose(J[k], Jp, rtol=0, atol=TOL)
    np.testing.assert_array_equal(T, T2)
    np.testing.assert_array_equal(J, J2)


@pytest.mark.parametrize("name", NAMES)
def test_q_mappings_round_trip(name):
    """from_pinocchio_q(to_pinocchio_q(q)) == q, the reverse on Pinocchio configurations, and off-chain joints stay at q_ref."""
    e, model, chain, b, t = loaded(name)
    pmap = chain.pinocchio_map
    rng = np.random.default_rng(1)
    th = chain.random_q(50, rng)
    Q = chain.to_pinocchio_q(th)
    assert Q.shape == (50, model.nq)
    np.testing.assert_allclose(chain.from_pinocchio_q(Q), th, rtol=0, atol=1e-12)
    np.testing.assert_allclose(chain.to_pinocchio_q(chain.from_pinocchio_q(Q)), Q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(chain.from_pinocchio_q(Q[0]), th[:1], rtol=0, atol=1e-12)  # a single (nq,) vector
    on_chain = np.zeros(model.nq, dtype=bool)
    on_chain[pmap.idx_q] = True
    on_chain[pmap.idx_q[pmap.continuous] + 1] = True
    np.testing.assert_array_equal(Q[:, ~on_chain], np.broadcast_to(pin.neutral(model)[~on_chain], Q[:, ~on_chain].shape))
    for k in range(5):  # every Pinocchio configuration is valid (unit cos/sin pairs)
        assert pin.isNormalized(model, Q[k])
    assert chain.joint_names == [model.names[int(j)] for j in pmap.joint_ids]
    if e.chain_joints:
        assert chain.joint_names == e.chain_joints


@pytest.mark.parametrize("name", NAMES)
def test_zero_is_the_robots_joint_zero(name):
    """fk(0) is the tool pose M and equals Pinocchio with every chain joint at its own zero (continuous at cos 1, sin 0)."""
    e, model, chain, b, t = loaded(name)
    q0 = chain.to_pinocchio_q(np.zeros(chain.n))[0]
    pmap = chain.pinocchio_map
    np.testing.assert_array_equal(q0[pmap.idx_q], np.where(pmap.continuous, 1.0, 0.0))
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    np.testing.assert_allclose(chain.fk(np.zeros(chain.n))[0], chain.M, rtol=0, atol=1e-14)
    np.testing.assert_allclose(chain.M, data.oMf[b].actInv(data.oMf[t]).homogeneous, rtol=0, atol=TOL)
    cont = pmap.continuous
    np.testing.assert_array_equal(chain.lower[cont], -np.pi)
    np.testing.assert_array_equal(chain.upper[cont], np.pi)


@pytest.mark.parametrize("name", MANIFEST)
def test_manifest_reference_fk_reproduced(name):
    """The manifest's reference_fk poses (q in chain order, xyz and quat_xyzw) are reproduced."""
    e, model, chain, b, t = loaded(name)
    for ref in e.reference_fk:
        T = chain.fk(np.array(ref["q"]))[0]
        np.testing.assert_allclose(T[:3, 3], ref["xyz"], rtol=0, atol=2e-9)
        x, y, z, w = ref["quat_xyzw"]
        R = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
        np.testing.assert_allclose(T[:3, :3], R, rtol=0, atol=5e-9)


def test_off_chain_joints_follow_q_ref():
    """With a non-neutral q_ref the chain matches Pinocchio at to_pinocchio_q, whose off-chain entries equal q_ref."""
    rng = np.random.default_rng(2)
    for name in ("pr2_left_arm", "icub_torso_yaw_left_arm", "tiago_arm"):
        e, model, _, b, t = loaded(name)
        q_ref = pin.randomConfiguration(model, np.maximum(model.lowerPositionLimit, -3), np.minimum(model.upperPositionLimit, 3))
        chain = chain_from_pinocchio(model, e.tip, base=e.base, q_ref=q_ref)
        th = chain.random_q(20, rng)
        Q = chain.to_pinocchio_q(th)
        mask = np.ones(model.nq, dtype=bool)
        pm = chain.pinocchio_map
        mask[pm.idx_q] = False
        mask[pm.idx_q[pm.continuous] + 1] = False
        np.testing.assert_array_equal(Q[:, mask], np.broadcast_to(q_ref[mask], Q[:, mask].shape))
        data = model.createData()
        T = chain.fk(th)
        for k in range(len(th)):
            pin.framesForwardKinematics(model, data, Q[k])
            np.testing.assert_allclose(T[k], data.oMf[b].actInv(data.oMf[t]).homogeneous, rtol=0, atol=TOL)


def test_default_base_is_the_model_root():
    """Without a base the chain is expressed in the universe frame and starts at the root joint."""
    e, model, _, b, t = loaded("talos_torso_left_arm")
    chain = Chain.from_pinocchio(model, e.tip)
    data = model.createData()
    th = chain.random_q(10, np.random.default_rng(3))
    for k, q in enumerate(chain.to_pinocchio_q(th)):
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(chain.fk(th[k])[0], data.oMf[t].homogeneous, rtol=0, atol=TOL)


# hand-made URDF: negative and unaligned axes, rpy origins, fixed joints, continuous joints -----------------
URDF = """<?xml version="1.0"?>
<robot name="oddities">
  <link name="world"/><link name="l0"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/>
  <link name="l5"/><link name="l6"/><link name="flange"/><link name="side"/><link name="tool"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="l0"/><origin xyz="0.3 -0.2 0.1" rpy="0.3 -0.5 1.1"/></joint>
  <joint name="j1" type="revolute"><parent link="l0"/><child link="l1"/><origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/><limit lower="-2" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/><origin xyz="0.05 0.1 0" rpy="1.2 0.1 -0.4"/>
    <axis xyz="0 -1 0"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0.3 0 0.01" rpy="0 0.2 0"/>
    <axis xyz="1 1 0"/><limit lower="-1.5" upper="2.5" effort="1" velocity="1"/></joint>
  <joint name="j4" type="continuous"><parent link="l3"/><child link="l4"/><origin xyz="0.2 0.02 0" rpy="0 0 0.7"/>
    <axis xyz="0.2 -0.5 0.8"/></joint>
  <joint name="j5" type="revolute"><parent link="l4"/><child link="l5"/><origin xyz="0 0 0.1" rpy="-0.6 0 0"/>
    <axis xyz="-1 0 0"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="fixed_mid" type="fixed"><parent link="l5"/><child link="l6"/><origin xyz="0.01 0.02 0.03" rpy="0.1 0.2 0.3"/></joint>
  <joint name="j6" type="continuous"><parent link="l6"/><child link="flange"/><origin xyz="0 0.1 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="side_joint" type="revolute"><parent link="l3"/><child link="side"/><origin xyz="0 0.1 0"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="flange"/><child link="tool"/><origin xyz="0 0 0.12" rpy="3.0 0.1 0"/></joint>
</robot>
"""


@pytest.fixture(scope="module")
def odd_urdf():
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "oddities.urdf")
        with open(path, "w") as f:
            f.write(URDF)
        yield path


def _check_against_pinocchio(model, chain, base, tip, n=50, seed=4):
    data = model.createData()
    b, t = model.getFrameId(base) if base else 0, model.getFrameId(tip)
    th = chain.random_q(n, np.random.default_rng(seed))
    T, J = chain.fk_jacobian(th)
    for k, q in enumerate(chain.to_pinocchio_q(th)):
        Tp, Jp = pin_pose_and_jacobian(model, data, q, b, t, chain)
        np.testing.assert_allclose(T[k], Tp, rtol=0, atol=TOL)
        np.testing.assert_allclose(J[k], Jp, rtol=0, atol=TOL)


def test_negative_unaligned_axes_and_offsets(odd_urdf):
    """Negative and unaligned axes, rpy joint placements, fixed joints mid-chain and continuous joints import exactly."""
    model = pin.buildModelFromUrdf(odd_urdf)
    kinds = {model.names[j]: model.joints[j].shortname() for j in range(1, model.njoints)}
    assert kinds["j1"] in ("JointModelRevoluteUnaligned", "JointModelRZ")  # axis 0 0 -1
    assert kinds["j2"].startswith("JointModelRevoluteUnbounded") or kinds["j2"].startswith("JointModelRUB")
    chain = Chain.from_urdf(odd_urdf, tip="tool", base="l0")
    assert chain.joint_names == ["j1", "j2", "j3", "j4", "j5", "j6"]
    np.testing.assert_allclose(chain.w[0], [0, 0, -1], atol=1e-15)  # the URDF axis sign survives
    assert list(chain.pinocchio_map.continuous) == [False, True, False, True, False, True]
    np.testing.assert_array_equal(chain.lower, [-2, -np.pi, -1.5, -np.pi, -0.5, -np.pi])
    _check_against_pinocchio(model, chain, "l0", "tool")


def test_tip_and_base_as_any_frame_type(odd_urdf):
    """Tip and base may be bodies, fixed-joint frames, joint frames or operational frames added to the model."""
    model = pin.buildModelFromUrdf(odd_urdf)
    jid = model.getJointId("j6")
    model.addFrame(pin.Frame("tcp", jid, model.frames[model.getFrameId("tool")].placement *
                             pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.2, 0.3), np.array([0.0, 0.01, 0.05])), pin.FrameType.OP_FRAME))
    types = {model.frames[model.getFrameId(n)].type for n in ("tool_joint", "tcp", "j2", "fixed_mid", "l1", "mount")}
    assert types == {pin.FrameType.FIXED_JOINT, pin.FrameType.OP_FRAME, pin.FrameType.JOINT, pin.FrameType.BODY}
    for base, tip, n in [("mount", "tcp", 6), ("l1", "tool_joint", 5), ("j2", "fixed_mid", 3), (None, "tcp", 6),
                         ("world", "side", 4), ("l0", "j3", 3)]:
        chain = chain_from_pinocchio(model, tip, base=base)
        assert chain.n == n, (base, tip)
        _check_against_pinocchio(model, chain, base, tip, n=20)


def test_one_joint_chain(odd_urdf):
    """A chain of a single joint is accepted (only the Solver restricts the DoF to 6-9)."""
    chain = Chain.from_urdf(odd_urdf, tip="l1", base="l0")
    assert chain.n == 1 and chain.joint_names == ["j1"]
    _check_against_pinocchio(pin.buildModelFromUrdf(odd_urdf), chain, "l0", "l1", n=10)


def test_pose_errors_are_pinocchio_s_own_and_match_the_chain_s():
    """`pose_errors` (the demo's and `morphik precision`'s judge) gives 0 at the chain's own FK of the same
    angles and the chain's errors against moved targets (TALOS: a chain inside a larger model, base not the root)."""
    from morphik.robot.pinocchio import pose_errors

    e = robots.get("talos_torso_left_arm")
    chain = e.chain()
    q = chain.random_q(6, np.random.default_rng(3))
    T = chain.fk(q)
    ep, eo = pose_errors(e.pinocchio_model(), e.tip, e.base, chain.to_pinocchio_q(q), T)
    assert ep.max() < 1e-12 and eo.max() < 1e-10
    T2 = chain.fk(chain.random_q(6, np.random.default_rng(4)))
    ep2, eo2 = pose_errors(e.pinocchio_model(), e.tip, e.base, chain.to_pinocchio_q(q), T2)
    cp, co = chain.pose_error(q, T2)
    assert np.allclose(ep2, cp, atol=1e-10) and np.allclose(eo2, co, atol=1e-9)
