"""The layers both networks build alike: the conditioning projection (encoder tokens -> AdaLN modulation) and
the AdaLN-Zero MLP head, attached to a network by `add_conditioning` and `add_head` under the attribute names
that checkpoints store (`cond`, `ada`, `x_in`, `blocks.*`, `final_norm`, `out`), and run by `run_head`."""
from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import nn

__all__ = ["modulate", "HeadBlock", "add_conditioning", "add_head", "run_head", "init_linears"]


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """AdaLN: `x * (1 + scale) + shift`."""
    return x * (1 + scale) + shift


class HeadBlock(nn.Module):
    """One AdaLN-Zero MLP block: `h + gate * MLP(modulate(LN(h), shift, scale))`."""

    def __init__(self, width: int, mlp_mult: int):
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(width, mlp_mult * width), nn.GELU(approximate="tanh"),
                                 nn.Linear(mlp_mult * width, width))

    def forward(self, h: torch.Tensor, shift, scale, gate) -> torch.Tensor:
        return h + gate * self.mlp(modulate(self.norm(h), shift, scale))


def add_conditioning(net: nn.Module, c: Any) -> None:
    """`net.cond` (the flattened tokens -> `c.cond_dim`, SiLU) and `net.ada` (-> the head's modulation, `n_mod`
    = 3 W per block + 2 W for the final norm) from a config with `n_max`, `d_model`, `cond_dim`, `head_width`
    and `head_blocks`."""
    W = c.head_width
    net.cond = nn.Sequential(nn.Linear((c.n_max + 2) * c.d_model, c.cond_dim), nn.SiLU())
    net.n_mod = c.head_blocks * 3 * W + 2 * W
    net.ada = nn.Linear(c.cond_dim, net.n_mod)


def add_head(net: nn.Module, c: Any) -> None:
    """`net.x_in` (joints -> width W), `head_blocks` `HeadBlock`s, the final norm and `net.out` (W -> joints)."""
    W = c.head_width
    net.x_in = nn.Linear(c.n_max, W)
    net.blocks = nn.ModuleList(HeadBlock(W, c.head_mlp_mult) for _ in range(c.head_blocks))
    net.final_norm = nn.LayerNorm(W, elementwise_affine=False, eps=1e-6)
    net.out = nn.Linear(W, c.n_max)


def run_head(net: nn.Module, h: torch.Tensor, chunks: Sequence[torch.Tensor], blocks: Any = None, norm: Any = None,
             out: Any = None) -> torch.Tensor:
    """The head from its input `h (..., W)`: the blocks, each modulated by its 3 `chunks` (shift, scale, gate),
    the final norm modulated by the last 2, and `net.out` in float32 (outside autocast). `blocks`, `norm` and
    `out` name another head of the same shape (default: `net.blocks`, `net.final_norm`, `net.out`)."""
    blocks = net.blocks if blocks is None else blocks
    norm = net.final_norm if norm is None else norm
    out = net.out if out is None else out
    for i, blk in enumerate(blocks):
        h = blk(h, *chunks[3 * i:3 * i + 3])
    h = modulate(norm(h), chunks[-2], chunks[-1])
    with torch.autocast(device_type=h.device.type, enabled=False):
        return out(h.float())


def init_linears(net: nn.Module) -> None:
    """Every linear layer of `net` Xavier-uniform with zero bias, in module order (the first step of both
    networks' initialisation; their embeddings and AdaLN-Zero layers follow)."""
    for m in net.modules():
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
