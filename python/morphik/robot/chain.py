"""`Chain`: a serial revolute arm as screw axes in one base frame, with exact kinematics in C++.

Conventions (see docs/ARCHITECTURE.md): FK is the product of exponentials of the screws `(w_i, -w_i x p_i)`
times the home tool pose `M`; Jacobians are Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian, rows
`[v; omega]`; link points are the moved axis points followed by the tool position.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Optional

import numpy as np

import morphik._core as _core
from .._defaults import SOLVER_DEFAULTS
from ..errors import InvalidArgument, InvalidChain
from .pinocchio import MimicJoints, chain_parts_from_pinocchio, chain_parts_from_urdf
from .poses import as_batch, as_poses

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio

__all__ = ["Chain", "CanonicalChain", "PackedChains", "pack", "network_view", "N_MAX", "MIN_DOF", "MAX_DOF", "DLSResult",
           "DEFAULT_DAMPING"]

N_MAX = 9
"""Joint slots of the padded (packed) representation; the model handles 6 to N_MAX joints."""
MIN_DOF = 6
MAX_DOF = 9
FINGERPRINT_DECIMALS = 6
"""Canonical parameters are rounded to this many decimals before hashing into a fingerprint."""
DEFAULT_DAMPING: float = SOLVER_DEFAULTS["damping"]
"""DLS damping lambda (in the chain's length unit): dq = J^T (J J^T + lambda^2 I)^-1 e. The one default of the
package: `Chain.polish` uses it, and other code that polishes imports it instead of writing the number."""


@dataclass
class DLSResult:
    """Damped least squares output: configurations `q (B,n)` and errors before each step and after the last,
    `position_error (B, steps+1)` (length unit) and `orientation_error (B, steps+1)` (rad); after an early stop
    a row repeats its final errors. `steps (B,)`: the DLS steps each sample took."""

    q: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    steps: Optional[np.ndarray] = None


@dataclass
class Chain:
    """n revolute joints as screw axes in one base frame.

    Attributes:
        w: (n,3) unit axis directions.
        p: (n,3) a point on each axis.
        lower, upper: (n,) joint limits [rad].
        M: (4,4) tool pose in the base frame at q = 0.
        radii: (n,) capsule radius per link (link k runs from axis point k to k+1, the last to the tool);
            defaults to 4% of the reach.
        name: a label for tables and errors.
        joint_names: names of the joints in chain order, when imported.
        pinocchio_map: how chain angles map onto the source Pinocchio model's q (set by the importer).
    """

    w: np.ndarray
    p: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    M: np.ndarray
    radii: Optional[np.ndarray] = None
    name: str = "chain"
    joint_names: Optional[list] = None
    pinocchio_map: Any = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.w = np.ascontiguousarray(np.asarray(self.w, dtype=np.float64).reshape(-1, 3))
        n = self.w.shape[0]
        if n == 0:
            raise InvalidChain(f"chain '{self.name}' has no joints")
        self.p = np.ascontiguousarray(np.asarray(self.p, dtype=np.float64).reshape(n, 3))
        self.lower = np.ascontiguousarray(np.asarray(self.lower, dtype=np.float64).reshape(n))
        self.upper = np.ascontiguousarray(np.asarray(self.upper, dtype=np.float64).reshape(n))
        self.M = np.ascontiguousarray(np.asarray(self.M, dtype=np.float64).reshape(4, 4))
        for key in ("w", "p", "lower", "upper", "M"):
            if not np.all(np.isfinite(getattr(self, key))):
                raise InvalidChain(f"chain '{self.name}': {key} contains NaN or inf")
        norms = np.linalg.norm(self.w, axis=1)
        if np.any(norms < 1e-12):
            raise InvalidChain(f"chain '{self.name}': zero axis direction at joint(s) {np.flatnonzero(norms < 1e-12).tolist()}")
        self.w = self.w / norms[:, None]
        if np.any(self.lower > self.upper):
            bad = np.flatnonzero(self.lower > self.upper).tolist()
            names = self.joint_names if self.joint_names is not None and len(self.joint_names) == n else None
            which = ", ".join(f"'{names[i]}'" if names else str(i) for i in bad)
            raise InvalidChain(f"chain '{self.name}': lower limit above upper limit at joint(s) {which} "
                               f"(lower {self.lower[bad].tolist()}, upper {self.upper[bad].tolist()})")
        if self.radii is None:
            self.radii = np.full(n, 0.04 * max(self.reach, 1e-9))
        self.radii = np.ascontiguousarray(np.asarray(self.radii, dtype=np.float64).reshape(n))

    # basic properties ---------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of joints."""
        return self.w.shape[0]

    @property
    def reach(self) -> float:
        """Total chain length: the canonical path through the axis points plus the tool segment."""
        return float(_core.reach(self.w, self.p, self.M))

    @property
    def mid(self) -> np.ndarray:
        """Middle of each joint's range (the canonical zero)."""
        return 0.5 * (self.lower + self.upper)

    # kinematics ----------------------------------------------------------------------------------
    def fk(self, q: Any) -> np.ndarray:
        """Tool poses `(B,4,4)` in the base frame for configurations `q (B,n)` [rad]."""
        return _core.fk(self.w, self.p, self.M, as_batch(q, self.n))

    def jacobian(self, q: Any) -> np.ndarray:
        """Jacobians `(B,6,n)`: rows [v; omega] of the tool point, both in the base frame (LOCAL_WORLD_ALIGNED)."""
        return _core.fk_jacobian(self.w, self.p, self.M, as_batch(q, self.n))[1]

    def fk_jacobian(self, q: Any) -> tuple[np.ndarray, np.ndarray]:
        """FK and Jacobian in one pass: `(T (B,4,4), J (B,6,n))`."""
        return _core.fk_jacobian(self.w, self.p, self.M, as_batch(q, self.n))

    def link_points(self, q: Any) -> np.ndarray:
        """`(B, n+1, 3)`: each axis point moved by the joints before it, then the tool position."""
        return _core.link_points(self.w, self.p, self.M, as_batch(q, self.n))

    def random_q(self, count: int, rng: Optional[np.random.Generator] = None) -> np.ndarray:
        """`count` configurations uniform within the limits."""
        rng = np.random.default_rng() if rng is None else rng
        return rng.uniform(self.lower, self.upper, size=(count, self.n))

    def within_limits(self, q: Any, tol: float = 1e-9) -> np.ndarray:
        """`(B,)` whether each configuration lies within the joint limits."""
        q = as_batch(q, self.n)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=1)

    def pose_error(self, q: Any, targets: Any) -> tuple[np.ndarray, np.ndarray]:
        """Position (length unit) and orientation (rad) error norms `(B,)` of `fk(q)` against `targets`."""
        T = self.fk(q)
        return pose_error(T, as_poses(targets, allow_empty=True))

    # polishing and collisions --------------------------------------------------------------------
    def polish(self, q0: Any, targets: Any, steps: int = 3, damping: float = DEFAULT_DAMPING,
               pos_weight: float = 1.0, rot_weight: float = 1.0, adaptive: bool = True,
               pos_tol: float = 0.0, rot_tol: float = 0.0) -> DLSResult:
        """Damped least squares from `q0 (B,n)` towards `targets (B,4,4)`; one step is one linear solve.

        Each step solves dq = J^T (J J^T + damping^2 I)^-1 W e with the 6-D error e = [dp; R log3(R^T R*)]
        (W = diag(pos_weight, rot_weight)), then clamps to the joint limits. With `adaptive`, damping^2 is
        scaled by min(1, |e| / 0.1): plain DLS far from the target, Gauss-Newton-fast convergence near it.
        A weight of 0 drops that part from the step and from convergence (rot_weight=0: a position-only target).
        Early stop: a sample stops once its position error is below `pos_tol` and its orientation error below
        `rot_tol` (a part with weight 0 counts as met; a tolerance of 0 is never met, so both 0 means all steps).
        """
        q0 = as_batch(q0, self.n, "q0")
        T = as_poses(targets, allow_empty=True)
        if T.shape[0] != q0.shape[0]:
            raise InvalidArgument(f"q0 has {q0.shape[0]} rows but targets has {T.shape[0]}")
        if steps < 0:
            raise InvalidArgument("steps must be >= 0")
        return self.dls(q0, T, steps, damping, pos_weight, rot_weight, adaptive, pos_tol, rot_tol)

    def dls(self, q0: np.ndarray, targets: np.ndarray, steps: int, damping: float = DEFAULT_DAMPING,
            pos_weight: float = 1.0, rot_weight: float = 1.0, adaptive: bool = True, pos_tol: float = 0.0,
            rot_tol: float = 0.0, active_set: bool = False) -> DLSResult:
        """`polish` without its input checks, on contiguous float64 `q0 (B,n)` and `targets (B,4,4)` that the
        caller has checked: the one wrapper of the C++ DLS (`polish` and the solve stages' `Polisher` use it).
        `active_set`: a joint at a limit that a step pushes outwards sits that step out."""
        q, ep, eo, taken = _core.dls(self.w, self.p, self.M, self.lower, self.upper, q0, targets, int(steps),
                                     float(damping), float(pos_weight), float(rot_weight), bool(adaptive),
                                     pos_tol=float(pos_tol), rot_tol=float(rot_tol), return_steps=True,
                                     active_set=bool(active_set))
        return DLSResult(q, ep, eo, taken)

    def self_collision(self, q: Any, radii: Optional[np.ndarray] = None, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Capsule self-collision: `(collides (B,) bool, min_distance (B,))` over non-adjacent link pairs."""
        r = self.radii if radii is None else np.ascontiguousarray(np.asarray(radii, dtype=np.float64).reshape(self.n))
        return _core.self_collision(self.w, self.p, self.M, as_batch(q, self.n), r, float(margin))

    # canonical form --------------------------------------------------------------------------------
    def canonical(self) -> "CanonicalChain":
        """The canonical chain (unit length, canonical frame) and the maps back to this chain."""
        d = _core.canonicalize(self.w, self.p, self.lower, self.upper, self.M)
        radii = None if self.radii is None else self.radii * d["scale"]
        chain = Chain(d["w"], d["p"], d["lower"], d["upper"], d["M"], radii=radii, name=self.name + " (canonical)")
        return CanonicalChain(chain=chain, base=d["base"], flips=d["flips"], offsets=d["offsets"], scale=float(d["scale"]))

    def fingerprint(self) -> str:
        """A stable hash of the canonical parameters: equal for the same robot in any base frame or joint convention."""
        return self.canonical().fingerprint()

    def parameter_vector(self) -> np.ndarray:
        """(w, p, lower, upper, M) flattened: the vector the canonical tie-break and fingerprints compare."""
        return np.concatenate([self.w.ravel(), self.p.ravel(), self.lower, self.upper, self.M.ravel()])

    # Pinocchio ------------------------------------------------------------------------------------
    @classmethod
    def from_pinocchio(cls, model: "pinocchio.Model", tip: str, base: Optional[str] = None,
                       q_ref: Optional[np.ndarray] = None, *, name: Optional[str] = None,
                       mimic_joints: MimicJoints = ()) -> "Chain":
        """The chain of every joint on the path base->tip of a Pinocchio model (others held at `q_ref`).

        A mimic joint on the chain, or mimicking a chain joint, raises `UnsupportedJoint`. The model itself
        carries mimic joints only when built with `mimic=True`; one built by `buildModelFromUrdf(path)` (mimic
        False, Pinocchio's default) cannot, so use `Chain.from_urdf(path, ...)` or pass
        `mimic_joints=morphik.robot.pinocchio.urdf_mimic_joints(path)`. Arguments and errors: those of
        `pinocchio_import.chain_parts_from_pinocchio`.
        """
        return cls(**chain_parts_from_pinocchio(model, tip, base=base, q_ref=q_ref, name=name,
                                                mimic_joints=mimic_joints))

    @classmethod
    def from_urdf(cls, path: str, tip: str, base: Optional[str] = None) -> "Chain":
        """The chain base->tip of a URDF file (read with Pinocchio; its `<mimic>` tags are checked).

        Raises `URDFNotFound` (a FileNotFoundError) for a missing file and `InvalidURDF` for an unreadable one,
        besides the errors of `from_pinocchio`."""
        return cls(**chain_parts_from_urdf(path, tip, base=base))

    def to_pinocchio_q(self, q: Any) -> np.ndarray:
        """Chain angles `(B,n)` -> Pinocchio configurations `(B, model.nq)` of the source model."""
        return self._require_map().to_pinocchio_q(as_batch(q, self.n))

    def from_pinocchio_q(self, q: Any) -> np.ndarray:
        """Pinocchio configurations `(B, model.nq)` -> chain angles `(B,n)`."""
        return self._require_map().from_pinocchio_q(q)

    def _require_map(self):
        if self.pinocchio_map is None:
            raise InvalidChain(f"chain '{self.name}' was not imported from Pinocchio: no q mapping")
        return self.pinocchio_map


@dataclass
class CanonicalChain:
    """A canonical chain plus what maps it back to the original: `q = flips * theta + offsets`,
    `T_orig = base @ unscale(T_canon)` (translation divided by `scale`)."""

    chain: Chain
    base: np.ndarray
    flips: np.ndarray
    offsets: np.ndarray
    scale: float

    def to_original_q(self, theta: Any) -> np.ndarray:
        """Canonical angles -> the original chain's angles."""
        return np.asarray(theta) * self.flips + self.offsets

    def to_canonical_q(self, q: Any) -> np.ndarray:
        """Original angles -> canonical angles."""
        return (np.asarray(q) - self.offsets) * self.flips

    def to_canonical_pose(self, T: Any) -> np.ndarray:
        """Poses in the original base frame -> poses of the canonical chain."""
        T = as_poses(T, "poses", allow_empty=True)
        out = np.linalg.inv(self.base) @ T
        out[:, :3, 3] *= self.scale
        return out

    def to_original_pose(self, T: Any) -> np.ndarray:
        """Poses of the canonical chain -> poses in the original base frame."""
        T = np.array(as_poses(T, "poses", allow_empty=True))
        T[:, :3, 3] /= self.scale
        return self.base @ T

    def fingerprint(self) -> str:
        """Hash of the rounded canonical parameters (with the DoF)."""
        v = np.round(self.chain.parameter_vector(), FINGERPRINT_DECIMALS) + 0.0  # +0.0 folds -0 into 0
        h = hashlib.sha1(f"{self.chain.n}:".encode() + v.astype("<f8").tobytes()).hexdigest()
        return h[:16]


def pose_error(T: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and orientation (rotation angle, rad) error norms between pose batches `(B,4,4)`."""
    dp = np.linalg.norm(targets[:, :3, 3] - T[:, :3, 3], axis=1)
    R = np.einsum("bji,bjk->bik", T[:, :3, :3], targets[:, :3, :3])
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    # arccos loses precision near 0; use atan2 of the skew part for accuracy
    s = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    sin = 0.5 * np.linalg.norm(s, axis=1)
    return dp, np.arctan2(sin, cos)


@dataclass
class PackedChains:
    """Chains padded to N_MAX joint slots (slots >= dof are zero, which is the identity in FK)."""

    w: np.ndarray
    p: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    M: np.ndarray
    dof: np.ndarray
    radii: np.ndarray

    def __len__(self) -> int:
        return int(self.dof.shape[0])

    def subset(self, index: Any) -> "PackedChains":
        """The chains at `index` (an array of indices, a slice or a mask)."""
        return PackedChains(*(np.ascontiguousarray(getattr(self, k)[index]) for k in
                              ("w", "p", "lower", "upper", "M", "dof", "radii")))

    def chain(self, i: int) -> Chain:
        """Chain i, unpadded."""
        n = int(self.dof[i])
        return Chain(self.w[i, :n], self.p[i, :n], self.lower[i, :n], self.upper[i, :n], self.M[i],
                     radii=self.radii[i, :n], name=f"packed[{i}]")

    @staticmethod
    def concatenate(parts: list["PackedChains"]) -> "PackedChains":
        """One PackedChains holding all of `parts` in order."""
        return PackedChains(*(np.concatenate([getattr(x, k) for x in parts]) for k in
                              ("w", "p", "lower", "upper", "M", "dof", "radii")))


def network_view(chain: Chain) -> Chain:
    """`chain` as the network sees it: each joint's range capped at one turn around its middle, [mid - pi,
    mid + pi] (the C++ `network_view`). The network was trained on ranges of at most one turn (the zoo's
    half-ranges reach pi); a joint with more (a UR arm's +-2 pi) draws every arm shape within one turn, and its
    seeds stay within the true limits."""
    mid = 0.5 * (chain.lower + chain.upper)
    lower, upper = np.maximum(chain.lower, mid - np.pi), np.minimum(chain.upper, mid + np.pi)
    if np.array_equal(lower, chain.lower) and np.array_equal(upper, chain.upper):
        return chain
    return replace(chain, lower=lower, upper=upper)


def pack(chains: list[Chain], n_max: int = N_MAX) -> PackedChains:
    """Pad a list of chains into arrays with `n_max` joint slots."""
    R = len(chains)
    out = PackedChains(np.zeros((R, n_max, 3)), np.zeros((R, n_max, 3)), np.zeros((R, n_max)), np.zeros((R, n_max)),
                       np.zeros((R, 4, 4)), np.zeros(R, dtype=np.int64), np.zeros((R, n_max)))
    for i, c in enumerate(chains):
        if c.n > n_max:
            raise InvalidChain(f"chain '{c.name}' has {c.n} joints; at most {n_max} fit")
        out.w[i, :c.n], out.p[i, :c.n] = c.w, c.p
        out.lower[i, :c.n], out.upper[i, :c.n] = c.lower, c.upper
        out.M[i], out.dof[i], out.radii[i, :c.n] = c.M, c.n, c.radii
    return out
