"""Exact symmetries of a revolute chain's forward kinematics, used to spread samples over equivalent solutions.

Two kinds, both exact (the same tip pose to rounding) and both free of any model:
- whole turns: a revolute joint has period 2 pi, so on a joint with more than a turn of range (a UR arm's +-2 pi)
  theta and theta + 2 pi k are distinct configurations of one pose;
- wrist (and shoulder) flips: three consecutive axes through one point, the middle one perpendicular to the other
  two, turn the chain beyond them by a rotation that has two decompositions into the three angles (the "wrist
  flip" of a spherical wrist): (a + pi, m - b, c + pi), m = 0 when the outer axes are parallel at the zero
  configuration, pi when all three are perpendicular, and any other value where the zero (the canonical form's
  range middle) sits between (`FlipTriple.mirror`).

A learned prior puts its samples into the solution branches unevenly; `sample()` applies these maps at random,
as a prior that had learned the symmetry would (seeds uniform within the limits have it already).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

import morphik._core as _core

__all__ = ["ChainSymmetries", "FlipTriple", "flip_triples", "turn_joints"]


def turn_joints(lower: np.ndarray, upper: np.ndarray, skip: Optional[np.ndarray] = None) -> np.ndarray:
    """Indices of the joints whose range spans more than one whole turn (2 pi, plus 1e-6 rad: a +-pi joint has
    no second turn but at its very ends), less those flagged in `skip`."""
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    wide = np.isfinite(lo) & np.isfinite(hi) & (hi - lo > 2 * np.pi + 1e-6)
    if skip is not None:
        wide &= ~np.asarray(skip, dtype=bool)
    return np.flatnonzero(wide)


@dataclass(frozen=True)
class FlipTriple:
    """Joints `first, first + 1, first + 2` meet in one point with the middle axis perpendicular to the other two.
    The flip is `(a + pi, mirror - b, c + pi)`; `mirror` is twice the middle angle that turns the third axis onto
    the first: 0 where the outer axes are parallel at the zero configuration (the middle angle negates), +-pi
    where they are perpendicular (pi - middle), anything between where the canonical zero sits elsewhere."""

    first: int
    mirror: float

    def apply(self, theta: np.ndarray) -> np.ndarray:
        """The other decomposition, for every row of `theta (..., n)` (a new array)."""
        out = np.array(theta, dtype=np.float64, copy=True)
        out[..., self.first:self.first + 3] = self.flip(out[..., self.first:self.first + 3])
        return out

    def flip(self, abc: np.ndarray) -> np.ndarray:
        """The three angles `abc (..., 3)` of the triple, flipped (a new array)."""
        return np.stack([abc[..., 0] + np.pi, self.mirror - abc[..., 1], abc[..., 2] + np.pi], axis=-1)


def flip_triples(w: np.ndarray, p: np.ndarray, tol: float = 1e-9) -> list[FlipTriple]:
    """The flip triples of a chain given by unit axes `w (n,3)` and a point on each `p (n,3)` at its zero
    configuration (a product-of-exponentials chain); `tol` in the chain's length unit and in radians. Every
    triple is listed, overlapping ones too (each flip is exact, so applied one after another they stay exact).
    The C++ core finds them (`_core.flip_triples`, cpp/src/symmetry.cpp), the one rule the C++ Solver uses too.

    Why the flip holds: with the middle axis b perpendicular to a and c, `R_b(m) c = a` for the middle angle m
    (`mirror = 2 m`), and `R_a(pi) R_b(x) R_c(pi) = R_b(2 m - x)`, so `R_a(a + pi) R_b(2 m - b) R_c(c + pi) =
    R_a(a) R_b(b) R_c(c)`, and the three screws turn about one point."""
    w = np.ascontiguousarray(w, dtype=np.float64).reshape(-1, 3)
    p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 3)
    return [FlipTriple(int(first), float(mirror)) for first, mirror in _core.flip_triples(w, p, float(tol))]


class ChainSymmetries:
    """Whole turns of the joints `turn_cols` and the flips of `triples` within `[lower, upper]`, applied by
    `spread(theta, rng)`; false when there are none. `of_chain` finds them on a chain (once per `Solver`)."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray, turn_cols: np.ndarray, triples: list[FlipTriple]):
        self.lower = np.ascontiguousarray(lower, dtype=np.float64)
        self.upper = np.ascontiguousarray(upper, dtype=np.float64)
        self.turn_cols = np.asarray(turn_cols, dtype=np.int64)
        self.triples = list(triples)
        self._first = np.array([t.first for t in self.triples], dtype=np.int64)
        self._mirror = np.array([t.mirror for t in self.triples], dtype=np.float64)

    @classmethod
    def of_chain(cls, w: np.ndarray, p: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 skip: Optional[np.ndarray] = None) -> "ChainSymmetries":
        """`turn_joints` (less `skip`) and `flip_triples` of a unit-length chain at its zero configuration."""
        return cls(lower, upper, turn_joints(lower, upper, skip), flip_triples(w, p))

    def __bool__(self) -> bool:
        return bool(len(self.turn_cols) or self.triples)

    def spread(self, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """`theta (..., n)` mapped at random (a new array): each triple flipped with probability 1/2 where its
        flipped angles fit the limits after whole turns, then each joint of `turn_cols` moved to a turn drawn
        uniformly among those within its limits. One C++ call; one integer drawn from `rng`."""
        theta = np.asarray(theta, dtype=np.float64)
        flat = theta.reshape(-1, theta.shape[-1])
        return _core.spread_symmetries(flat, self.lower, self.upper, self.turn_cols, self._first, self._mirror,
                                       int(rng.integers(1 << 63))).reshape(theta.shape)
