"""The select stage: one candidate per target, the most accurate or the nearest to a reference configuration."""
from __future__ import annotations

from typing import Optional

import numpy as np

__all__ = ["most_accurate", "nearest", "spread_turns", "turn_joints", "wrapped_distance"]


def wrapped_distance(a: np.ndarray, b: np.ndarray, continuous: Optional[np.ndarray] = None) -> np.ndarray:
    """Per-joint |a - b| (broadcast), with the joints flagged in `continuous` compared modulo 2 pi."""
    d = np.abs(np.asarray(a) - np.asarray(b))
    if continuous is not None and np.any(continuous):
        c = np.asarray(continuous, dtype=bool)
        d[..., c] = np.mod(d[..., c], 2 * np.pi)
        d[..., c] = np.minimum(d[..., c], 2 * np.pi - d[..., c])
    return d


def most_accurate(score: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Column per row of `score (B,S)`: the lowest score among `ok` candidates, else the lowest overall."""
    return np.argmin(np.where(ok, score, score + 1e12), axis=1)


def nearest(angles: np.ndarray, ref: np.ndarray, ok: np.ndarray, score: np.ndarray,
            continuous: Optional[np.ndarray] = None) -> np.ndarray:
    """Column per row: the `ok` candidate of `angles (B,S,n)` nearest `ref (B,n)` (Euclidean over joints,
    continuous joints modulo 2 pi); rows without an `ok` candidate take the most accurate one."""
    dist = np.linalg.norm(wrapped_distance(angles, ref[:, None, :], continuous), axis=2)
    pick = np.argmin(np.where(ok, dist, np.inf), axis=1)
    none = ~ok.any(axis=1)
    if none.any():
        pick[none] = np.argmin(score[none], axis=1)
    return pick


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
