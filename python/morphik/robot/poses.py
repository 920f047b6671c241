"""`as_poses` and `as_batch`: the one check of pose and of configuration batches, used by `Chain` and `Solver` alike.

A pose is a rigid transform: a finite 4x4 matrix whose upper-left 3x3 block is a rotation (R R^T = I,
det R = +1, to `ROTATION_TOLERANCE`) and whose bottom row is `[0, 0, 0, 1]` (to `BOTTOM_ROW_TOLERANCE`).
Anything else raises `InvalidTarget` with a one-line message naming the offending poses, instead of being
solved as if it were a pose.
"""
from __future__ import annotations

from typing import Any

import numpy as np

import morphik._core as _core
from ..errors import InvalidArgument, InvalidTarget

__all__ = ["as_poses", "as_batch", "ROTATION_TOLERANCE", "BOTTOM_ROW_TOLERANCE"]

ROTATION_TOLERANCE = 1e-6
"""Largest accepted entry of |R R^T - I| and of |det R - 1|."""
BOTTOM_ROW_TOLERANCE = 1e-9
"""Largest accepted deviation of the bottom row from [0, 0, 0, 1]."""
_SHOWN = 10  # how many offending indices a message lists


_EYE3 = np.eye(3)
_BOTTOM = np.array([0.0, 0.0, 0.0, 1.0])


def as_batch(q: Any, n: int, name: str = "q") -> np.ndarray:
    """`q` as a contiguous float64 batch `(B, n)` (a single `(n,)` row becomes `(1, n)`); `InvalidArgument` for
    another shape or a NaN/inf entry. The one check of configuration batches, as `as_poses` is of poses."""
    q = np.asarray(q, dtype=np.float64)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != n:
        raise InvalidArgument(f"{name} must have shape (B, {n}) or ({n},), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InvalidArgument(f"{name} contains NaN or inf")
    return np.ascontiguousarray(q)


def _is_se3(x: Any) -> bool:
    """A `pinocchio.SE3` (duck-typed on `.homogeneous`, so pinocchio is not imported for plain arrays)."""
    return not isinstance(x, np.ndarray) and type(x).__name__ == "SE3" and hasattr(x, "homogeneous")


def _listed(idx: np.ndarray) -> str:
    idx = idx.tolist()
    return f"{idx[:_SHOWN]}" + (f" (and {len(idx) - _SHOWN} more)" if len(idx) > _SHOWN else "")


def as_poses(targets: Any, name: str = "targets", *, allow_empty: bool = False) -> np.ndarray:
    """Targets as a C-contiguous float64 array `(B,4,4)`.

    Args:
        targets: one `pinocchio.SE3`, a list or tuple of them, a (4,4) array or a (B,4,4) array.
        name: what the poses are, for error messages ("targets", "poses", ...).
        allow_empty: accept B = 0 (batch operations such as `Chain.polish` on no rows); user targets never.

    Returns:
        The poses (the input itself when it already is a contiguous float64 (B,4,4) array; never modified).

    Raises:
        InvalidTarget: a wrong shape, an empty batch, NaN or inf entries, a 3x3 block that is not a rotation,
            or a bottom row other than [0, 0, 0, 1].
    """
    if _is_se3(targets):
        targets = np.asarray(targets.homogeneous, dtype=np.float64)[None]
    elif isinstance(targets, (list, tuple)) and targets and all(_is_se3(t) for t in targets):
        targets = np.stack([np.asarray(t.homogeneous, dtype=np.float64) for t in targets])
    try:
        T = np.asarray(targets, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InvalidTarget(f"{name} must be a pinocchio.SE3, a list of them, (4,4) or (B,4,4) numbers; "
                            f"got {type(targets).__name__} ({e})") from None
    if T.ndim == 2:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise InvalidTarget(f"{name} must be a pinocchio.SE3, a list of them, (4,4) or (B,4,4); got shape {T.shape}")
    if T.shape[0] == 0 and not allow_empty:
        raise InvalidTarget(f"{name} is an empty batch (shape {T.shape}); give at least one pose")
    # the compiled check (the same tests as `_numpy_checks`) passes valid batches in one call; what it flags runs
    # the NumPy checks, which raise with the message
    if T.flags.c_contiguous and not _core.pose_defects(T, ROTATION_TOLERANCE, BOTTOM_ROW_TOLERANCE).any():
        return T
    return _numpy_checks(T, name)


def _numpy_checks(T: np.ndarray, name: str) -> np.ndarray:
    """The pose checks in NumPy on a `(B,4,4)` batch: `InvalidTarget` naming the offending poses, else the batch."""
    finite = np.isfinite(T).all(axis=(1, 2))
    if not finite.all():
        raise InvalidTarget(f"{name} {_listed(np.flatnonzero(~finite))} contain NaN or inf")
    bottom = np.abs(T[:, 3, :] - _BOTTOM).max(axis=1)
    bad = np.flatnonzero(bottom > BOTTOM_ROW_TOLERANCE)
    if bad.size:
        raise InvalidTarget(f"{name} {_listed(bad)} have a bottom row other than [0, 0, 0, 1] "
                            f"(first: {T[bad[0], 3].tolist()}); a pose is a rigid transform")
    R = T[:, :3, :3]
    ortho = np.abs(R @ R.transpose(0, 2, 1) - _EYE3).max(axis=(1, 2))
    # det by the triple product: np.linalg.det costs ~20x more on the batch-1 path
    det = (R[:, 0, 0] * (R[:, 1, 1] * R[:, 2, 2] - R[:, 1, 2] * R[:, 2, 1])
           - R[:, 0, 1] * (R[:, 1, 0] * R[:, 2, 2] - R[:, 1, 2] * R[:, 2, 0])
           + R[:, 0, 2] * (R[:, 1, 0] * R[:, 2, 1] - R[:, 1, 1] * R[:, 2, 0]))
    bad = np.flatnonzero((ortho > ROTATION_TOLERANCE) | (np.abs(det - 1.0) > ROTATION_TOLERANCE))
    if bad.size:
        raise InvalidTarget(f"{name} {_listed(bad)} have a 3x3 block that is not a rotation "
                            f"(first: {_rotation_fault(ortho[bad[0]], det[bad[0]])})")
    return np.ascontiguousarray(T)


def _rotation_fault(ortho: float, det: float) -> str:
    """What is wrong with one rotation block: its orthogonality error |R R^T - I|, or its determinant."""
    if ortho > ROTATION_TOLERANCE:
        return f"|R R^T - I| = {ortho:.3g}, not orthonormal (det {det:.6g})"
    return f"det R = {det:.6g}, not +1 (a reflection or a scaled rotation)"


def quaternion_matrix(q: Any, scalar_first: bool = True) -> np.ndarray:
    """Rotation matrices `(..., 3, 3)` of quaternions `(..., 4)`, normalised here: (w, x, y, z) with
    `scalar_first`, else (x, y, z, w) (ROS, URDF tools, Eigen's coeffs()). The one quaternion -> matrix map of
    the package (the zoo's tool orientations and `morphik solve --quat` use it)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    if scalar_first:
        w, x, y, z = np.moveaxis(q, -1, 0)
    else:
        x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)
