"""The robot as the networks read it: packed chains as torch tensors (`ChainTensors`), with the normalisation of
joint values by the limits that both networks share (`to_x` / `to_theta`)."""
from __future__ import annotations

from typing import Any, NamedTuple

import torch

from ..errors import InvalidArgument

__all__ = ["ChainTensors", "chain_tensors", "sample_inputs"]


class ChainTensors(NamedTuple):
    """A batch of packed chains as torch tensors: w, p (B,9,3); lower, upper (B,9) rad; M (B,4,4); dof (B,)."""

    w: torch.Tensor
    p: torch.Tensor
    lower: torch.Tensor
    upper: torch.Tensor
    M: torch.Tensor
    dof: torch.Tensor

    def index(self, idx: torch.Tensor) -> "ChainTensors":
        """The chains at `idx` (a gather along the batch)."""
        return ChainTensors(*(x[idx] for x in self))

    def to(self, device=None, dtype=None) -> "ChainTensors":
        """Move (and cast the floating tensors) like `Tensor.to`."""
        return ChainTensors(*(x.to(device=device, dtype=dtype) if x.is_floating_point() else x.to(device=device)
                              for x in self))

    @property
    def mask(self) -> torch.Tensor:
        """(B, 9) bool: the slots that hold a joint."""
        return torch.arange(self.w.shape[1], device=self.w.device)[None, :] < self.dof[:, None]

    def to_x(self, theta: torch.Tensor) -> torch.Tensor:
        """Radians -> the model's normalised joint values (padded slots 0); theta (B, ..., 9)."""
        mid, half = self._mid_half(theta.dim())
        return (theta - mid) / half * self._mask_like(theta.dim())

    def to_theta(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised joint values -> radians (padded slots 0); x (B, ..., 9)."""
        mid, half = self._mid_half(x.dim())
        return (mid + half * x) * self._mask_like(x.dim())

    def _mask_like(self, ndim: int) -> torch.Tensor:
        return self.mask.reshape(self.dof.shape[0], *([1] * (ndim - 2)), -1).to(self.w.dtype)

    def _mid_half(self, ndim: int) -> tuple[torch.Tensor, torch.Tensor]:
        shape = (self.dof.shape[0], *([1] * (ndim - 2)), -1)
        mid = (0.5 * (self.lower + self.upper)).reshape(shape)
        half = (0.5 * (self.upper - self.lower))
        half = torch.where(self.mask & (half > 0), half, torch.ones_like(half)).reshape(shape)
        return mid, half


def chain_tensors(packed: Any, device=None, dtype=torch.float32) -> ChainTensors:
    """`ChainTensors` from a `morphik.robot.chain.PackedChains` (numpy) or anything with the same fields."""
    def f(x):
        return torch.as_tensor(x, dtype=dtype, device=device)
    return ChainTensors(f(packed.w), f(packed.p), f(packed.lower), f(packed.upper), f(packed.M),
                        torch.as_tensor(packed.dof, dtype=torch.long, device=device))


def sample_inputs(chains: Any, targets: Any, like: torch.Tensor) -> tuple[ChainTensors, torch.Tensor]:
    """A network's `sample` arguments as tensors on the device and in the dtype of `like` (one of its
    parameters): `ChainTensors` (from a `PackedChains` too) and targets `(B,4,4)`, one chain per target."""
    if not isinstance(chains, ChainTensors):
        chains = chain_tensors(chains, device=like.device, dtype=like.dtype)
    targets = torch.as_tensor(targets, dtype=like.dtype, device=like.device)
    if targets.dim() == 2:
        targets = targets[None]
    if targets.shape[0] != chains.dof.shape[0]:
        raise InvalidArgument(f"got {targets.shape[0]} targets for {chains.dof.shape[0]} chains")
    return chains, targets
