"""The MorphIK network: robot-geometry tokens -> pre-LN transformer encoder -> AdaLN-Zero flow-matching head.

Tokens (paper, "Model Architecture"): one geometry token per joint (axis direction `w`, axis point `p`, limits,
plus a learned joint-index embedding), one TCP token (home tool pose: position + 6-D rotation) and one query
token (target pose: position + 6-D rotation); joint tokens are padded and masked to `n_max` = 9. The encoder's
`n_max + 2` outputs are flattened into the conditioning vector of an MLP flow head with AdaLN-Zero blocks.

Cheap conditioning: `encode` runs the encoder and the AdaLN projection once per target; `velocity` then
evaluates any number of (x_t, t) draws per target, adding only a small per-sample time projection.

Joint values are normalised by their limits inside the model: `x = (theta - mid) / half_range`, so the
data lies in [-1, 1] per joint; the flow runs in x and `sample` returns radians.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple, Optional

import torch
from torch import nn

from .blocks import add_conditioning, add_head, init_linears, run_head
from .flow import euler
from .kinematics import rotation_6d
from .tokens import ChainTensors, sample_inputs
from ..errors import InvalidArgument

__all__ = ["ModelConfig", "MODEL_PRESETS", "MorphIK", "Conditioning"]


@dataclass
class ModelConfig:
    """Sizes of the encoder and the flow head (all dimensions in features)."""

    d_model: int = 64          # encoder token width
    n_layers: int = 3          # encoder layers
    n_heads: int = 4
    ff_mult: int = 4           # encoder feed-forward width = ff_mult * d_model
    cond_dim: int = 256        # conditioning vector after projecting the flattened encoder output
    head_width: int = 256      # flow-head hidden width
    head_blocks: int = 3       # AdaLN-Zero MLP blocks
    head_mlp_mult: int = 2     # block MLP width = head_mlp_mult * head_width
    time_dim: int = 64         # time-embedding width
    time_mode: str = "adaln"   # "adaln": t also modulates every block (per-sample projection); "add": t added to h
    n_max: int = 9

    @classmethod
    def tiny(cls) -> "ModelConfig":
        """A model small enough for tests (seconds on one CPU core)."""
        return cls(**MODEL_PRESETS["tiny"])


MODEL_PRESETS: dict[str, dict[str, Any]] = {
    # for tests
    "tiny": dict(d_model=32, n_layers=1, n_heads=2, ff_mult=2, cond_dim=64, head_width=64, head_blocks=2,
                 head_mlp_mult=2, time_dim=32),
    # CPU presets (2 cores); see scripts/bench.py train and models/*.md for the measurements
    "cpu-xs": dict(d_model=64, n_layers=3, n_heads=4, ff_mult=4, cond_dim=256, head_width=256, head_blocks=3,
                   head_mlp_mult=2, time_dim=64),
    "cpu-s": dict(d_model=96, n_layers=3, n_heads=4, ff_mult=4, cond_dim=384, head_width=384, head_blocks=3,
                  head_mlp_mult=2, time_dim=64),
    # paper scale (GPU)
    "paper": dict(d_model=256, n_layers=6, n_heads=8, ff_mult=4, cond_dim=1024, head_width=1024, head_blocks=6,
                  head_mlp_mult=2, time_dim=256),
}


class Conditioning(NamedTuple):
    """What `encode` computes once per target: AdaLN modulation `(B, blocks*3W + 2W)` and the joint mask (B,9)."""

    ada: torch.Tensor
    mask: torch.Tensor


def timestep_features(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal features `(..., dim)` of flow times t in [0, 1]."""
    half = dim // 2
    freqs = torch.exp(-math.log(1000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    a = (t.float()[..., None] * 1000.0) * freqs
    return torch.cat([torch.cos(a), torch.sin(a)], dim=-1)


class MorphIK(nn.Module):
    """Encoder + flow head; `sample` turns (chains, targets) into joint configurations."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = c = config
        d, W = c.d_model, c.head_width
        self.joint_in = nn.Linear(8, d)          # w (3), p (3), lower, upper
        self.joint_index = nn.Embedding(c.n_max, d)
        self.tcp_in = nn.Linear(9, d)            # position (3), 6-D rotation
        self.query_in = nn.Linear(9, d)
        layer = nn.TransformerEncoderLayer(d, c.n_heads, c.ff_mult * d, dropout=0.0, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, c.n_layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)
        add_conditioning(self, c)
        self.time_mlp = nn.Sequential(nn.Linear(c.time_dim, c.time_dim), nn.SiLU())
        if c.time_mode == "adaln":
            self.time_out = nn.Linear(c.time_dim, self.n_mod + W, bias=False)
        elif c.time_mode == "add":
            self.time_out = nn.Linear(c.time_dim, W, bias=False)
        else:
            raise InvalidArgument(f"time_mode must be 'adaln' or 'add', got {c.time_mode!r}")
        add_head(self, c)
        self.initialize_weights()

    def initialize_weights(self) -> None:
        """Xavier linears; AdaLN-Zero: modulation and output layer start at zero (every block the identity)."""
        init_linears(self)
        nn.init.normal_(self.joint_index.weight, std=0.02)
        for m in (self.ada, self.time_out, self.out):
            nn.init.zeros_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)

    # ---------------------------------------------------------------------------------------------
    def encode(self, chains: ChainTensors, targets: torch.Tensor) -> Conditioning:
        """Run the encoder and the AdaLN projection once per target; targets (B,4,4) canonical poses."""
        mask = chains.mask
        B, n = mask.shape
        jt = torch.cat([chains.w, chains.p, chains.lower[..., None], chains.upper[..., None]], dim=-1)
        jt = (self.joint_in(jt) + self.joint_index.weight[None, :n]) * mask[..., None]
        tcp = self.tcp_in(torch.cat([chains.M[:, :3, 3], rotation_6d(chains.M[:, :3, :3])], dim=-1))
        query = self.query_in(torch.cat([targets[:, :3, 3], rotation_6d(targets[:, :3, :3])], dim=-1))
        tokens = torch.cat([jt, tcp[:, None], query[:, None]], dim=1)
        valid = torch.cat([mask, torch.ones(B, 2, dtype=torch.bool, device=mask.device)], dim=1)
        h = self.encoder(tokens, src_key_padding_mask=~valid)
        h = h * valid[..., None]
        ada = self.ada(self.cond(h.reshape(B, -1)))
        return Conditioning(ada, mask)

    def velocity(self, cond: Conditioning, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Velocity `(B,S,9)` at normalised joints `x_t (B,S,9)` and times `t (B,S)`; S draws per encoded target."""
        c, W = self.config, self.config.head_width
        m = cond.mask[:, None, :].to(x_t.dtype)
        tf = self.time_mlp(timestep_features(t, c.time_dim).to(self.x_in.weight.dtype))
        h = self.x_in(x_t * m)
        mod = cond.ada[:, None, :]                                     # (B, 1, n_mod) broadcast over S
        if c.time_mode == "adaln":
            to = self.time_out(tf)
            h = h + to[..., :W]
            mod = mod + to[..., W:]
        else:
            h = h + self.time_out(tf)
        return run_head(self, h, mod.split(W, dim=-1)) * m

    def forward(self, chains: ChainTensors, targets: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Training entry point (one call, for DDP): `velocity(encode(chains, targets), x_t, t)`."""
        return self.velocity(self.encode(chains, targets), x_t, t)

    @torch.no_grad()
    def sample(self, chains: Any, targets: Any, n_samples: int = 16, steps: int = 10,
               generator: Optional[torch.Generator] = None) -> torch.Tensor:
        """Joint configurations `(B, S, 9)` [rad] for targets `(B,4,4)` by `steps` Euler steps from N(0, I).

        `chains` is `ChainTensors` or a `PackedChains` with one chain per target; outputs are clamped to the
        limits, padded slots are 0.
        """
        p0 = next(self.parameters())
        chains, targets = sample_inputs(chains, targets, p0)
        cond = self.encode(chains, targets)
        B = targets.shape[0]
        x = torch.randn(B, n_samples, self.config.n_max, generator=generator, device=p0.device, dtype=p0.dtype)
        x = euler(lambda x_t, t: self.velocity(cond, x_t, t), x * cond.mask[:, None, :], steps)
        return chains.to_theta(x.clamp(-1.0, 1.0))

    def config_dict(self) -> dict:
        """The config as a plain dict (what checkpoints store)."""
        return asdict(self.config)
