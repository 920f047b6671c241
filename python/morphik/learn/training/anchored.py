"""Fine-tuning objective of the one-step network: the FK loss, anchored to the network's own starting map.

A one-step network fine-tuned on the FK loss alone would collapse every noise draw onto the nearest
solution and lose the diversity `sample` exists for. There is no teacher at fine-tuning time, so the anchor
is the network itself before fine-tuning (frozen): `lambda_anchor * MSE(x(z), x_0(z))` keeps each draw
near where it started, in its branch of solutions, while `lambda_fk * (w_p L_pos + w_o L_ori)` pulls it
onto the target. Same smooth-L1 pose losses as training (`training.loss.pose_losses`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch

from .. import kinematics
from ..tokens import ChainTensors
from .loss import pose_losses

__all__ = ["AnchorConfig", "anchored_fk_loss"]


@dataclass
class AnchorConfig:
    """Weights of the anchored objective."""

    lambda_anchor: float = 4.0
    lambda_fk: float = 1.0
    w_pos: float = 5.0
    w_ori: float = 1.0
    beta: float = 0.05


def anchored_fk_loss(model: torch.nn.Module, anchor: torch.nn.Module, chains: ChainTensors, targets: torch.Tensor,
                     cfg: AnchorConfig, draws: int = 4, generator: Optional[torch.Generator] = None,
                     bf16: bool = False) -> tuple[torch.Tensor, dict]:
    """The objective on targets `(B,4,4)` with `draws` noise draws each; `model(chains, targets, z)` is called once."""
    B = targets.shape[0]
    n = chains.w.shape[1]
    mask = chains.mask[:, None, :].float()
    z = torch.randn(B, draws, n, generator=generator, device=targets.device) * mask
    with torch.no_grad():
        x_a = anchor(chains, targets, z).float()
    with torch.autocast(device_type=targets.device.type, dtype=torch.bfloat16, enabled=bf16):
        x = model(chains, targets, z)
    x = x.float()
    dof = chains.dof.float()[:, None]
    mse = (((x - x_a) ** 2) * mask).sum(-1) / dof
    rows = torch.arange(B, device=x.device).repeat_interleave(draws)
    ch = chains.index(rows)
    T_hat = kinematics.fk(ch.w, ch.p, ch.M, ch.to_theta(x.reshape(B * draws, n)))
    pos, ori = pose_losses(T_hat, targets[rows], beta=cfg.beta)
    fk = (cfg.w_pos * pos + cfg.w_ori * ori).mean()
    loss = cfg.lambda_anchor * mse.mean() + cfg.lambda_fk * fk
    return loss, {"loss": float(loss.detach()), "anchor": float(mse.detach().mean()), "pos": float(pos.detach().mean()),
                  "ori": float(ori.detach().mean())}
