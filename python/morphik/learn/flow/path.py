"""The probability path of MorphIK's flow: straight lines from noise to data (conditional optimal transport)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ...errors import InvalidArgument

__all__ = ["PathSample", "sample_path"]


@dataclass
class PathSample:
    """A point on the path and its velocity; every tensor `(B, S, n)` except `t (B, S)`.

    Attributes:
        x_0: source samples (noise); x_1: target samples (data); t: times in [0, 1];
        x_t: the point `(1 - t) x_0 + t x_1`; dx_t: its velocity `x_1 - x_0` (the regression target).
    """

    x_0: torch.Tensor
    x_1: torch.Tensor
    t: torch.Tensor
    x_t: torch.Tensor
    dx_t: torch.Tensor


def sample_path(x_0: torch.Tensor, x_1: torch.Tensor, t: torch.Tensor) -> PathSample:
    """The linear path at times `t (B, S)` between `x_0` and `x_1`, both `(B, S, n)`."""
    if not (x_0.shape == x_1.shape and t.shape == x_0.shape[:-1]):
        raise InvalidArgument(f"x_0 {tuple(x_0.shape)} and x_1 {tuple(x_1.shape)} must match, and t {tuple(t.shape)} "
                         f"must be their shape without the last axis")
    tt = t[..., None]
    return PathSample(x_0=x_0, x_1=x_1, t=t, x_t=(1 - tt) * x_0 + tt * x_1, dx_t=x_1 - x_0)
