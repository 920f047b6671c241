"""The real-robot catalogue: serial 6- to 9-DoF revolute chains of real robots, each with its URDF, base and tip.

Sources (the `source` field of each entry):
- ``example-robot-data``: the arms, torso+arm and trunk+arm chains of example-robot-data (a runtime dependency;
  its wheel ships data only, found under ``<prefix>/share/example-robot-data/robots``).
- ``composite``: a 6- or 7-DoF arm of example-robot-data plus a 2-joint wrist modelled on the Shadow Hand's
  (the paper's 8- and 9-DoF real chains), written as URDF into the user's cache directory.
- ``manifest``: the robots of ``../shared/robots/manifest.json`` next to the repository, when that folder exists.
- ``robot_descriptions``: a few arms of the `robot_descriptions` package, only when it and its cached
  repositories are present (never downloads).

Usage::

    from morphik import robots
    for entry in robots.catalogue(dofs=(8, 9)):
        chain = entry.chain()                # morphik.Chain, cached
        model = entry.pinocchio_model()      # the full pinocchio.Model of entry.urdf
    panda = robots.get("panda")
"""
from __future__ import annotations

import difflib
import hashlib
import importlib.util
import json
import logging
import os
import re
import site
import sys
import tempfile
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Optional, Union

import numpy as np

from .._files import CACHE_ENV, PACKAGE_DIR, atomic_write_text, cache_dir  # noqa: F401  (CACHE_ENV: re-exported)
from ..robot.chain import Chain
from ..errors import InvalidChain, MorphikError, RobotDataNotFound, UnknownRobot, UnknownRobotOrFile, URDFNotFound

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio

__all__ = ["RobotEntry", "catalogue", "get", "names", "example_robot_data_dir", "manifest_path",
           "RobotDataNotFound", "UnknownRobot", "WRIST2", "wrist2_urdf", "outward_last_axis", "write_manifest",
           "read_manifest", "resolve"]

log = logging.getLogger(__name__)

ERD_ENV = "EXAMPLE_ROBOT_DATA_MODEL_DIR"
"""Environment variable naming example-robot-data's `robots` folder (checked first)."""
MANIFEST_ENV = "MORPHIK_ROBOT_MANIFEST"
"""Environment variable naming a manifest.json in the format of ../shared/robots (checked first)."""


# the Shadow-Hand-like wrist ---------------------------------------------------------------------------
WRIST2 = {
    "WRJ2": {"axis": "0 1 0", "lower": -0.523599, "upper": 0.174533},  # deviation about y
    "WRJ1": {"axis": "1 0 0", "lower": -0.698132, "upper": 0.488692},  # flexion about x
    "mount_offset_m": 0.04,  # along the arm's last joint axis, from the arm's tip frame
    "inter_joint_offset_m": 0.034,  # WRJ1 this far along the mount axis from WRJ2
    "tip_offset_m": 0.095,  # tool this far along the mount axis from WRJ1
}
"""The 2-joint wrist of the composites (paper: the Shadow Hand's wrist without its redundant rotation)."""


def _mount_rotation(axis: np.ndarray) -> np.ndarray:
    """A rotation whose z column is `axis`; x is the first of e_x, e_y not near `axis`, made orthogonal."""
    a = axis / np.linalg.norm(axis)
    ref = np.eye(3)[0] if abs(a[0]) < 0.9 else np.eye(3)[1]
    x = ref - a * np.dot(ref, a)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(a, x), a])


def outward_last_axis(chain: "Chain") -> np.ndarray:
    """The chain's last joint axis in its tip frame, signed to point out of the arm: towards the tool when the
    tool sits off the last joint's origin along the axis, else with its largest tip-frame component positive
    (tool frames point out along +x/+y/+z; this also reproduces ../shared/robots' `*_wrist2` composites)."""
    a = chain.w[-1]
    s = float(np.dot(a, chain.M[:3, 3] - chain.p[-1]))
    a_tip = chain.M[:3, :3].T @ a
    if abs(s) > 1e-6:
        return a_tip if s > 0 else -a_tip
    return a_tip if a_tip[np.argmax(np.abs(a_tip))] > 0 else -a_tip


def wrist2_urdf(arm_urdf_text: str, arm_tip: str, last_axis_in_tip: np.ndarray, prefix: str = "wrist2") -> str:
    """The arm's URDF text with the 2-joint wrist appended after link `arm_tip`: a fixed mount
    `mount_offset_m` along the arm's last joint axis (given in the tip frame) with its z along that axis, then
    `<prefix>_WRJ2` (about the mount's y), `<prefix>_WRJ1` (about x, `inter_joint_offset_m` further along z),
    and the tool link `<prefix>_tip` `tip_offset_m` after WRJ1."""
    import pinocchio as pin

    a = np.asarray(last_axis_in_tip, dtype=np.float64)
    a = a / np.linalg.norm(a)
    R = _mount_rotation(a)
    rpy = pin.rpy.matrixToRpy(R)
    xyz = WRIST2["mount_offset_m"] * a
    f = lambda v: " ".join(repr(float(round(x, 12)) + 0.0) for x in v)  # noqa: E731
    j2, j1 = WRIST2["WRJ2"], WRIST2["WRJ1"]
    inertial = ('<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{m}"/>'
                '<inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/></inertial>')
    wrist = f"""
  <!-- 2-DoF wrist modelled on the Shadow Hand's (WRJ2 deviation, WRJ1 flexion), appended by morphik.robots.real -->
  <link name="{prefix}_mount"/>
  <link name="{prefix}_deviation_link">{inertial.format(m=0.1, i=1e-4)}</link>
  <link name="{prefix}_palm">{inertial.format(m=0.3, i=3e-4)}</link>
  <link name="{prefix}_tip"/>
  <joint name="{prefix}_mount_joint" type="fixed">
    <parent link="{arm_tip}"/><child link="{prefix}_mount"/>
    <origin xyz="{f(xyz)}" rpy="{f(rpy)}"/>
  </joint>
  <joint name="{prefix}_WRJ2" type="revolute">
    <parent link="{prefix}_mount"/><child link="{prefix}_deviation_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="{j2['axis']}"/>
    <limit lower="{j2['lower']}" upper="{j2['upper']}" effort="10" velocity="2.0"/>
  </joint>
  <joint name="{prefix}_WRJ1" type="revolute">
    <parent link="{prefix}_deviation_link"/><child link="{prefix}_palm"/>
    <origin xyz="0 0 {WRIST2['inter_joint_offset_m']}" rpy="0 0 0"/><axis xyz="{j1['axis']}"/>
    <limit lower="{j1['lower']}" upper="{j1['upper']}" effort="10" velocity="2.0"/>
  </joint>
  <joint name="{prefix}_tip_joint" type="fixed">
    <parent link="{prefix}_palm"/><child link="{prefix}_tip"/>
    <origin xyz="0 0 {WRIST2['tip_offset_m']}" rpy="0 0 0"/>
  </joint>
"""
    end = arm_urdf_text.rfind("</robot>")
    if end < 0:
        raise MorphikError("arm URDF text has no closing </robot> tag")
    if re.search(rf'name\s*=\s*"{re.escape(prefix)}_(mount|tip|palm|deviation_link|WRJ1|WRJ2)"', arm_urdf_text):
        raise MorphikError(f"arm URDF already has links or joints named '{prefix}_*'; choose another prefix")
    return arm_urdf_text[:end] + wrist + arm_urdf_text[end:]


def _write_cached(name: str, text: str) -> str:
    """Write `text` to a content-addressed file `<cache>/robots/<name>-<hash>.urdf` (atomically) and return its path."""
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    for folder in (cache_dir() / "robots", Path(tempfile.gettempdir()) / "morphik-robots"):
        path = folder / f"{name}-{digest}.urdf"
        if path.is_file():
            return str(path)
        try:
            return str(atomic_write_text(path, text))
        except OSError:
            continue
    raise MorphikError(f"cannot write the composite URDF '{name}' to {cache_dir()} or the temp directory")


# entries --------------------------------------------------------------------------------------------
@dataclass
class RobotEntry:
    """One real serial chain.

    Attributes:
        name: unique id in the catalogue.
        dof: number of chain joints.
        source: "example-robot-data", "composite", "manifest" or "robot_descriptions".
        base, tip: frame names; the chain is every joint on the path base -> tip (others at neutral).
        description: what it is (robot, which arm, which sub-chain).
        arm: for composites, the 6- or 7-DoF entry the wrist is attached to.
        reference_fk: manifest entries only: [{q, xyz, quat_xyzw}] poses of tip in base.
        chain_joints: joint names in chain order, when the source lists them.
        variant_of: the entry this one repeats with other limits or on another platform (same geometry), if any.
    """

    name: str
    dof: int
    source: str
    base: str
    tip: str
    description: str = ""
    arm: Optional["RobotEntry"] = field(default=None, repr=False)
    reference_fk: Optional[list] = field(default=None, repr=False)
    chain_joints: Optional[list] = field(default=None, repr=False)
    variant_of: Optional[str] = None
    _urdf: Optional[str] = field(default=None, repr=False)
    _chain: Any = field(default=None, repr=False, compare=False)
    _model: Any = field(default=None, repr=False, compare=False)

    @property
    def urdf(self) -> str:
        """Path of the URDF file (composites are written to the cache directory on first use)."""
        if self._urdf is None:
            self._urdf = self._make_composite()
        return self._urdf

    def _make_composite(self) -> str:
        arm = self.arm
        text = Path(arm.urdf).read_text()
        return _write_cached(self.name, wrist2_urdf(text, arm.tip, outward_last_axis(arm.chain())))

    def chain(self) -> "Chain":
        """The `Chain` base -> tip (cached; the same object on every call)."""
        if self._chain is None:
            from ..robot.pinocchio import urdf_mimic_joints

            c = Chain.from_pinocchio(self.pinocchio_model(), self.tip, base=self.base, name=self.name,
                                     mimic_joints=urdf_mimic_joints(self.urdf))
            if c.n != self.dof:
                raise InvalidChain(f"robot '{self.name}': chain {self.base} -> {self.tip} has {c.n} joints, "
                                   f"the catalogue says {self.dof}")
            self._chain = c
        return self._chain

    def pinocchio_model(self) -> "pinocchio.Model":
        """The full Pinocchio model of the URDF (fixed base; a fresh copy on every call)."""
        import pinocchio as pin

        if self._model is None:
            self._model = pin.buildModelFromUrdf(self.urdf)
        return pin.Model(self._model)


# example-robot-data ---------------------------------------------------------------------------------
def _candidate_roots() -> Iterable[Path]:
    env = os.environ.get(ERD_ENV)
    if env:
        yield Path(env)
    for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if p:
            p = Path(p)
            yield p
            yield p / "example-robot-data" / "robots"
            yield p.parent / "share" / "example-robot-data" / "robots"
    entries = list(sys.path)
    try:
        entries += site.getsitepackages() + [site.getusersitepackages()]
    except AttributeError:  # some virtualenv builds lack getsitepackages
        pass
    for e in entries:
        if e:
            yield Path(e) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
    for prefix in (sys.prefix, sys.base_prefix, "/opt/openrobots", "/usr/local", "/usr"):
        yield Path(prefix) / "share" / "example-robot-data" / "robots"


@lru_cache(maxsize=None)
def example_robot_data_dir() -> Path:
    """example-robot-data's `robots` folder: $EXAMPLE_ROBOT_DATA_MODEL_DIR, ROS_PACKAGE_PATH, then
    `<site-packages>/cmeel.prefix/share/example-robot-data/robots` on sys.path, then system prefixes."""
    tried = []
    for root in _candidate_roots():
        tried.append(str(root))
        if (root / "ur_description").is_dir() and (root / "panda_description").is_dir():
            return root.resolve()
    raise RobotDataNotFound(
        "example-robot-data's robot folder was not found; install it (`pip install example-robot-data`) or set "
        f"${ERD_ENV} to its share/example-robot-data/robots folder. Looked in: " + ", ".join(dict.fromkeys(tried)))


# (name, dof, urdf relative to the robots folder, base, tip, description)
_ERD = [
    # 6-DoF
    ("ur3", 6, "ur_description/urdf/ur3_robot.urdf", "base_link", "tool0", "Universal Robots UR3 (CB3)"),
    ("ur3_joint_limited", 6, "ur_description/urdf/ur3_joint_limited_robot.urdf", "base_link", "tool0",
     "UR3, joints limited to +-pi"),
    ("ur5", 6, "ur_description/urdf/ur5_robot.urdf", "base_link", "tool0", "Universal Robots UR5 (CB3)"),
    ("ur5_joint_limited", 6, "ur_description/urdf/ur5_joint_limited_robot.urdf", "base_link", "tool0",
     "UR5, joints limited to +-pi"),
    ("ur10", 6, "ur_description/urdf/ur10_robot.urdf", "base_link", "tool0", "Universal Robots UR10 (CB3)"),
    ("ur10_joint_limited", 6, "ur_description/urdf/ur10_joint_limited_robot.urdf", "base_link", "tool0",
     "UR10, joints limited to +-pi"),
    ("kinova_jaco2_j2s6s200", 6, "kinova_description/robots/kinova.urdf", "j2s6s200_link_base",
     "j2s6s200_end_effector", "Kinova Jaco2 j2s6s200 (3 continuous joints)"),
    ("kinova_j2s6s200_anymal", 6, "anymal_b_simple_description/robots/anymal-kinova.urdf", "j2s6s200_link_base",
     "j2s6s200_end_effector", "the same Kinova arm on ANYmal B, joints revolute +-2pi"),
    ("unitree_z1", 6, "z1_description/urdf/z1.urdf", "link00", "link06", "Unitree Z1"),
    ("unitree_z1_b1", 6, "b1_description/urdf/b1-z1.urdf", "link00", "link06", "Unitree Z1 on the B1 quadruped"),
    ("talos_left_arm_file", 6, "talos_data/robots/talos_left_arm.urdf", "arm_left_1_link", "arm_left_7_link",
     "TALOS left-arm file: joints 2-7 (its root is arm_left_1_link)"),
    ("centauro_arm", 6, "centauro_description/urdf/centauro.urdf", "torso_2", "arm1_6", "Centauro left arm"),
    # 7-DoF
    ("panda", 7, "panda_description/urdf/panda.urdf", "panda_link0", "panda_hand_tcp",
     "Franka Emika Panda (prismatic fingers off the chain)"),
    ("xarm7", 7, "xarm_description/urdf/xarm7.urdf", "link_base", "link_eef", "UFACTORY xArm7"),
    ("baxter_left_arm", 7, "baxter_description/urdf/baxter.urdf", "left_arm_mount", "left_gripper",
     "Rethink Baxter left arm"),
    ("talos_left_arm", 7, "talos_data/robots/talos_reduced.urdf", "torso_2_link", "arm_left_7_link",
     "PAL TALOS left arm"),
    ("tiago_arm", 7, "tiago_description/robots/tiago.urdf", "torso_lift_link", "arm_tool_link",
     "PAL TIAGo arm (prismatic torso lift upstream of the base)"),
    ("tiago_dual_left_arm", 7, "tiago_description/robots/tiago_dual.urdf", "torso_lift_link", "arm_left_tool_link",
     "PAL TIAGo++ left arm"),
    ("tiago_pro_left_arm", 7, "tiago_pro_description/robots/tiago_pro.urdf", "torso_lift_link", "arm_left_tool_link",
     "PAL TIAGo Pro left arm"),
    ("pr2_left_arm", 7, "pr2_description/urdf/pr2.urdf", "torso_lift_link", "l_gripper_tool_frame",
     "Willow Garage PR2 left arm (2 continuous joints)"),
    ("icub_left_arm", 7, "icub_description/robots/icub_reduced.urdf", "chest", "l_hand", "iCub left arm"),
    ("g1_left_arm", 7, "g1_description/urdf/g1_29dof_rev_1_0.urdf", "torso_link", "left_wrist_yaw_link",
     "Unitree G1 left arm"),
    ("alex_left_arm", 7, "alex_description/urdf/alex_nub_hands.urdf", "Torso", "LeftGripperYawLink",
     "IHMC Alex left arm"),
    ("romeo_left_arm", 7, "romeo_description/urdf/romeo_small.urdf", "torso", "l_wrist", "Aldebaran Romeo left arm"),
    ("simple_humanoid_left_arm", 7, "simple_humanoid_description/urdf/simple_humanoid.urdf", "torso", "l_wrist",
     "simple humanoid (HRP-like, synthetic) left arm"),
    ("centauro_torso_arm", 7, "centauro_description/urdf/centauro.urdf", "pelvis", "arm1_6",
     "Centauro torso yaw + left arm"),
    ("human_left_arm", 7, "human_description/robots/human.urdf", "left_clavicle", "left_hand",
     "human model left arm (shoulder 3, elbow 2, wrist 2)"),
    # 8-DoF
    ("romeo_trunk_left_arm", 8, "romeo_description/urdf/romeo_small.urdf", "body", "l_wrist",
     "Romeo trunk yaw + left arm"),
    ("icub_torso_yaw_left_arm", 8, "icub_description/robots/icub_reduced.urdf", "torso_2", "l_hand",
     "iCub torso yaw + left arm (torso pitch/roll locked)"),
    ("g1_waist_pitch_left_arm", 8, "g1_description/urdf/g1_29dof_rev_1_0.urdf", "waist_roll_link",
     "left_wrist_yaw_link", "Unitree G1 waist pitch + left arm (waist yaw/roll locked)"),
    ("alex_spine_pitch_left_arm", 8, "alex_description/urdf/alex_nub_hands.urdf", "SpineRollLink",
     "LeftGripperYawLink", "IHMC Alex spine pitch + left arm"),
    ("human_clavicle_left_arm", 8, "human_description/robots/human.urdf", "middle_thorax", "left_hand",
     "human model clavicle + left arm"),
    # 9-DoF
    ("talos_torso_left_arm", 9, "talos_data/robots/talos_reduced.urdf", "base_link", "arm_left_7_link",
     "TALOS torso (2) + left arm"),
    ("icub_torso_left_arm", 9, "icub_description/robots/icub_reduced.urdf", "torso_1", "l_hand",
     "iCub torso roll/yaw + left arm (torso pitch locked)"),
    ("g1_waist_left_arm", 9, "g1_description/urdf/g1_29dof_rev_1_0.urdf", "waist_yaw_link", "left_wrist_yaw_link",
     "Unitree G1 waist roll/pitch + left arm (waist yaw locked)"),
    ("alex_spine_left_arm", 9, "alex_description/urdf/alex_nub_hands.urdf", "SpineYawLink", "LeftGripperYawLink",
     "IHMC Alex spine roll/pitch + left arm"),
    ("simple_humanoid_waist_chest_left_arm", 9, "simple_humanoid_description/urdf/simple_humanoid.urdf",
     "WAIST_LINK1", "l_wrist", "simple humanoid waist roll + chest + left arm"),
    ("human_thorax_clavicle_left_arm", 9, "human_description/robots/human.urdf", "middle_thorax_virtual_2",
     "left_hand", "human model thoracic flexion + clavicle + left arm"),
]


_VARIANTS = {"ur3_joint_limited": "ur3", "ur5_joint_limited": "ur5", "ur10_joint_limited": "ur10",
             "kinova_j2s6s200_anymal": "kinova_jaco2_j2s6s200", "unitree_z1_b1": "unitree_z1"}
"""Entries that repeat another's geometry (other joint limits, or the same arm on another platform)."""


def _erd_entries() -> list[RobotEntry]:
    root = example_robot_data_dir()
    out = []
    for name, dof, rel, base, tip, desc in _ERD:
        path = root / rel
        if path.is_file():
            out.append(RobotEntry(name, dof, "example-robot-data", base, tip, desc, variant_of=_VARIANTS.get(name),
                                  _urdf=str(path)))
        else:
            log.info("morphik.robots.real: %s missing from example-robot-data (%s); skipped", rel, root)
    return out


def _composites(arms: list[RobotEntry]) -> list[RobotEntry]:
    return [RobotEntry(f"{a.name}_wrist2", a.dof + 2, "composite", a.base, "wrist2_tip",
                       f"{a.description} + 2-DoF Shadow-Hand-like wrist", arm=a,
                       variant_of=a.variant_of and f"{a.variant_of}_wrist2") for a in arms if a.dof in (6, 7)]


# ../shared/robots manifest ----------------------------------------------------------------------------
def manifest_path() -> Optional[Path]:
    """The development manifest: $MORPHIK_ROBOT_MANIFEST, else `../shared/robots/manifest.json` beside the
    repository (or the working directory); None if there is none."""
    env = os.environ.get(MANIFEST_ENV)
    cands = [Path(env)] if env else []
    repo = PACKAGE_DIR.parents[1]
    cands += [repo.parent / "shared" / "robots" / "manifest.json", Path.cwd().parent / "shared" / "robots" / "manifest.json"]
    for c in cands:
        if c.is_file():
            return c.resolve()
    return None


def read_manifest(path: Union[str, os.PathLike]) -> list[dict]:
    """The entries of a robot manifest (the acceptance checks' format: name, urdf, base, tip, dof, ...), each
    `urdf` resolved against the manifest's folder (absolute paths stay as they are)."""
    path = Path(path)
    rows = json.loads(path.read_text())
    for e in rows:
        e["urdf"] = str(path.parent / e["urdf"])
    return rows


def _manifest_entries() -> list[RobotEntry]:
    path = manifest_path()
    if path is None:
        return []
    out = []
    for e in read_manifest(path):
        urdf = Path(e["urdf"])
        if not urdf.is_file():
            log.info("morphik.robots.real: manifest entry %s: %s missing; skipped", e.get("name"), urdf)
            continue
        out.append(RobotEntry(e["name"], int(e["dof"]), "manifest", e["base"], e["tip"], e.get("robot", ""),
                              reference_fk=e.get("reference_fk"), chain_joints=e.get("chain_joints"),
                              _urdf=str(urdf)))
    return out


# robot_descriptions (optional, never downloads) ------------------------------------------------------
# (module, name, dof, base candidates, tip candidates)
_RD = [
    ("iiwa14_description", "rd_kuka_iiwa14", 7, ("iiwa_link_0",), ("iiwa_link_ee", "iiwa_link_7")),
    ("gen3_description", "rd_kinova_gen3", 7, ("base_link",), ("end_effector_link", "bracelet_link")),
    ("gen2_description", "rd_kinova_gen2", 6, ("j2n6s300_link_base", "root"), ("j2n6s300_end_effector",)),
    ("sawyer_description", "rd_sawyer", 7, ("base", "right_arm_base_link"), ("right_hand", "right_l6")),
    ("edo_description", "rd_comau_edo", 6, ("base_link", "edo_base_link"), ("link_6", "edo_link_6", "link_ee")),
    ("piper_description", "rd_agilex_piper", 6, ("base_link",), ("link6",)),
    ("fanuc_m710ic_description", "rd_fanuc_m710ic", 6, ("base_link",), ("tool0", "link_6")),
    ("rizon_description", "rd_flexiv_rizon4", 7, ("base_link",), ("flange", "link7")),
    ("ur10e_description", "rd_ur10e", 6, ("base_link",), ("tool0", "wrist_3_link")),
    ("ur5e_description", "rd_ur5e", 6, ("base_link",), ("tool0", "wrist_3_link")),
]


def _rd_entries() -> list[RobotEntry]:
    if importlib.util.find_spec("robot_descriptions") is None:
        return []
    try:
        from robot_descriptions._repositories import REPOSITORIES
    except Exception as exc:  # noqa: BLE001
        log.warning("morphik.robots.real: robot_descriptions present but unusable (%s); its arms are skipped", exc)
        return []
    cache = Path(os.path.expanduser(os.environ.get("ROBOT_DESCRIPTIONS_CACHE", "~/.cache/robot_descriptions")))
    out, missing = [], []
    for module, name, dof, bases, tips in _RD:
        try:
            spec = importlib.util.find_spec(f"robot_descriptions.{module}")
            if spec is None or spec.origin is None:
                continue
            m = re.search(r'clone_to_cache\(\s*"([^"]+)"', Path(spec.origin).read_text())
            repo = REPOSITORIES.get(m.group(1)) if m else None
            if repo is None or not (cache / repo.cache_path).is_dir():
                missing.append(module)
                continue
            mod = importlib.import_module(f"robot_descriptions.{module}")  # the repository is cached: no download
            urdf = getattr(mod, "URDF_PATH", None)
            if not urdf or not os.path.isfile(urdf):
                continue
            import pinocchio as pin

            model = pin.buildModelFromUrdf(urdf)
            base = next((b for b in bases if model.existFrame(b)), None)
            tip = next((t for t in tips if model.existFrame(t)), None)
            if base is None or tip is None:
                continue
            e = RobotEntry(name, dof, "robot_descriptions", base, tip, f"robot_descriptions.{module}", _urdf=urdf)
            e._model = model
            if e.chain().n == dof:
                out.append(e)
        except Exception as exc:  # noqa: BLE001
            log.info("morphik.robots.real: robot_descriptions.%s skipped (%s)", module, exc)
    if missing:
        log.warning("morphik.robots.real: robot_descriptions repositories not cached (offline?): %d arms skipped",
                    len(missing))
    return out


# catalogue ------------------------------------------------------------------------------------------
@lru_cache(maxsize=1)
def _all() -> tuple[RobotEntry, ...]:
    erd = _erd_entries()
    entries = erd + _composites(erd) + _manifest_entries() + _rd_entries()
    seen, out = set(), []
    for e in entries:
        if e.name in seen:
            continue
        seen.add(e.name)
        out.append(e)
    return tuple(sorted(out, key=lambda e: e.dof))  # stable: sources stay in order within a DoF class


def catalogue(dofs: Iterable[int] = (6, 7, 8, 9), sources: Optional[Iterable[str]] = None,
              distinct: bool = False) -> list[RobotEntry]:
    """The catalogue's entries with `dof` in `dofs` (and `source` in `sources`, if given), by DoF then source;
    `distinct=True` leaves out the variants (`variant_of` set: same geometry as another entry).

    Raises:
        RobotDataNotFound: example-robot-data is not installed.
    """
    dofs = set(int(d) for d in dofs)
    srcs = None if sources is None else set(sources)
    return [e for e in _all() if e.dof in dofs and (srcs is None or e.source in srcs)
            and not (distinct and e.variant_of)]


def names(dofs: Iterable[int] = (6, 7, 8, 9)) -> list[str]:
    """Names of the catalogue's entries."""
    return [e.name for e in catalogue(dofs)]


def get(name: str) -> RobotEntry:
    """The entry called `name`; `UnknownRobot` (listing close names) if there is none."""
    for e in _all():
        if e.name == name:
            return e
    all_names = [e.name for e in _all()]
    close = difflib.get_close_matches(name, all_names, n=6, cutoff=0.4)
    raise UnknownRobot(f"no robot '{name}' in the catalogue; " +
                       (f"closest names: {', '.join(close)}" if close else f"names: {', '.join(all_names)}"))


def resolve(robot: str, tip: Optional[str] = None, base: Optional[str] = None) -> tuple[str, str, Optional[str]]:
    """(urdf path, tip, base) for a command line's ROBOT: a URDF path, or a catalogue name whose tip and base are
    the defaults. An unknown name lists the catalogue (`UnknownRobotOrFile`); a URDF without `tip` is an error."""
    if os.path.isfile(robot) or robot.endswith((".urdf", ".xml")) or os.sep in robot:
        if not os.path.isfile(robot):
            raise URDFNotFound(f"no URDF file at '{robot}'")
        if not tip:
            raise MorphikError(f"--tip is needed for the URDF '{robot}' (the tool frame)")
        return robot, tip, base
    known = names()
    if robot not in known:
        close = difflib.get_close_matches(robot, known, n=3, cutoff=0.5)
        hint = f" (closest: {', '.join(close)})" if close else ""
        raise UnknownRobotOrFile(f"'{robot}' is neither a URDF file nor a robot of the catalogue{hint}; "
                                 f"catalogue: {', '.join(known)}")
    e = get(robot)
    return e.urdf, tip or e.tip, base if base is not None else e.base


def write_manifest(path: Union[str, os.PathLike], dofs: Iterable[int] = (6, 7, 8, 9),
                   sources: Iterable[str] = ("example-robot-data",), distinct: bool = True) -> list[RobotEntry]:
    """Write the catalogue's entries as a robot manifest (name, urdf, base, tip, dof; absolute URDF paths), the
    format the acceptance checks read (`check.py --manifest`), so every check also runs on arms that are not
    in the dev set. Default: the distinct example-robot-data arms. Returns the entries written."""
    entries = catalogue(dofs, sources=sources, distinct=distinct)
    rows = [dict(name=e.name, urdf=os.path.abspath(e.urdf), base=e.base, tip=e.tip, dof=e.dof,
                 robot=e.description, source=e.source) for e in entries]
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(path), json.dumps(rows, indent=1) + "\n")
    return entries
