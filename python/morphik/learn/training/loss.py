"""The training objective (paper, "Losses").

`lambda_fm * MSE(v, x_1 - x_0) + lambda_fk * gamma(t) * (w_p * L_pos + w_o * L_ori)`, the FK terms on the
one-step endpoint `q_hat = x_t + (1 - t) v`, with `gamma(t) = t^2` for `t >= 1/2` else 0; `L_pos` is smooth-L1
on the tool position (canonical units, reach 1), `L_ori` the sign-invariant smooth-L1 on the tool quaternion.
The path (`x_t`, `x_1 - x_0`) is `morphik.learn.flow.sample_path`.
"""
from __future__ import annotations

from typing import Optional

import torch
import torch.nn.functional as F

from .. import kinematics
from ..flow import sample_path
from ..tokens import ChainTensors
from .config import LossConfig

__all__ = ["time_gate", "pose_losses", "flow_matching_loss"]


def time_gate(t: torch.Tensor, start: float = 0.5) -> torch.Tensor:
    """gamma(t): t^2 for t >= start, else 0."""
    return torch.where(t >= start, t * t, torch.zeros_like(t))


def pose_losses(T_hat: torch.Tensor, T_target: torch.Tensor, beta: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Per pose smooth-L1 losses `(K,)`: tool position, and tool quaternion up to its sign, of `T_hat (K,4,4)`."""
    pos = F.smooth_l1_loss(T_hat[:, :3, 3], T_target[:, :3, 3], reduction="none", beta=beta).mean(-1)
    qh = kinematics.quaternion_from_matrix(T_hat[:, :3, :3])
    qt = kinematics.quaternion_from_matrix(T_target[:, :3, :3])
    ori = torch.minimum(F.smooth_l1_loss(qh, qt, reduction="none", beta=beta).mean(-1),
                        F.smooth_l1_loss(-qh, qt, reduction="none", beta=beta).mean(-1))
    return pos, ori


def flow_matching_loss(model: torch.nn.Module, chains: ChainTensors, targets: torch.Tensor, theta: torch.Tensor,
                       cfg: LossConfig, draws: int = 1, generator: Optional[torch.Generator] = None,
                       bf16: bool = False, x_0: Optional[torch.Tensor] = None,
                       t: Optional[torch.Tensor] = None) -> tuple[torch.Tensor, dict]:
    """The training objective for targets `(B,4,4)` reached at `theta (B,9)` [rad], with `draws` (x_0, t) each.

    `model` is called once as `model(chains, targets, x_t (B,S,9), t (B,S)) -> v (B,S,9)`. Returns the scalar
    loss and its parts (floats). `x_0`/`t` may be given (for tests); otherwise drawn from `generator`.
    """
    B, n = theta.shape
    dev, dt = theta.device, theta.dtype
    mask = chains.mask[:, None, :].to(dt)
    x_1 = chains.to_x(theta)[:, None, :].expand(B, draws, n)
    if x_0 is None:
        x_0 = torch.randn(B, draws, n, generator=generator, device=dev, dtype=dt)
    x_0 = x_0 * mask
    if t is None:
        t = torch.rand(B, draws, generator=generator, device=dev, dtype=dt)
    path = sample_path(x_0, x_1, t)
    with torch.autocast(device_type=dev.type, dtype=torch.bfloat16, enabled=bf16):
        v = model(chains, targets, path.x_t, t)
    v = v.float() if dt == torch.float32 else v.to(dt)
    dof = chains.dof.to(dt)[:, None]
    fm = (((v - path.dx_t) ** 2) * mask).sum(-1) / dof                      # (B, S) per-joint MSE
    gamma = time_gate(t, cfg.gate_start)
    sel = gamma.reshape(-1) > 0
    fk_term = torch.zeros((), device=dev, dtype=dt)
    pos_l = ori_l = torch.zeros((), device=dev, dtype=dt)
    if cfg.lambda_fk > 0 and bool(sel.any()):
        q_hat = (path.x_t + (1 - t[..., None]) * v).reshape(B * draws, n)[sel]
        rows = torch.arange(B, device=dev).repeat_interleave(draws)[sel]
        ch = chains.index(rows)
        T_hat = kinematics.fk(ch.w, ch.p, ch.M, ch.to_theta(q_hat))
        pos, ori = pose_losses(T_hat, targets[rows], cfg.beta)
        g = gamma.reshape(-1)[sel]
        fk_term = (g * (cfg.w_pos * pos + cfg.w_ori * ori)).sum() / (B * draws)
        pos_l, ori_l = pos.mean(), ori.mean()
    loss = cfg.lambda_fm * fm.mean() + cfg.lambda_fk * fk_term
    return loss, {"loss": float(loss.detach()), "fm": float(fm.detach().mean()), "pos": float(pos_l.detach()),
                  "ori": float(ori_l.detach())}
