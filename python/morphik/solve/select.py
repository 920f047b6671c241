"""Joint-space distance with continuous joints compared modulo 2 pi: what `closest_to` (C++), the viewer and
the CLI measure "nearest" by. The select stage itself runs in C++ (pipeline.cpp, solver.cpp)."""
from __future__ import annotations

from typing import Optional

import numpy as np

__all__ = ["wrapped_distance"]


def wrapped_distance(a: np.ndarray, b: np.ndarray, continuous: Optional[np.ndarray] = None) -> np.ndarray:
    """Per-joint |a - b| (broadcast), with the joints flagged in `continuous` compared modulo 2 pi."""
    d = np.abs(np.asarray(a) - np.asarray(b))
    if continuous is not None and np.any(continuous):
        c = np.asarray(continuous, dtype=bool)
        d[..., c] = np.mod(d[..., c], 2 * np.pi)
        d[..., c] = np.minimum(d[..., c], 2 * np.pi - d[..., c])
    return d
