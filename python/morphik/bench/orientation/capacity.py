"""Part 4 of the orientation diagnosis: capacity. Train the shipped prior on one real arm alone and watch its raw
orientation: if it falls below 5 deg the network can represent the map and the limit is capacity and samples
on the whole distribution; if not, the architecture or the loss is at fault.

The fine-tuning machinery (`morphik.learn.finetune.FineTuner`: online collision-free targets of the one chain, AdamW
with the fine-tuning settings, EMA 0.995) with the anchored FK objective of `training.anchored`, whose anchor
weight is the experiment's variable: `lambda_anchor` 0 is the pure FK loss (position + orientation, smooth-L1,
the quaternion sign-invariant), 4 is today's `Solver.finetune()`. The held-out monitor is a fixed set of targets
of the same arm, evaluated as `Solver.solve(..., samples=16, polish_steps=0)` draws and selects.
"""
from __future__ import annotations

import copy
import time
from typing import Optional

import numpy as np
import torch

from .common import SOLVER_NOISE_SCALE, Draws, half_angle_deg, select

__all__ = ["capacity_run"]


def _monitor(net, chain, T: np.ndarray, q: np.ndarray, reach_m: float, seed: int = 0) -> dict:
    """Raw best-of-16 on targets `T` of the canonical `chain`: the rule's pick, the pose score's pick, the best
    orientation of 16, all draws; means of position [%] and both angles."""
    from ...solve.seeds import ModelSeeds

    src = ModelSeeds(net.eval(), chain, noise_scale=SOLVER_NOISE_SCALE)
    th = src(T, 16, np.random.default_rng(seed))
    K, S, n = th.shape
    from ...robot.chain import pose_error

    ep, eo = pose_error(chain.fk(th.reshape(K * S, n)), np.repeat(T, S, axis=0))
    d = Draws(np.zeros(K, dtype=np.int64), q, T, th, ep.reshape(K, S), eo.reshape(K, S))
    out = {}
    for rule in ("rule", "pose", "orientation"):
        k = select(d, rule, np.array([reach_m]))
        p, o = d.ep[np.arange(K), k] * 100, d.eo[np.arange(K), k]
        out[rule] = {"pos_mean": float(p.mean()), "pos_median": float(np.median(p)),
                     "ori_full_mean": float(np.degrees(o).mean()), "ori_full_median": float(np.median(np.degrees(o))),
                     "ori_half_mean": float(half_angle_deg(o).mean()), "ori_under_5": float(np.mean(np.degrees(o) < 5)),
                     "ori_over_30": float(np.mean(np.degrees(o) > 30))}
    out["all"] = {"pos_mean": float(d.ep.mean() * 100), "ori_full_mean": float(np.degrees(d.eo).mean())}
    return out


def capacity_run(robot: str, minutes: float = 10.0, lambda_anchor: float = 0.0, w_pos: float = 5.0,
                 w_ori: float = 1.0, beta: float = 0.05, max_steps: Optional[int] = None, eval_every_s: float = 60.0,
                 eval_targets: int = 128, checkpoint: Optional[str] = None, seed: int = 0, batch_size: int = 128,
                 lr: Optional[float] = None) -> dict:
    """Train the prior (default: the shipped one) on the catalogue robot `robot` for `minutes` of training time
    (monitor time excluded) or `max_steps` steps, whichever comes first; the monitor every `eval_every_s`."""
    from ... import robots
    from ...robot.chain import pack
    from ...learn.checkpoint import load_checkpoint
    from ...learn.finetune import ADAPT_LR, FineTuner
    from ...learn.training.anchored import AnchorConfig, anchored_fk_loss

    entry = robots.get(robot)
    chain = entry.chain()
    cc = chain.canonical().chain
    net = load_checkpoint(checkpoint)
    rng = np.random.default_rng(1234)
    q = cc.random_q(eval_targets, rng)
    T = cc.fk(q)
    tuner = FineTuner(net, pack([cc]), batch_size=batch_size, lr=ADAPT_LR if lr is None else lr, seed=seed,
                      name=robot)
    anchor = copy.deepcopy(net).float().eval().requires_grad_(False)
    cfg = AnchorConfig(lambda_anchor=lambda_anchor, w_pos=w_pos, w_ori=w_ori, beta=beta)

    def objective(model, chains, targets, theta, generator):
        return anchored_fk_loss(model, anchor, chains, targets, cfg, draws=tuner.step.draws, generator=generator)

    tuner.step.objective = objective
    curve = [{"step": 0, "train_s": 0.0, **_monitor(tuner.ema, cc, T, q, chain.reach)}]
    t_train, last_eval = 0.0, 0.0
    while t_train < minutes * 60 and (max_steps is None or tuner.steps_done < max_steps):
        t0 = time.perf_counter()
        chunk = 20 if max_steps is None else min(20, max_steps - tuner.steps_done)
        tuner.run(chunk, progress=False)
        t_train += time.perf_counter() - t0
        if t_train - last_eval >= eval_every_s:
            last_eval = t_train
            curve.append({"step": tuner.steps_done, "train_s": round(t_train, 1), "loss": tuner.last_loss,
                          **_monitor(tuner.ema, cc, T, q, chain.reach)})
    if curve[-1]["step"] != tuner.steps_done:
        curve.append({"step": tuner.steps_done, "train_s": round(t_train, 1), "loss": tuner.last_loss,
                      **_monitor(tuner.ema, cc, T, q, chain.reach)})
    return {"robot": robot, "dof": chain.n, "lambda_anchor": lambda_anchor, "w_pos": w_pos, "w_ori": w_ori,
            "beta": beta, "batch_size": batch_size, "threads": torch.get_num_threads(), "curve": curve}
