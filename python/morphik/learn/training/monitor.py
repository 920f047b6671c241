"""What a run watches while it trains: raw best-of-16 errors on a fixed set of (chain, target) pairs, beside
the random-seed baseline on the same pairs (the curriculum widens its pool on that ratio)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from .. import kinematics
from ..model import MorphIK
from ..tokens import ChainTensors, chain_tensors
from .data import OnlineData

__all__ = ["EvalSet", "evaluate", "BASELINE_SAMPLES"]

BASELINE_SAMPLES = 16
"""Uniform in-limit seeds per target of the random baseline (best of 16, as the model's samples)."""


@dataclass
class EvalSet:
    """A fixed set of (chain, target) pairs and the random-seed baseline on it (same numbers every time).

    Attributes:
        chains: the chains of the targets, float32. targets: `(N,4,4)` canonical poses, float32.
        random_pos: best-of-16 random-seed position error per target [% of reach].
        random_ori: orientation error of that seed [deg].
        random_ori_best: best-of-16 orientation error [deg] (selected by orientation).
    """

    chains: ChainTensors
    targets: torch.Tensor
    random_pos: np.ndarray
    random_ori: np.ndarray
    random_ori_best: Optional[np.ndarray] = None

    @staticmethod
    def build(pool, robots: int = 64, targets: int = 4, seed: int = 1234, collision_filter: bool = True) -> "EvalSet":
        """`targets` collision-free targets on each of `robots` robots spread evenly over `pool`."""
        R = len(pool)
        pick = np.unique(np.linspace(0, R - 1, min(robots, R)).round().astype(int))
        sub = pool.subset(pick)
        data = OnlineData(sub, collision_filter=collision_filter)
        g = torch.Generator().manual_seed(seed)
        idx = torch.arange(len(sub)).repeat_interleave(targets)
        theta = torch.as_tensor(data.sample_q(idx, g), dtype=torch.float64)
        ch64 = chain_tensors(sub, dtype=torch.float64).index(idx)
        T = kinematics.fk(ch64.w, ch64.p, ch64.M, theta)
        u = torch.rand(len(idx), BASELINE_SAMPLES, 9, generator=g, dtype=torch.float64)
        th_r = ch64.lower[:, None] + u * (ch64.upper - ch64.lower)[:, None]
        pos, ori = sample_errors(ch64, th_r, T)
        best = pos.argmin(1)
        ar = torch.arange(len(idx))
        return EvalSet(ch64.to(dtype=torch.float32), T.float(), (pos[ar, best] * 100).numpy(),
                       np.degrees(ori[ar, best].numpy()), np.degrees(ori.min(1).values.numpy()))


def sample_errors(ch: ChainTensors, theta: torch.Tensor, T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Position (reach units) and orientation (rad) errors `(B, S)` of samples `theta (B,S,9)` against `T (B,4,4)`."""
    B, S, n = theta.shape
    rows = torch.arange(B).repeat_interleave(S)
    c = ch.index(rows)
    Th = kinematics.fk(c.w, c.p, c.M, theta.reshape(B * S, n).to(c.w.dtype))
    pos, ori = kinematics.pose_error(Th, T[rows].to(Th.dtype))
    return pos.reshape(B, S), ori.reshape(B, S)


@torch.no_grad()
def evaluate(model: MorphIK, es: EvalSet, samples: int = 16, steps: int = 10, seed: int = 0) -> dict:
    """Raw best-of-`samples` errors on `es`, vs random seeds.

    The best sample is chosen by position (as the acceptance check does): its position error (% of reach) and
    orientation error (deg); `ori_best_*` is the best orientation error over the samples (chosen by orientation).
    """
    was = model.training
    model.eval()
    g = torch.Generator().manual_seed(seed)
    dev = next(model.parameters()).device
    ch = es.chains.to(device=dev)
    th = model.sample(ch, es.targets.to(dev), n_samples=samples, steps=steps, generator=None if dev.type != "cpu" else g)
    pos, ori = sample_errors(es.chains.to(dtype=torch.float64), th.cpu().double(), es.targets.double())
    best = pos.argmin(1)
    ar = torch.arange(pos.shape[0])
    p, o = (pos[ar, best] * 100).numpy(), np.degrees(ori[ar, best].numpy())
    o_best = np.degrees(ori.min(1).values.numpy())
    model.train(was)
    return {"pos_median": float(np.median(p)), "pos_mean": float(p.mean()), "ori_median": float(np.median(o)),
            "ori_mean": float(o.mean()), "rand_pos_median": float(np.median(es.random_pos)),
            "rand_pos_mean": float(es.random_pos.mean()), "rand_ori_median": float(np.median(es.random_ori)),
            "ratio_pos_median": float(np.median(p) / max(1e-12, np.median(es.random_pos))),
            "ori_best_median": float(np.median(o_best)),
            "rand_ori_best_median": float(np.median(es.random_ori_best)) if es.random_ori_best is not None else None}
