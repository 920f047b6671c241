"""The select stage: one candidate per target, the most accurate or the nearest to a reference configuration."""
from __future__ import annotations

from typing import Optional

import numpy as np

__all__ = ["most_accurate", "nearest", "wrapped_distance"]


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

