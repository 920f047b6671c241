"""Import errors: each bad chain raises its named exception, and the message names the culprit and the choices."""
import functools
import os
import tempfile

import numpy as np
import pinocchio as pin
import pytest

from morphik import Chain, InvalidChain, MorphikError, UnknownFrame, UnsupportedJoint, robots
from morphik.pinocchio_import import chain_from_pinocchio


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


MIMIC_URDF = """<?xml version="1.0"?>
<robot name="mimicry">
  <link name="base"/><link name="a"/><link name="b"/><link name="c"/>
  <joint name="ja" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="jb" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="ja" multiplier="2" offset="0"/></joint>
  <joint name="jc" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
"""


@pytest.fixture(scope="module")
def mimic_urdf():
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "mimicry.urdf")
        with open(path, "w") as f:
            f.write(MIMIC_URDF)
        yield path


def test_mimic_joint_in_chain(mimic_urdf):
    """A mimic joint on the chain raises UnsupportedJoint, from the URDF's <mimic> tag and from Pinocchio's JointModelMimic."""
    with pytest.raises(UnsupportedJoint, match="'jb' \\(mimic"):
        Chain.from_urdf(mimic_urdf, tip="c")
    model = pin.buildModelFromUrdf(mimic_urdf, mimic=True)
    with pytest.raises(UnsupportedJoint, match="'jb' \\(mimic"):
        Chain.from_pinocchio(model, tip="c")
    assert Chain.from_urdf(mimic_urdf, tip="c", base="b").joint_names == ["jc"]  # mimic joint upstream of the base
    assert Chain.from_pinocchio(model, tip="a").joint_names == ["ja"]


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
    with pytest.raises(InvalidChain, match="not an ancestor"):
        Chain.from_pinocchio(model_of(PANDA), tip="panda_link3", base="panda_link5")


def test_base_on_the_root_body_of_another_branch_is_fine():
    """A base rigidly attached to the root body (Baxter's right arm mount) is a valid base for the left arm."""
    chain = Chain.from_pinocchio(model_of(BAXTER), tip="left_gripper", base="right_arm_mount")
    assert chain.n == 7 and chain.joint_names[0] == "left_s0"


def test_chain_without_joints():
    """Base and tip on the same rigid body (or base == tip) raise InvalidChain."""
    with pytest.raises(InvalidChain, match="no joint between"):
        Chain.from_pinocchio(model_of(PANDA), tip="panda_hand_tcp", base="panda_link7")
    with pytest.raises(InvalidChain, match="no joint between"):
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


def test_missing_urdf_file():
    """A URDF path that does not exist raises FileNotFoundError naming it."""
    with pytest.raises(FileNotFoundError, match="no_such_robot.urdf"):
        Chain.from_urdf("no_such_robot.urdf", tip="tool0")
