"""Integrating a velocity field from the source (t = 0) to the data (t = 1)."""
from __future__ import annotations

from typing import Callable

import torch

from ...errors import InvalidArgument

__all__ = ["euler"]

Velocity = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""`velocity(x_t (B, S, n), t (B, S)) -> v (B, S, n)`."""


def euler(velocity: Velocity, x_0: torch.Tensor, steps: int) -> torch.Tensor:
    """`steps` explicit Euler steps of `dx/dt = velocity(x, t)` from `x_0 (B, S, n)` at t = 0 to t = 1.

    Step k evaluates the field at `t = k / steps` and adds `v / steps`; returns the endpoint (same shape and
    dtype as `x_0`). `steps = 0` returns `x_0`.
    """
    if steps < 0:
        raise InvalidArgument(f"steps must be >= 0, got {steps}")
    x = x_0
    for k in range(steps):
        t = torch.full(x.shape[:-1], k / steps, device=x.device, dtype=x.dtype)
        x = x + velocity(x, t).to(x.dtype) / steps
    return x
