"""Chains from Pinocchio models and URDF files, and the map between chain angles and Pinocchio's `q`.

The chain is every joint on the path base -> tip. Joints off that path (other arms, fingers, a prismatic torso
upstream of the base, ...) stay at a reference configuration `q_ref` (default `pinocchio.neutral`). Screw axes
`(w, p)` are expressed in the base frame with the chain joints at their own zero, so chain angle 0 is the robot's
joint zero (a continuous joint at angle 0 is Pinocchio's `(cos, sin) = (1, 0)`).

Supported chain joints: revolute (`JointModelRX/RY/RZ`, `JointModelRevoluteUnaligned`) and continuous
(`JointModelRUBX/RUBY/RUBZ`, `JointModelRevoluteUnboundedUnaligned`; limits ±pi, q stored as cos/sin). URDF fixed
joints are frames in Pinocchio and fold into the screws and the tool pose.

Mimic joints: a mimic joint on the chain, or one whose leader is on the chain, raises `UnsupportedJoint` (morphik
solves every chain angle as free, so the real robot would miss the target). Mimic joints elsewhere (gripper
fingers) are fine. A `pinocchio.Model` carries mimic information only when it was built with `mimic=True`
(`JointModelMimic`, `model.mimicking_joints`); `buildModelFromUrdf(path)` with Pinocchio's default `mimic=False`
turns them into ordinary joints, and nothing in that model says they were mimic joints. Pass the URDF path
(`Chain.from_urdf`, `importers.import_chain`), or `mimic_joints=urdf_mimic_joints(path)`, to have them found.
"""
from __future__ import annotations

import difflib
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any, Mapping, Optional, Sequence, Union

import numpy as np

from ..errors import InvalidArgument, InvalidChain, InvalidURDF, URDFNotFound, UnknownFrame, UnsupportedJoint
from .poses import as_batch

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio

__all__ = ["PinocchioMap", "pose_errors", "chain_parts_from_pinocchio", "chain_parts_from_urdf", "load_urdf",
           "chain_joint_ids", "frame_id", "urdf_mimic_joints", "model_mimic_joints", "mimic_joint_names", "REVOLUTE_JOINTS",
           "CONTINUOUS_JOINTS", "SUPPORTED_JOINT_TYPES", "NO_LIMIT"]

REVOLUTE_JOINTS = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
"""Pinocchio joint models imported as bounded revolute joints (limits from the model)."""
CONTINUOUS_JOINTS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")
"""Pinocchio joint models imported as continuous joints: q is (cos, sin), limits become [-pi, pi]."""
SUPPORTED_JOINT_TYPES = REVOLUTE_JOINTS + CONTINUOUS_JOINTS

_KIND = {  # shortname -> human-readable joint kind, for error messages
    "JointModelPX": "prismatic", "JointModelPY": "prismatic", "JointModelPZ": "prismatic",
    "JointModelPrismaticUnaligned": "prismatic", "JointModelPlanar": "planar",
    "JointModelSpherical": "spherical", "JointModelSphericalZYX": "spherical", "JointModelFreeFlyer": "free-flyer",
    "JointModelTranslation": "translation", "JointModelMimic": "mimic", "JointModelHX": "helical",
    "JointModelHY": "helical", "JointModelHZ": "helical", "JointModelHelicalUnaligned": "helical",
    "JointModelUniversal": "universal", "JointModelComposite": "composite", "JointModelEllipsoid": "ellipsoid",
}
_SUPPORTED_TEXT = "revolute (RX, RY, RZ, RevoluteUnaligned) or continuous (RUBX, RUBY, RUBZ, RevoluteUnboundedUnaligned)"
_AXIS_TOL = 1e-9
NO_LIMIT = 1e10
"""A revolute limit at or beyond this magnitude (or not finite) means "no limit": Pinocchio's own default for
joints added without limits is +-DBL_MAX. Such a side becomes -pi / +pi (or the other side -+ 2 pi)."""

MimicJoints = Union[Mapping[str, Optional[str]], Sequence[str]]
"""Mimic joints as {follower: leader} (leader None when unknown), or just the followers' names."""


@dataclass
class PinocchioMap:
    """How the n chain angles map onto the source model's configuration vector.

    Attributes:
        nq: the model's configuration size.
        idx_q: (n,) index of each chain joint in q (the cos entry for continuous joints).
        idx_v: (n,) index of each chain joint in the velocity vector (its Jacobian column).
        continuous: (n,) whether each chain joint is continuous (q holds cos, sin).
        q_ref: (nq,) the configuration of every joint off the chain.
        joint_ids: (n,) Pinocchio joint ids of the chain joints, base to tip.
        joint_names: the chain joints' names.
    """

    nq: int
    idx_q: np.ndarray
    idx_v: np.ndarray
    continuous: np.ndarray
    q_ref: np.ndarray = field(repr=False)
    joint_ids: np.ndarray = field(default=None)
    joint_names: Optional[list] = None

    @property
    def n(self) -> int:
        """Number of chain joints."""
        return int(self.idx_q.shape[0])

    def to_pinocchio_q(self, q: Any) -> np.ndarray:
        """Chain angles `(B,n)` or `(n,)` [rad] -> Pinocchio configurations `(B,nq)`: `q_ref` with the chain
        joints written in (cos/sin for continuous joints)."""
        q = as_batch(q, self.n, "chain angles")
        out = np.repeat(self.q_ref[None, :], q.shape[0], axis=0)
        rev, con, iq_rev, iq_con = self._split
        out[:, iq_rev] = q[:, rev]
        if con.size:
            out[:, iq_con] = np.cos(q[:, con])
            out[:, iq_con + 1] = np.sin(q[:, con])
        return out

    @cached_property
    def _split(self) -> tuple:
        """(revolute chain indices, continuous chain indices, their q indices), computed once (a hot path)."""
        rev, con = np.flatnonzero(~self.continuous), np.flatnonzero(self.continuous)
        return rev, con, self.idx_q[rev], self.idx_q[con]

    def from_pinocchio_q(self, q: Any) -> np.ndarray:
        """Pinocchio configurations `(B,nq)` or `(nq,)` -> chain angles `(B,n)` [rad] (atan2 for continuous
        joints, so they come back in (-pi, pi])."""
        q = as_batch(q, self.nq, "Pinocchio configurations")
        out = np.empty((q.shape[0], self.n))
        rev, con, iq_rev, iq_con = self._split
        out[:, rev] = q[:, iq_rev]
        if con.size:
            out[:, con] = np.arctan2(q[:, iq_con + 1], q[:, iq_con])
        return out


def pose_errors(model: "pinocchio.Model", tip: str, base: Optional[str], q: Any, targets: Any
                ) -> tuple[np.ndarray, np.ndarray]:
    """Position and orientation (rad) errors of Pinocchio configurations `q (B,nq)` against `targets (B,4,4)` in
    the `base` frame (None: the model root), by Pinocchio's own forward kinematics alone: the judge that the
    demo and `morphik precision` hold solutions to, independent of morphik's kinematics."""
    import pinocchio as pin

    data = model.createData()
    fb, ft = (model.getFrameId(base) if base else 0), model.getFrameId(tip)
    ep, eo = np.empty(len(q)), np.empty(len(q))
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, qk)
        X = data.oMf[fb].actInv(data.oMf[ft])
        ep[k] = np.linalg.norm(X.translation - targets[k][:3, 3])
        eo[k] = np.linalg.norm(pin.log3(X.rotation.T @ targets[k][:3, :3]))
    return ep, eo


# frames and paths ---------------------------------------------------------------------------------------
def frame_id(model: "pinocchio.Model", name: str, role: str = "frame") -> int:
    """The id of frame `name` (any frame type); `UnknownFrame` listing the closest names if it is missing."""
    if not isinstance(name, str):
        raise UnknownFrame(f"{role} must be a frame name (str), got {type(name).__name__} {name!r}")
    if model.existFrame(name):
        return int(model.getFrameId(name))
    names = sorted({f.name for f in model.frames})
    close = difflib.get_close_matches(name, names, n=6, cutoff=0.4)
    hint = f"closest frame names: {', '.join(close)}" if close else f"frame names: {', '.join(names[:40])}" + (
        " ..." if len(names) > 40 else "")
    raise UnknownFrame(f"{role} frame '{name}' does not exist in model '{model.name}'; {hint}")


def chain_joint_ids(model: "pinocchio.Model", tip: str, base: Optional[str] = None) -> list[int]:
    """Pinocchio joint ids on the path base -> tip, base side first (no type checks)."""
    return _path(model, frame_id(model, tip, "tip"), 0 if base is None else frame_id(model, base, "base"), tip, base)


def _path(model, tip_id: int, base_id: int, tip: str, base: Optional[str]) -> list[int]:
    jb = int(model.frames[base_id].parentJoint)
    j = int(model.frames[tip_id].parentJoint)
    ids = []
    while j != jb:
        if j == 0:
            if _is_below(model, jb, int(model.frames[tip_id].parentJoint)):
                raise InvalidChain(f"base frame '{base}' is below tip frame '{tip}' in model '{model.name}' (it moves "
                                   f"with joint '{model.names[jb]}', further from the root): swap tip and base?")
            # which joint does the base hang on, to say why
            raise InvalidChain(
                f"base frame '{base}' is not an ancestor of tip frame '{tip}' in model '{model.name}' "
                f"(base moves with joint '{model.names[jb]}', which is not on the path from the root to the tip); "
                + (f"valid bases are frames on that path: {', '.join(bodies)}"
                   if (bodies := _ancestor_bodies(model, tip_id)) else "no frame above the tip can be a base"))
        ids.append(j)
        j = int(model.parents[j])
    return ids[::-1]


def _is_below(model, j: int, ancestor: int) -> bool:
    """Whether joint `j` lies below joint `ancestor` (on the path from `j` up to the root)."""
    while j != 0:
        j = int(model.parents[j])
        if j == ancestor:
            return True
    return False


def _further_up(model, tip_id: int) -> str:
    """The hint of a chain without joints: frames further up, or that there are none."""
    bodies = _ancestor_bodies(model, tip_id)
    if bodies:
        return f"choose a base further up, e.g. one of: {', '.join(bodies)}"
    return "no frame above the tip is separated from it by a joint: the tip hangs on the root"


def _ancestor_bodies(model, tip_id: int, limit: int = 12) -> list[str]:
    """Links (body frames) on the path from the root to the tip frame that a joint separates from the tip, root
    first; the `limit` nearest the tip."""
    import pinocchio as pin

    names, f, seen = [], tip_id, set()
    tip_joint = int(model.frames[tip_id].parentJoint)
    while f not in seen:
        seen.add(f)
        fr = model.frames[f]
        if fr.type == pin.FrameType.BODY and int(fr.parentJoint) != tip_joint:
            names.append(fr.name)
        if f == 0:
            break
        f = int(fr.parentFrame)
    names = names[::-1]
    return (["..."] if len(names) > limit else []) + names[-limit:]


def _joint_kind(shortname: str) -> str:
    if shortname in REVOLUTE_JOINTS:
        return "revolute"
    if shortname in CONTINUOUS_JOINTS:
        return "continuous"
    if shortname.startswith("JointModelMimic"):
        return "mimic"
    return _KIND.get(shortname, shortname)


# import -------------------------------------------------------------------------------------------------
def model_mimic_joints(model: "pinocchio.Model") -> dict[str, Optional[str]]:
    """The mimic joints a Pinocchio model knows of, as {follower: leader}.

    Only a model built with `mimic=True` (Pinocchio >= 3.4) has any: its followers are `JointModelMimic` joints,
    paired with their leaders by `model.mimicking_joints` / `model.mimicked_joints`. A model built with
    `mimic=False` (the default of `buildModelFromUrdf`) has none: its mimic joints are ordinary joints.
    """
    out: dict[str, Optional[str]] = {}
    for j in range(1, model.njoints):
        if _joint_kind(model.joints[j].shortname()) == "mimic":
            out[model.names[j]] = None
    followers = list(getattr(model, "mimicking_joints", []) or [])
    leaders = list(getattr(model, "mimicked_joints", []) or [])
    for f, lead in zip(followers, leaders):
        out[model.names[int(f)]] = model.names[int(lead)]
    return out


def as_mimic_map(mimic_joints: MimicJoints) -> dict[str, Optional[str]]:
    if isinstance(mimic_joints, Mapping):
        return {str(k): (None if v is None else str(v)) for k, v in mimic_joints.items()}
    return {str(k): None for k in mimic_joints}


def _check_mimic(model, ids: list[int], mimic: Mapping[str, Optional[str]], base_name: str, tip: str) -> None:
    """`UnsupportedJoint` if a chain joint is a mimic joint, or a mimic joint's leader is a chain joint."""
    chain_names = [model.names[j] for j in ids]
    where = f"the chain '{base_name}' -> '{tip}' of model '{model.name}'"
    for jn in chain_names:
        if jn in mimic:
            lead = mimic[jn]
            raise UnsupportedJoint(
                f"joint '{jn}' (mimic{f' of {lead!r}' if lead else ''}) lies on {where}; morphik solves every chain "
                f"angle as free, but a mimic joint follows its leader. Choose a base below it or a tip above it")
    on_chain = set(chain_names)
    for follower, lead in mimic.items():
        if lead is not None and lead in on_chain:
            raise UnsupportedJoint(
                f"joint '{follower}' mimics chain joint '{lead}' of {where}; mimic joints tied to the chain are not "
                f"supported (morphik solves the chain's angles as free and does not move followers along). "
                f"Choose a base or tip whose chain does not include '{lead}'")


def _limits(model, j: int, base_name: str, tip: str) -> tuple[float, float]:
    """The bounded revolute joint j's limits: "no limit" sides become +-pi, lower > upper is `InvalidChain`."""
    jm = model.joints[j]
    lo, hi = float(model.lowerPositionLimit[jm.idx_q]), float(model.upperPositionLimit[jm.idx_q])
    free_lo, free_hi = not (np.isfinite(lo) and abs(lo) < NO_LIMIT), not (np.isfinite(hi) and abs(hi) < NO_LIMIT)
    if free_lo and free_hi:
        return -np.pi, np.pi  # unlimited revolute joint: treat like a continuous one
    if free_lo:
        return hi - 2 * np.pi, hi
    if free_hi:
        return lo, lo + 2 * np.pi
    if lo > hi:
        raise InvalidChain(f"joint '{model.names[j]}' on the chain '{base_name}' -> '{tip}' of model '{model.name}' "
                           f"has lower limit {lo:g} above upper limit {hi:g}; fix the limits in the model")
    return lo, hi


def chain_parts_from_pinocchio(model: "pinocchio.Model", tip: str, base: Optional[str] = None,
                               q_ref: Optional[np.ndarray] = None, *, name: Optional[str] = None,
                               mimic_joints: MimicJoints = ()) -> dict[str, Any]:
    """The chain of every joint on the path base -> tip of a Pinocchio model, as `Chain`'s arguments.

    Plain arrays, not a `Chain`, so this module stays below `chain` (`Chain.from_pinocchio` builds the chain
    from them; `importers.chain_from_pinocchio` is the free function).

    Mimic joints are found from the model itself only when it was built with `mimic=True`; a model built with
    Pinocchio's default `mimic=False` cannot carry that information, so pass `mimic_joints` (e.g.
    `urdf_mimic_joints(path)`) or use `chain_from_urdf` / `import_chain` with the URDF path.

    Args:
        model: the robot.
        tip: name of the tool frame (a body, a URDF fixed joint, an operational frame, ...).
        base: name of the frame the chain is expressed in; default the model root ("universe").
        q_ref: (nq,) configuration of the joints off the chain; default `pinocchio.neutral(model)`.
            Its values for the chain joints are ignored (the chain's zero is the robot's joint zero).
        name: a label for the chain; default "<model>:<base>-><tip>".
        mimic_joints: mimic joints the model does not know of, {follower: leader} or follower names (a URDF
            read without Pinocchio's mimic option turns them into ordinary joints; `chain_from_urdf` passes
            them from the file). Joined with `model_mimic_joints(model)`.

    Returns:
        `Chain`'s keyword arguments: `w, p, lower, upper, M, name, joint_names` and a `PinocchioMap`
        (`pinocchio_map`, behind `chain.to_pinocchio_q` / `from_pinocchio_q`).

    Raises:
        UnknownFrame: tip or base is not a frame of the model.
        InvalidChain: the base is not an ancestor of the tip, there is no joint between them, or a chain
            joint's lower limit is above its upper limit.
        UnsupportedJoint: a chain joint is not revolute or continuous (prismatic, planar, spherical, ...), is a
            mimic joint, or is the leader of a mimic joint.
    """
    import pinocchio as pin

    tip_id = frame_id(model, tip, "tip")
    base_id = 0 if base is None else frame_id(model, base, "base")
    base_name = model.frames[base_id].name
    if tip_id == base_id:
        raise InvalidChain(f"tip and base are the same frame '{tip}' in model '{model.name}': the base is the frame "
                           f"the chain starts from, the tip the tool frame it ends at")
    ids = _path(model, tip_id, base_id, tip, base_name)
    if not ids:
        raise InvalidChain(f"no joint between base frame '{base_name}' and tip frame '{tip}' in model '{model.name}' "
                           f"(both move with joint '{model.names[int(model.frames[tip_id].parentJoint)]}'); "
                           + _further_up(model, tip_id))
    mimic = {**model_mimic_joints(model), **as_mimic_map(mimic_joints)}
    _check_mimic(model, ids, mimic, base_name, tip)
    for j in ids:
        sn = model.joints[j].shortname()
        kind = _joint_kind(sn)
        if kind not in ("revolute", "continuous"):
            raise UnsupportedJoint(
                f"joint '{model.names[j]}' ({kind}, {sn}) lies on the chain '{base_name}' -> '{tip}' of model "
                f"'{model.name}'; chain joints must be {_SUPPORTED_TEXT}. Choose a base below it or a tip above it "
                f"(joints off the chain are held at q_ref)")

    if q_ref is None:
        q_ref = pin.neutral(model)
    q_ref = np.array(q_ref, dtype=np.float64).reshape(-1)
    if q_ref.shape[0] != model.nq:
        raise InvalidArgument(f"q_ref must have shape ({model.nq},) for model '{model.name}', got {q_ref.shape}")
    if not np.all(np.isfinite(q_ref)):
        raise InvalidArgument("q_ref contains NaN or inf")

    n = len(ids)
    idx_q = np.array([model.joints[j].idx_q for j in ids], dtype=np.int64)
    idx_v = np.array([model.joints[j].idx_v for j in ids], dtype=np.int64)
    continuous = np.array([_joint_kind(model.joints[j].shortname()) == "continuous" for j in ids], dtype=bool)
    q0 = q_ref.copy()
    q0[idx_q[~continuous]] = 0.0
    q0[idx_q[continuous]] = 1.0
    q0[idx_q[continuous] + 1] = 0.0

    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    oMb = data.oMf[base_id]
    Rb, tb = oMb.rotation, oMb.translation
    w, p = np.zeros((n, 3)), np.zeros((n, 3))
    lower, upper = np.zeros(n), np.zeros(n)
    for k, j in enumerate(ids):
        jm = model.joints[j]
        jd = jm.createData()
        jm.calc(jd, q0[jm.idx_q:jm.idx_q + jm.nq])
        S = np.asarray(jd.S).reshape(6, -1)[:, 0]  # motion subspace in the joint frame: [v; omega]
        axis = S[3:6]
        if np.linalg.norm(axis) < _AXIS_TOL or np.linalg.norm(S[0:3]) > _AXIS_TOL:
            raise UnsupportedJoint(f"joint '{model.names[j]}' ({jm.shortname()}) is not a pure rotation about its "
                                   f"origin; chain joints must be {_SUPPORTED_TEXT}")
        oMi = data.oMi[j]
        w[k] = Rb.T @ (oMi.rotation @ (axis / np.linalg.norm(axis)))
        p[k] = Rb.T @ (oMi.translation - tb)
        if continuous[k]:
            lower[k], upper[k] = -np.pi, np.pi
        else:
            lower[k], upper[k] = _limits(model, j, base_name, tip)
    M = (oMb.actInv(data.oMf[tip_id])).homogeneous

    names = [model.names[j] for j in ids]
    pmap = PinocchioMap(nq=int(model.nq), idx_q=idx_q, idx_v=idx_v, continuous=continuous, q_ref=q_ref,
                        joint_ids=np.array(ids, dtype=np.int64), joint_names=names)
    label = name if name is not None else f"{model.name}:{base_name}->{tip}"
    return dict(w=w, p=p, lower=lower, upper=upper, M=M, name=label, joint_names=names, pinocchio_map=pmap)


def urdf_mimic_joints(path: str) -> dict[str, Optional[str]]:
    """The joints of a URDF file that carry a `<mimic>` element, as {follower: leader} ({} if the file is not
    parseable XML; Pinocchio reports that when it reads the file)."""
    try:
        root = ET.parse(os.fspath(path)).getroot()
    except (ET.ParseError, OSError):
        return {}
    return {j.get("name"): j.find("mimic").get("joint") for j in root.iter("joint") if j.find("mimic") is not None}


def mimic_joint_names(path: str) -> list[str]:
    """Names of the joints of a URDF file that carry a `<mimic>` element ([] if the file is not parseable XML)."""
    return list(urdf_mimic_joints(path))


def load_urdf(path: Any, mimic: bool = False) -> "pinocchio.Model":
    """`pinocchio.buildModelFromUrdf(path, mimic=mimic)` (fixed base) with morphik's errors.

    Raises:
        URDFNotFound: there is no file at `path` (a `FileNotFoundError`).
        InvalidURDF: Pinocchio cannot parse the file (a `ValueError`).
    """
    import pinocchio as pin

    path = os.fspath(path)
    if not os.path.isfile(path):
        what = "is a directory, not a URDF file" if os.path.isdir(path) else "does not exist"
        raise URDFNotFound(f"URDF file '{path}' {what}")
    try:
        return pin.buildModelFromUrdf(path, mimic=mimic)
    except (ValueError, RuntimeError) as e:
        msg = " ".join(str(e).split())
        raise InvalidURDF(f"Pinocchio cannot read the URDF file '{path}': {msg}") from None


def label(path: str, base: Optional[str], tip: str) -> str:
    """The name of a chain read from a URDF file: "<file stem>:<base>-><tip>"."""
    return f"{os.path.splitext(os.path.basename(path))[0]}:{base or 'universe'}->{tip}"


def chain_parts_from_urdf(path: str, tip: str, base: Optional[str] = None) -> dict[str, Any]:
    """The chain base -> tip of a URDF file as `Chain`'s arguments, read with `pinocchio.buildModelFromUrdf`
    (fixed base, mimic joints as ordinary joints, so `to_pinocchio_q` matches that model's q). Joints off the
    chain stay at neutral.

    Raises the errors of `load_urdf` and `chain_parts_from_pinocchio`; a chain joint with a `<mimic>` tag, or
    whose `<mimic>` tag names a chain joint, is `UnsupportedJoint`.
    """
    path = os.fspath(path)
    model = load_urdf(path)
    return chain_parts_from_pinocchio(model, tip, base=base, name=label(path, base, tip),
                                      mimic_joints=urdf_mimic_joints(path))
