"""The one-step MorphIK prior: one network evaluation per sample, the robot's tokens encoded once per robot.

Same tokens and encoder as `morphik.learn.model.MorphIK` (paper, "Model Architecture"): one geometry token per
joint, one TCP token, one query token (target pose), a pre-LN transformer, the flattened outputs projected
to a conditioning vector that drives an AdaLN-Zero MLP head. Two changes make it cheap at inference:

- **Robot tokens do not attend to the query token** (the query attends to everything). The robot's token
  states, the keys/values they offer the query in every layer, and their share of the conditioning
  projection then do not depend on the target: `robot_cache` computes them once per robot (once per
  `Solver`), and `encode_query` runs only the query token through the layers (O(d^2) per target).
- **One-step head**: `x = z + head(z | target, robot)` maps a noise draw `z ~ N(0, I)` straight to normalised
  joint values, trained by distilling the flow model's ODE map z -> x (`morphik.learn.distill`) plus the FK loss
  on the output. No time embedding, no integrator: one head evaluation per sample.

- **Optional refinement stage** (`OneStepConfig.refine_width > 0`): a second, smaller AdaLN head reads the
  first stage's joints and where they put the tool relative to the target (`tool_error_features`: forward
  kinematics of the network's own output, no Jacobian and no iteration) and adds a correction. It targets the
  orientation gap, which lives in the wrist (`results/orientation.md`, finding 2). `morphik widen --refine`
  grows it onto an export without changing the outputs; the compiled CPU pass does not run it (torch does).

Joint values are normalised by the limits exactly as in `MorphIK` (`ChainTensors.to_x` / `to_theta`).
Parameter names of the token layers, the encoder and the conditioning projection match `MorphIK`'s, so a
student starts from the teacher's encoder (`init_from_teacher`).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple, Optional

import torch
import torch.nn.functional as F
from torch import nn

from .kinematics import fk, rotation_6d
from .blocks import HeadBlock, add_conditioning, add_head, init_linears, run_head
from .tokens import ChainTensors, sample_inputs
from ..errors import InvalidArgument

__all__ = ["OneStepConfig", "ONESTEP_PRESETS", "OneStepIK", "RobotCache", "REFINE_FEATURES", "tool_error_features"]

REFINE_FEATURES = 9 + 9 + 3  # the refinement stage's input: first-stage joints, rotation error, position error


@dataclass
class OneStepConfig:
    """Sizes of the one-step network (dimensions in features)."""

    d_model: int = 64          # encoder token width
    n_layers: int = 3
    n_heads: int = 4
    ff_mult: int = 4           # encoder feed-forward width = ff_mult * d_model
    cond_dim: int = 256
    head_width: int = 128      # head hidden width: the per-sample cost is ~ 2 * blocks * mlp_mult * width^2 FLOP
    head_blocks: int = 3
    head_mlp_mult: int = 2
    n_max: int = 9
    refine_width: int = 0      # > 0: a second head stage that reads the first stage's own FK error (`refine`)
    refine_blocks: int = 2
    kind: str = "onestep"      # stored in checkpoints: which class rebuilds the network


ONESTEP_PRESETS: dict[str, dict[str, Any]] = {
    "tiny": dict(d_model=32, n_layers=1, n_heads=2, ff_mult=2, cond_dim=64, head_width=32, head_blocks=2),
    # the shipped CPU student: encoder of cpu-xs, head 128 x 3 blocks (~0.4 MFLOP per sample)
    "cpu-fast": dict(d_model=64, n_layers=3, n_heads=4, ff_mult=4, cond_dim=256, head_width=128, head_blocks=3),
    "cpu-fast-64": dict(d_model=64, n_layers=3, n_heads=4, ff_mult=4, cond_dim=256, head_width=64, head_blocks=3),
}


class _Attention(nn.Module):
    """Parameters of a multi-head self-attention laid out as `nn.MultiheadAttention`'s (same state-dict keys)."""

    def __init__(self, d: int):
        super().__init__()
        self.in_proj_weight = nn.Parameter(torch.empty(3 * d, d))
        self.in_proj_bias = nn.Parameter(torch.zeros(3 * d))
        self.out_proj = nn.Linear(d, d)


class EncoderLayer(nn.Module):
    """Pre-LN transformer layer with an explicit attention mask (keys named as `nn.TransformerEncoderLayer`)."""

    def __init__(self, d: int, n_heads: int, ff: int):
        super().__init__()
        self.n_heads = n_heads
        self.self_attn = _Attention(d)
        self.linear1 = nn.Linear(d, ff)
        self.linear2 = nn.Linear(ff, d)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)

    def qkv(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Heads `(B, h, L, dh)` of queries, keys, values of the normalised tokens `x (B, L, d)`."""
        B, L, d = x.shape
        y = F.linear(self.norm1(x), self.self_attn.in_proj_weight, self.self_attn.in_proj_bias)
        y = y.reshape(B, L, 3, self.n_heads, d // self.n_heads).permute(2, 0, 3, 1, 4)
        return y[0], y[1], y[2]

    def finish(self, x: torch.Tensor, attn: torch.Tensor) -> torch.Tensor:
        """Residual attention output, then the residual feed-forward block; attn `(B, h, L, dh)`."""
        B, h, L, dh = attn.shape
        x = x + self.self_attn.out_proj(attn.transpose(1, 2).reshape(B, L, h * dh))
        return x + self.linear2(F.gelu(self.linear1(self.norm2(x))))


def _attend(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """Softmax attention; `allowed (B, 1 or h, Lq, Lk)` bool."""
    s = (q @ k.transpose(-1, -2)) / math.sqrt(q.shape[-1])
    s = s.masked_fill(~allowed, float("-inf"))
    return torch.softmax(s, dim=-1) @ v


class RobotCache(NamedTuple):
    """What `robot_cache` computes once per robot: per-layer keys/values of the robot tokens, their validity,
    the robot's share of the conditioning projection, and the joint mask."""

    keys: list          # per layer (R, h, n_max + 1, dh)
    values: list
    valid: torch.Tensor  # (R, n_max + 1) bool
    cond_part: torch.Tensor  # (R, cond_dim) pre-activation
    mask: torch.Tensor  # (R, n_max) bool: joint slots


def tool_error_features(chains: ChainTensors, x: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """The refinement stage's input `(B, S, REFINE_FEATURES)` for normalised joints `x (B,S,9)` of `chains` (one
    per target) and canonical `targets (B,4,4)`: `x` itself, then where its clamped angles put the tool, seen
    from the tool, `R^T R_target - I` (row-major) and `R^T (p_target - p)`; both zero at a solution. Forward
    kinematics only, in float32: no Jacobian, no iteration."""
    B, S, N = x.shape
    theta = chains.to_theta(x.clamp(-1.0, 1.0)).float()

    def rows(t: torch.Tensor) -> torch.Tensor:  # one row per draw
        return t.float()[:, None].expand(B, S, *t.shape[1:]).reshape(B * S, *t.shape[1:])

    T = fk(rows(chains.w), rows(chains.p), rows(chains.M), theta.reshape(B * S, N))
    Tt = rows(targets)
    Rt = T[:, :3, :3].transpose(1, 2)
    e_rot = Rt @ Tt[:, :3, :3] - torch.eye(3, dtype=T.dtype, device=T.device)
    e_pos = (Rt @ (Tt[:, :3, 3] - T[:, :3, 3])[..., None])[..., 0]
    return torch.cat([x.reshape(B * S, N).float(), e_rot.reshape(B * S, 9), e_pos], dim=-1).reshape(B, S, -1)


class OneStepIK(nn.Module):
    """Encoder (query isolated from the robot tokens) + one-step AdaLN-Zero head; see the module docstring."""

    def __init__(self, config: OneStepConfig):
        super().__init__()
        self.config = c = config
        d = c.d_model
        self.joint_in = nn.Linear(8, d)
        self.joint_index = nn.Embedding(c.n_max, d)
        self.tcp_in = nn.Linear(9, d)
        self.query_in = nn.Linear(9, d)
        self.encoder = nn.Module()
        self.encoder.layers = nn.ModuleList(EncoderLayer(d, c.n_heads, c.ff_mult * d) for _ in range(c.n_layers))
        self.encoder.norm = nn.LayerNorm(d)
        add_conditioning(self, c)
        add_head(self, c)
        if c.refine_width > 0:  # the refinement head, with a modulation layer of its own (`refine_ada`)
            Wr = c.refine_width
            self.refine_in = nn.Linear(REFINE_FEATURES, Wr)
            self.refine_blocks = nn.ModuleList(HeadBlock(Wr, c.head_mlp_mult) for _ in range(c.refine_blocks))
            self.refine_norm = nn.LayerNorm(Wr, elementwise_affine=False, eps=1e-6)
            self.refine_out = nn.Linear(Wr, c.n_max)
            self.refine_ada = nn.Linear(c.cond_dim, (3 * c.refine_blocks + 2) * Wr)
        self.initialize_weights()

    def initialize_weights(self) -> None:
        """Xavier linears; AdaLN-Zero: the modulation and the output start at zero (the head starts as x = z)."""
        init_linears(self)
        for layer in self.encoder.layers:
            nn.init.xavier_uniform_(layer.self_attn.in_proj_weight)
        nn.init.normal_(self.joint_index.weight, std=0.02)
        for m in (self.ada, self.out) + ((self.refine_ada, self.refine_out) if self.config.refine_width > 0 else ()):
            nn.init.zeros_(m.weight)
            nn.init.zeros_(m.bias)

    def init_from_teacher(self, teacher: nn.Module) -> list[str]:
        """Copy every parameter whose name and shape match the teacher's (tokens, encoder, conditioning)."""
        mine = self.state_dict()
        copied = []
        for k, v in teacher.state_dict().items():
            if k in mine and mine[k].shape == v.shape:
                mine[k] = v.detach().clone().to(mine[k].dtype)
                copied.append(k)
        self.load_state_dict(mine)
        return copied

    # ---------------------------------------------------------------------------------------------
    def _robot_tokens(self, chains: ChainTensors) -> tuple[torch.Tensor, torch.Tensor]:
        mask = chains.mask
        n = mask.shape[1]
        jt = torch.cat([chains.w, chains.p, chains.lower[..., None], chains.upper[..., None]], dim=-1)
        jt = (self.joint_in(jt) + self.joint_index.weight[None, :n]) * mask[..., None]
        tcp = self.tcp_in(torch.cat([chains.M[:, :3, 3], rotation_6d(chains.M[:, :3, :3])], dim=-1))
        tokens = torch.cat([jt, tcp[:, None]], dim=1)
        valid = torch.cat([mask, torch.ones_like(mask[:, :1])], dim=1)
        return tokens, valid

    def _query_token(self, targets: torch.Tensor) -> torch.Tensor:
        return self.query_in(torch.cat([targets[:, :3, 3], rotation_6d(targets[:, :3, :3])], dim=-1))[:, None]

    def encode(self, chains: ChainTensors, targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """AdaLN modulation `(B, n_mod)` and joint mask `(B, 9)`, all tokens at once (training path)."""
        robot, valid = self._robot_tokens(chains)
        x = torch.cat([robot, self._query_token(targets)], dim=1)             # (B, L, d), query last
        B, L = x.shape[:2]
        keys_ok = torch.cat([valid, torch.ones_like(valid[:, :1])], dim=1)    # (B, L)
        allowed = keys_ok[:, None, None, :].expand(B, 1, L, L).clone()
        allowed[:, :, :L - 1, L - 1] = False                                  # robot tokens ignore the query
        for layer in self.encoder.layers:
            q, k, v = layer.qkv(x)
            x = layer.finish(x, _attend(q, k, v, allowed))
        h = self.encoder.norm(x) * keys_ok[..., None]
        return self.modulation(self.cond(h.reshape(B, -1))), chains.mask

    def robot_cache(self, chains: ChainTensors) -> RobotCache:
        """Everything about the robots that does not depend on the target (run once per robot)."""
        x, valid = self._robot_tokens(chains)
        R, L = x.shape[:2]
        allowed = valid[:, None, None, :].expand(R, 1, L, L)
        keys, values = [], []
        for layer in self.encoder.layers:
            q, k, v = layer.qkv(x)
            keys.append(k)
            values.append(v)
            x = layer.finish(x, _attend(q, k, v, allowed))
        h = self.encoder.norm(x) * valid[..., None]
        lin = self.cond[0]
        d = self.config.d_model
        cond_part = F.linear(h.reshape(R, -1), lin.weight[:, :L * d], lin.bias)
        return RobotCache(keys, values, valid, cond_part, chains.mask)

    def encode_query(self, cache: RobotCache, targets: torch.Tensor, robot: Optional[torch.Tensor] = None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """AdaLN modulation `(B, n_mod)` and joint mask for targets `(B,4,4)` of cached robots.

        `robot (B,)` indexes the cache per target; None: a cache of one robot serves every target."""
        x = self._query_token(targets)                                       # (B, 1, d)
        B = x.shape[0]
        if robot is None:
            robot = torch.zeros(B, dtype=torch.long, device=x.device)
        valid = cache.valid[robot]
        allowed = torch.cat([valid, torch.ones_like(valid[:, :1])], dim=1)[:, None, None, :]
        for i, layer in enumerate(self.encoder.layers):
            q, k, v = layer.qkv(x)
            k = torch.cat([cache.keys[i][robot], k], dim=2)
            v = torch.cat([cache.values[i][robot], v], dim=2)
            x = layer.finish(x, _attend(q, k, v, allowed))
        h = self.encoder.norm(x)[:, 0]
        lin = self.cond[0]
        d = self.config.d_model
        cond = F.silu(cache.cond_part[robot] + F.linear(h, lin.weight[:, -d:]))
        return self.modulation(cond), cache.mask[robot]

    def modulation(self, cond: torch.Tensor) -> torch.Tensor:
        """AdaLN modulation `(B, n_mod)` from the conditioning `(B, cond_dim)`: the head's, then (with a refinement
        stage) the refinement head's."""
        if self.config.refine_width > 0:
            return torch.cat([self.ada(cond), self.refine_ada(cond)], dim=-1)
        return self.ada(cond)

    def head(self, ada: torch.Tensor, mask: torch.Tensor, z: torch.Tensor, chains: Optional[ChainTensors] = None,
             targets: Optional[torch.Tensor] = None) -> torch.Tensor:
        """Normalised joint values `(B, S, 9)` from noise `z (B, S, 9)`: one head evaluation per sample (and, with
        a refinement stage, one more per sample, which needs the `chains` and canonical `targets (B,4,4)`)."""
        W = self.config.head_width
        m = mask[:, None, :].to(z.dtype)
        dx = run_head(self, self.x_in(z * m), ada[:, None, :self.n_mod].split(W, dim=-1))
        x = (z.float() + dx) * m
        if self.config.refine_width > 0:
            if chains is None or targets is None:
                raise InvalidArgument("a network with a refinement stage needs the chains and targets in head()")
            x = self.refine(x, ada[:, self.n_mod:], m, chains, targets)
        return x

    def refine(self, x: torch.Tensor, ada: torch.Tensor, m: torch.Tensor, chains: ChainTensors,
               targets: torch.Tensor) -> torch.Tensor:
        """The second stage: `x + refine_head(tool_error_features(x))`, modulated by the refinement's rows of the
        AdaLN modulation `ada (B, ...)`; `m (B,1,9)` the joint mask."""
        f = tool_error_features(chains, x, targets)
        dx = run_head(self, self.refine_in(f.to(x.dtype)), ada[:, None, :].split(self.config.refine_width, dim=-1),
                      blocks=self.refine_blocks, norm=self.refine_norm, out=self.refine_out)
        return (x + dx) * m

    def forward(self, chains: ChainTensors, targets: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Training entry point (one call, for DDP): normalised outputs `(B,S,9)` for noise `z (B,S,9)`."""
        ada, mask = self.encode(chains, targets)
        return self.head(ada, mask, z, chains, targets)

    @torch.no_grad()
    def sample(self, chains: Any, targets: Any, n_samples: int = 16, steps: int = 1,
               generator: Optional[torch.Generator] = None) -> torch.Tensor:
        """Joint configurations `(B, S, 9)` [rad], clamped to the limits (same call as `MorphIK.sample`).

        `steps` is accepted for interface parity and must be 1: this network is a one-step sampler."""
        if steps != 1:
            raise InvalidArgument(f"a one-step model takes steps=1, got {steps}")
        p0 = next(self.parameters())
        chains, targets = sample_inputs(chains, targets, p0)
        ada, mask = self.encode(chains, targets)
        z = torch.randn(targets.shape[0], n_samples, self.config.n_max, generator=generator, device=p0.device,
                        dtype=p0.dtype)
        return chains.to_theta(self.head(ada, mask, z, chains, targets).clamp(-1.0, 1.0))

    def config_dict(self) -> dict:
        """The config as a plain dict (what checkpoints store)."""
        return asdict(self.config)
