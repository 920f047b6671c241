"""Exact symmetries of a revolute chain's forward kinematics, used to spread samples over equivalent solutions.

Two kinds, both exact (the same tip pose to rounding) and both free of any model:
- whole turns: a revolute joint has period 2 pi, so on a joint with more than a turn of range (a UR arm's +-2 pi)
  theta and theta + 2 pi k are distinct configurations of one pose;
- wrist (and shoulder) flips: three consecutive axes through one point, the middle one perpendicular to the other
  two, turn the chain beyond them by a rotation that has two decompositions into the three angles (the "wrist
  flip" of a spherical wrist): (a + pi, -b, c + pi) when the outer axes are parallel, (a + pi, pi - b, c + pi)
  when all three are perpendicular.

A learned prior puts its samples into the solution branches unevenly; `sample()` applies these maps at random,
as a prior that had learned the symmetry would (seeds uniform within the limits have it already).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

__all__ = ["FlipTriple", "flip_triples", "spread_flips", "spread_turns", "turn_joints"]

def turn_joints(lower: np.ndarray, upper: np.ndarray, skip: Optional[np.ndarray] = None) -> np.ndarray:
    """Indices of the joints whose range spans more than one whole turn (2 pi, plus 1e-6 rad: a +-pi joint has
    no second turn but at its very ends), less those flagged in `skip`."""
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    wide = np.isfinite(lo) & np.isfinite(hi) & (hi - lo > 2 * np.pi + 1e-6)
    if skip is not None:
        wide &= ~np.asarray(skip, dtype=bool)
    return np.flatnonzero(wide)


def spread_turns(theta: np.ndarray, lower: np.ndarray, upper: np.ndarray, rng: np.random.Generator,
                 cols: Optional[np.ndarray] = None) -> np.ndarray:
    """`theta (..., n)` with each joint moved by a whole turn, 2 pi k, drawn uniformly among the turns that keep it
    within `[lower, upper]` (in place where `theta` is a float64 array; returned).

    A revolute joint's forward kinematics has period 2 pi, so every such configuration reaches the same pose
    exactly; on a joint whose range spans more than a turn (a UR arm's +-2 pi) they are distinct configurations
    (another cable wrap, another start for a trajectory). A learned prior places its samples in one turn; this
    spreads them over all of them, as seeds uniform within the limits are. `cols`: the joints to move (None:
    `turn_joints(lower, upper)`; continuous joints belong in its `skip`, as they compare modulo 2 pi anyway)."""
    theta = np.asarray(theta, dtype=np.float64)
    cols = turn_joints(lower, upper) if cols is None else np.asarray(cols, dtype=np.int64)
    if len(cols) == 0:
        return theta
    two_pi = 2 * np.pi
    lo, hi = np.asarray(lower, dtype=np.float64)[cols], np.asarray(upper, dtype=np.float64)[cols]
    t = theta[..., cols]
    k_lo = np.ceil((lo - t) * (1 / two_pi) - 1e-12)
    count = np.floor((hi - t) * (1 / two_pi) + 1e-12) - k_lo + 1  # >= 1 for t within the limits
    shifted = t + two_pi * (k_lo + np.floor(rng.random(t.shape) * np.maximum(count, 1)))
    theta[..., cols] = np.where((shifted >= lo) & (shifted <= hi), shifted, t)
    return theta


@dataclass(frozen=True)
class FlipTriple:
    """Joints `first, first + 1, first + 2` meet in one point with the middle axis perpendicular to the others;
    `parallel`: the outer two are parallel (the middle angle negates) rather than perpendicular (pi - middle)."""

    first: int
    parallel: bool

    def apply(self, theta: np.ndarray) -> np.ndarray:
        """The other decomposition, for every row of `theta (..., n)` (a new array)."""
        out = np.array(theta, dtype=np.float64, copy=True)
        out[..., self.first:self.first + 3] = self.flip(out[..., self.first:self.first + 3])
        return out

    def flip(self, abc: np.ndarray) -> np.ndarray:
        """The three angles `abc (..., 3)` of the triple, flipped (a new array)."""
        a, b, c = abc[..., 0] + np.pi, (-abc[..., 1] if self.parallel else np.pi - abc[..., 1]), abc[..., 2] + np.pi
        return np.stack([a, b, c], axis=-1)

def flip_triples(w: np.ndarray, p: np.ndarray, length: float = 1.0, tol: float = 1e-9) -> list[FlipTriple]:
    """The flip triples of a chain given by unit axes `w (n,3)` and a point on each `p (n,3)` at its zero
    configuration (a product-of-exponentials chain); `tol` in units of `length` and in radians. Triples do not
    overlap (scanned from the base)."""
    w, p = np.asarray(w, dtype=np.float64), np.asarray(p, dtype=np.float64)
    out: list[FlipTriple] = []
    i = 0
    while i + 2 < len(w):
        a, b, c = w[i], w[i + 1], w[i + 2]
        perp = abs(a @ b) < tol and abs(b @ c) < tol
        parallel = np.linalg.norm(np.cross(a, c)) < tol
        if perp and (parallel or abs(a @ c) < tol) and _meet(w[i:i + 3], p[i:i + 3], tol * length):
            out.append(FlipTriple(i, bool(parallel)))
            i += 3
        else:
            i += 1
    return out


def _meet(w: np.ndarray, p: np.ndarray, tol: float) -> bool:
    """Whether lines `p_k + t w_k` pass through one point (within `tol`): the least-squares point's distance to each."""
    P = np.eye(3)[None] - w[:, :, None] * w[:, None, :]  # projectors orthogonal to each axis
    A, rhs = P.sum(axis=0), np.einsum("kij,kj->i", P, p)
    x = np.linalg.lstsq(A, rhs, rcond=None)[0]
    return bool(np.all(np.linalg.norm(np.einsum("kij,kj->ki", P, x[None] - p), axis=1) < tol))


def spread_flips(theta: np.ndarray, triples: list[FlipTriple], lower: np.ndarray, upper: np.ndarray,
                 rng: np.random.Generator) -> np.ndarray:
    """`theta (..., n)` with each triple flipped in about half the rows (in place where `theta` is a float64
    array; returned). A flipped row whose angles leave `[lower, upper]` is brought back by whole turns where one
    fits, and keeps its original angles otherwise."""
    theta = np.asarray(theta, dtype=np.float64)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    two_pi = 2 * np.pi
    for t in triples:
        cols = slice(t.first, t.first + 3)
        l, h = lo[cols], hi[cols]
        flipped = t.flip(theta[..., cols])
        flipped = np.where(np.isfinite(l), flipped - two_pi * np.floor((flipped - l) / two_pi), flipped)  # lowest turn >= lower
        pick = np.all(flipped <= h, axis=-1) & (rng.random(flipped.shape[:-1]) < 0.5)
        theta[..., cols] = np.where(pick[..., None], flipped, theta[..., cols])
    return theta
