"""Import errors: each bad chain raises its named exception, and the message names the culprit and the choices."""
import functools

import numpy as np
import pinocchio as pin
import pytest

from morphik import Chain, InvalidChain, MorphikError, UnknownFrame, UnsupportedJoint
from morphik.robots import real as robots
from morphik.errors import InvalidURDF, URDFNotFound
from morphik.robot.importers import chain_from_pinocchio, import_chain
from morphik.robot.pinocchio import load_urdf
from urdf_samples import serial_urdf


def erd(rel):
    return str(robots.example_robot_data_dir() / rel)


@functools.lru_cache(maxsize=None)
def model_of(rel):
    return pin.buildModelFromUrdf(erd(rel))


PANDA = "panda_description/urdf/panda.urdf"
TIAGO = "tiago_description/robots/tiago.urdf"
PR2 = "pr2_description/urdf/pr2.urdf"
BAXTER = "baxter_description/urdf/baxter.urdf"


def test_prismatic_joint_in_chain():
    """A prismatic joint inside the chain raises UnsupportedJoint naming the joint, its type and the supported types."""
    with pytest.raises(UnsupportedJoint) as exc:
        Chain.from_urdf(erd(TIAGO), tip="arm_tool_link", base="base_footprint")
    msg = str(exc.value)
    assert "torso_lift_joint" in msg and "prismatic" in msg and "revolute" in msg and "continuous" in msg
    with pytest.raises(UnsupportedJoint, match="torso_lift_joint"):
        Chain.from_pinocchio(model_of(PR2), tip="l_gripper_tool_frame")  # from the root, through the torso lift


def test_prismatic_joints_off_the_chain_are_fine():
    """Prismatic joints off the chain (Panda's fingers, TIAGo's torso upstream of the base) do not matter."""
    assert Chain.from_urdf(erd(PANDA), tip="panda_hand_tcp", base="panda_link0").n == 7
    assert Chain.from_pinocchio(model_of(TIAGO), tip="arm_tool_link", base="torso_lift_link").n == 7


def test_finger_tip_reports_the_finger_joint():
    """A tip on a finger puts the prismatic finger joint into the chain and names it."""
    with pytest.raises(UnsupportedJoint, match="panda_finger_joint1.*prismatic"):
        Chain.from_pinocchio(model_of(PANDA), tip="panda_leftfinger", base="panda_link0")


def _model_with(joint_model, name):
    """universe -> <joint under test> -> revolute 'r' -> frame 'tool'."""
    model = pin.Model()
    j = model.addJoint(0, joint_model, pin.SE3.Identity(), name)
    model.addBodyFrame(f"{name}_body", j, pin.SE3.Identity(), 0)
    r = model.addJoint(j, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.1, 0, 0])), "r")
    model.addBodyFrame("r_body", r, pin.SE3.Identity(), 0)
    model.addFrame(pin.Frame("tool", r, pin.SE3(np.eye(3), np.array([0.2, 0, 0])), pin.FrameType.OP_FRAME))
    return model


@pytest.mark.parametrize("joint_model, kind", [
    (pin.JointModelPX(), "prismatic"), (pin.JointModelPrismaticUnaligned(np.array([0.0, 0.6, 0.8])), "prismatic"),
    (pin.JointModelPlanar(), "planar"), (pin.JointModelSpherical(), "spherical"),
    (pin.JointModelSphericalZYX(), "spherical"), (pin.JointModelFreeFlyer(), "free-flyer"),
    (pin.JointModelTranslation(), "translation"), (pin.JointModelHZ(0.1), "helical"),
])
def test_each_unsupported_kind_is_named(joint_model, kind):
    """Prismatic, planar, spherical, free-flyer, translation and helical chain joints raise UnsupportedJoint with their kind."""
    model = _model_with(joint_model, "bad")
    with pytest.raises(UnsupportedJoint) as exc:
        chain_from_pinocchio(model, "tool")
    assert "'bad'" in str(exc.value) and kind in str(exc.value)
    assert chain_from_pinocchio(model, "tool", base="bad_body").joint_names == ["r"]  # fine upstream of the base


def test_free_flyer_root_needs_a_base():
    """A floating-base model's free-flyer is in the chain from the universe, and off it from a body base."""
    model = pin.buildModelFromUrdf(erd(PANDA), pin.JointModelFreeFlyer())
    with pytest.raises(UnsupportedJoint, match="free-flyer"):
        Chain.from_pinocchio(model, tip="panda_hand_tcp")
    assert Chain.from_pinocchio(model, tip="panda_hand_tcp", base="panda_link0").n == 7


def test_unknown_tip_lists_close_frames():
    """An unknown tip raises UnknownFrame (a KeyError) naming it and listing the closest frame names."""
    with pytest.raises(UnknownFrame) as exc:
        Chain.from_pinocchio(model_of(PANDA), tip="panda_hand_tpc", base="panda_link0")
    msg = str(exc.value)
    assert "'panda_hand_tpc'" in msg and "panda_hand_tcp" in msg and msg.startswith("tip")
    assert isinstance(exc.value, KeyError) and isinstance(exc.value, MorphikError)


def test_unknown_base_lists_close_frames():
    """An unknown base raises UnknownFrame naming it and listing the closest frame names."""
    with pytest.raises(UnknownFrame, match="base frame 'panda_lnk0'.*panda_link0"):
        Chain.from_urdf(erd(PANDA), tip="panda_hand_tcp", base="panda_lnk0")


def test_base_not_an_ancestor_of_the_tip():
    """A base on another branch, or below the tip, raises InvalidChain naming both and the valid bases."""
    with pytest.raises(InvalidChain) as exc:
        Chain.from_pinocchio(model_of(BAXTER), tip="left_gripper", base="right_upper_shoulder")
    msg = str(exc.value)
    assert "right_upper_shoulder" in msg and "left_gripper" in msg and "not an ancestor" in msg and "left_upper_shoulder" in msg
    with pytest.raises(InvalidChain, match="base frame 'panda_link5' is below tip frame 'panda_link3'.*swap"):
        Chain.from_pinocchio(model_of(PANDA), tip="panda_link3", base="panda_link5")


def test_base_on_the_root_body_of_another_branch_is_fine():
    """A base rigidly attached to the root body (Baxter's right arm mount) is a valid base for the left arm."""
    chain = Chain.from_pinocchio(model_of(BAXTER), tip="left_gripper", base="right_arm_mount")
    assert chain.n == 7 and chain.joint_names[0] == "left_s0"


def test_chain_without_joints():
    """Base and tip on the same rigid body (or base == tip) raise InvalidChain."""
    with pytest.raises(InvalidChain, match="no joint between"):
        Chain.from_pinocchio(model_of(PANDA), tip="panda_hand_tcp", base="panda_link7")
    with pytest.raises(InvalidChain, match="tip and base are the same frame 'panda_link3'"):
        Chain.from_pinocchio(model_of(PANDA), tip="panda_link3", base="panda_link3")


def test_bad_configurations_raise_value_error():
    """Wrong shapes and NaN/inf in q mappings or q_ref raise ValueError, never a silent result."""
    model = model_of(PANDA)
    chain = Chain.from_pinocchio(model, tip="panda_hand_tcp", base="panda_link0")
    for bad in (np.zeros(6), np.zeros((2, 8)), np.full(7, np.nan), np.array([0, 0, 0, np.inf, 0, 0, 0])):
        with pytest.raises(ValueError):
            chain.to_pinocchio_q(bad)
    for bad in (np.zeros(7), np.zeros((3, 10)), np.full(model.nq, np.nan)):
        with pytest.raises(ValueError):
            chain.from_pinocchio_q(bad)
    for bad in (np.zeros(3), np.full(model.nq, np.inf)):
        with pytest.raises(ValueError):
            Chain.from_pinocchio(model, tip="panda_hand_tcp", q_ref=bad)


def test_missing_urdf_file(tmp_path):
    """A URDF path that does not exist raises URDFNotFound (a FileNotFoundError and MorphikError) naming it, on
    every path entry point; Pinocchio alone would call it "not a valid URDF model"."""
    missing = str(tmp_path / "no_such_robot.urdf")
    for call in (lambda: Chain.from_urdf(missing, tip="tool0"), lambda: import_chain(missing, "tool0"),
                 lambda: load_urdf(missing)):
        with pytest.raises(URDFNotFound, match="no_such_robot.urdf.*does not exist") as exc:
            call()
        assert isinstance(exc.value, FileNotFoundError) and isinstance(exc.value, MorphikError)
        assert "not a valid URDF" not in str(exc.value) and "\n" not in str(exc.value)


def test_unreadable_urdf_file(tmp_path):
    """A file Pinocchio cannot parse raises InvalidURDF (a ValueError) naming the path, in one line."""
    bad = tmp_path / "broken.urdf"
    bad.write_text('<robot name="x"><link name="a"/>')
    with pytest.raises(InvalidURDF, match="broken.urdf") as exc:
        Chain.from_urdf(str(bad), tip="a")
    assert isinstance(exc.value, ValueError) and "\n" not in str(exc.value)


def test_lower_limit_above_upper_is_invalid_chain(tmp_path):
    """Limits with lower > upper raise InvalidChain naming the joint (they used to become +-pi silently)."""
    path = tmp_path / "swapped.urdf"
    path.write_text(serial_urdf(6, limits={3: (1.0, -1.0)}))
    for call in (lambda: Chain.from_urdf(str(path), tip="tool"), lambda: import_chain(str(path), "tool"),
                 lambda: Chain.from_pinocchio(pin.buildModelFromUrdf(str(path)), tip="tool")):
        with pytest.raises(InvalidChain, match="joint 'j4'.*lower limit 1 above upper limit -1") as exc:
            call()
        assert "\n" not in str(exc.value)
    assert Chain.from_urdf(str(path), tip="tool", base="l4").n == 2  # off the chain: fine
    with pytest.raises(InvalidChain, match="'a'.*lower"):  # a Chain built by hand names its joints too
        Chain(np.eye(3), np.zeros((3, 3)), [0, 1, 0], [1, 0, 1], np.eye(4), joint_names=["x", "a", "y"])


def test_joint_added_without_limits_spans_the_circle():
    """A revolute joint added to a Model without limits (Pinocchio stores +-DBL_MAX) becomes [-pi, pi]."""
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "r")
    model.addFrame(pin.Frame("tool", j, pin.SE3(np.eye(3), np.array([0.2, 0, 0])), pin.FrameType.OP_FRAME))
    chain = Chain.from_pinocchio(model, tip="tool")
    np.testing.assert_array_equal([chain.lower[0], chain.upper[0]], [-np.pi, np.pi])
    assert np.all(np.abs(chain.random_q(5)) <= np.pi)


def test_import_chain_dof_range(tmp_path):
    """import_chain (what Solver runs) rejects chains outside 6-9 joints with InvalidChain naming the count."""
    for n in (5, 10):
        path = tmp_path / f"serial{n}.urdf"
        path.write_text(serial_urdf(n))
        with pytest.raises(InvalidChain, match=f"has {n} joints.*handles 6 to 9"):
            import_chain(str(path), "tool")
        assert import_chain(str(path), "tool", dof=(1, 10))[1].n == n
    for n in (6, 9):
        path = tmp_path / f"serial{n}.urdf"
        path.write_text(serial_urdf(n))
        model, chain = import_chain(str(path), "tool")
        assert chain.n == n and model.nq == n


def test_import_chain_prismatic_and_unknown_frames(tmp_path):
    """import_chain raises UnsupportedJoint for a prismatic chain joint and UnknownFrame (close names) for a
    misspelt tip or base, from a path and from a model."""
    path = tmp_path / "prismatic.urdf"
    path.write_text(serial_urdf(7, joint_type="prismatic"))
    for source in (str(path), pin.buildModelFromUrdf(str(path))):
        with pytest.raises(UnsupportedJoint, match="'j3' \\(prismatic"):
            import_chain(source, "tool")
        with pytest.raises(UnknownFrame, match="tip frame 'tol'.*tool"):
            import_chain(source, "tol")
        with pytest.raises(UnknownFrame, match="base frame 'l9'.*closest frame names"):
            import_chain(source, "tool", base="l9")
    erd_panda = erd(PANDA)
    with pytest.raises(UnknownFrame, match="panda_hand_tcp"):
        import_chain(erd_panda, "panda_hand_tpc", "panda_link0")


def test_chain_with_nan_geometry_is_invalid_chain():
    """NaN or inf in a hand-built chain raise InvalidChain (a ValueError) naming the field."""
    with pytest.raises(InvalidChain, match="'bad': p contains NaN or inf"):
        Chain(np.eye(3), [[0, 0, 0], [0, np.nan, 0], [0, 0, 0]], -np.ones(3), np.ones(3), np.eye(4), name="bad")
