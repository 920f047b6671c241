"""Distil the flow model (teacher, `MorphIK`, several Euler steps) into the one-step student (`OneStepIK`).

Why distillation: one Euler step of a flow model returns the conditional *mean* of the solutions (every noise
draw lands on the same blurred average), so a one-step sampler must learn the flow's whole ODE map z -> x.
Regressing the teacher's ODE endpoint for the same noise keeps the teacher's diversity (different z land in
different solution branches), and the FK loss on the student's output (paper, "Losses") lets the student
become more accurate than its teacher.

Loss per sample: `lambda_d * MSE(x_s(z), x_T(z)) + lambda_fk * (w_p * L_pos + w_o * L_ori)` with `x_T(z)` the
teacher's `teacher_steps`-step Euler endpoint (clamped to the limits, no gradient) and the FK terms the
paper's smooth-L1 position and sign-invariant quaternion losses on FK(x_s(z)).

Data: the zoo's training robots, online, as in `morphik.training` (uniform q within limits, capsule
self-collision filter, torch FK). Runs under `torchrun` (DDP, gloo on CPU). State: `<run_dir>/last.pt`
(student, EMA, optimiser, RNG, progress), written atomically every few minutes and on SIGINT/SIGTERM; the
EMA export (`export_path`) carries the samples seen, counting the teacher's own training samples.
"""
from __future__ import annotations

import json
import logging
import os
import signal
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Optional

import numpy as np
import torch
import torch.nn.functional as F

from . import kinematics
from .model import ChainTensors, MorphIK
from .onestep import ONESTEP_PRESETS, OneStepConfig, OneStepIK

__all__ = ["DistillConfig", "teacher_map", "distillation_loss", "distill", "evaluate_sampler"]

log = logging.getLogger("morphik.distill")


@dataclass
class DistillConfig:
    """A distillation run; stored in every checkpoint."""

    preset: str = "cpu-fast"
    teacher: str = "models/morphik-cpu-xs.pt"
    teacher_steps: int = 10
    targets_per_step: int = 256
    draws: int = 4                 # noise draws per encoded target
    lr: float = 5e-4
    warmup_steps: int = 100
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    lambda_d: float = 1.0
    lambda_fk: float = 2.0
    w_pos: float = 5.0
    w_ori: float = 1.0
    beta: float = 0.1              # smooth-L1 transition (reach units / quaternion units)
    bf16: bool = True
    steps: int = 1_000_000         # upper bound; runs usually stop on time or signal
    pool: int = 0                  # training robots (prefix of the train split); 0: all
    dofs: tuple = (6, 7, 8, 9)
    collision_filter: bool = True
    threads: int = 1
    seed: int = 0
    run_dir: str = "runs/distill"
    export_path: Optional[str] = None
    ckpt_every_minutes: float = 5.0
    export_every_minutes: float = 10.0
    eval_every_steps: int = 500
    eval_robots: int = 64
    eval_targets: int = 4
    log_every: int = 20
    model: dict = field(default_factory=dict)   # OneStepConfig overrides of the preset

    @staticmethod
    def from_dict(d: dict) -> "DistillConfig":
        d = {k: v for k, v in d.items() if k in DistillConfig.__dataclass_fields__}
        if "dofs" in d:
            d["dofs"] = tuple(d["dofs"])
        return DistillConfig(**d)


@torch.no_grad()
def teacher_map(teacher: MorphIK, chains: ChainTensors, targets: torch.Tensor, z: torch.Tensor, steps: int,
                bf16: bool = False) -> torch.Tensor:
    """The teacher's Euler ODE endpoint `(B,S,9)` in normalised joints for noise `z (B,S,9)`, clamped to [-1, 1]."""
    with torch.autocast(device_type=z.device.type, dtype=torch.bfloat16, enabled=bf16):
        cond = teacher.encode(chains, targets)
        x = z * cond.mask[:, None, :].to(z.dtype)
        for k in range(steps):
            t = torch.full(z.shape[:2], k / steps, device=z.device, dtype=z.dtype)
            x = x + teacher.velocity(cond, x, t).float() / steps
    return x.float().clamp(-1.0, 1.0)


def fk_losses(chains: ChainTensors, x: torch.Tensor, targets: torch.Tensor, beta: float
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-sample smooth-L1 position and sign-invariant quaternion losses `(B*S,)` of normalised joints `x (B,S,9)`."""
    B, S, n = x.shape
    rows = torch.arange(B, device=x.device).repeat_interleave(S)
    ch = chains.index(rows)
    T_hat = kinematics.fk(ch.w, ch.p, ch.M, ch.to_theta(x.reshape(B * S, n)))
    T_tgt = targets[rows]
    pos = F.smooth_l1_loss(T_hat[:, :3, 3], T_tgt[:, :3, 3], reduction="none", beta=beta).mean(-1)
    qh = kinematics.quaternion_from_matrix(T_hat[:, :3, :3])
    qt = kinematics.quaternion_from_matrix(T_tgt[:, :3, :3])
    ori = torch.minimum(F.smooth_l1_loss(qh, qt, reduction="none", beta=beta).mean(-1),
                        F.smooth_l1_loss(-qh, qt, reduction="none", beta=beta).mean(-1))
    return pos, ori


def distillation_loss(student: torch.nn.Module, teacher: MorphIK, chains: ChainTensors, targets: torch.Tensor,
                      cfg: DistillConfig, generator: Optional[torch.Generator] = None) -> tuple[torch.Tensor, dict]:
    """The student's objective on one batch of targets `(B,4,4)`, `cfg.draws` noise draws each."""
    B = targets.shape[0]
    n = chains.w.shape[1]
    z = torch.randn(B, cfg.draws, n, generator=generator, device=targets.device) * chains.mask[:, None, :].float()
    x_t = teacher_map(teacher, chains, targets, z, cfg.teacher_steps, bf16=cfg.bf16)
    with torch.autocast(device_type=targets.device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
        x_s = student(chains, targets, z)
    x_s = x_s.float()
    mask = chains.mask[:, None, :].float()
    dof = chains.dof.float()[:, None]
    mse = (((x_s - x_t) ** 2) * mask).sum(-1) / dof
    pos, ori = fk_losses(chains, x_s, targets, cfg.beta)
    fk = (cfg.w_pos * pos + cfg.w_ori * ori).mean()
    loss = cfg.lambda_d * mse.mean() + cfg.lambda_fk * fk
    return loss, {"loss": float(loss.detach()), "mse": float(mse.detach().mean()), "pos": float(pos.detach().mean()),
                  "ori": float(ori.detach().mean())}


@torch.no_grad()
def evaluate_sampler(net: torch.nn.Module, es: Any, samples: int = 16, steps: int = 1, seed: int = 0) -> dict:
    """Raw best-of-`samples` on an `EvalSet` (best by position, as the acceptance check selects): position
    [% of reach] and orientation [deg] of that sample, and the best orientation over the samples."""
    g = torch.Generator().manual_seed(seed)
    th = net.sample(es.chains, es.targets, n_samples=samples, steps=steps, generator=g).double()
    B, S, n = th.shape
    ch = es.chains.to(dtype=torch.float64)
    rows = torch.arange(B).repeat_interleave(S)
    c = ch.index(rows)
    Th = kinematics.fk(c.w, c.p, c.M, th.reshape(B * S, n))
    pos, ori = kinematics.pose_error(Th, es.targets.double()[rows])
    pos, ori = pos.reshape(B, S), ori.reshape(B, S)
    best = pos.argmin(1)
    ar = torch.arange(B)
    p, o = (pos[ar, best] * 100).numpy(), np.degrees(ori[ar, best].numpy())
    return {"pos_median": float(np.median(p)), "pos_mean": float(p.mean()), "ori_median": float(np.median(o)),
            "ori_mean": float(o.mean()), "ori_best_median": float(np.median(np.degrees(ori.min(1).values.numpy()))),
            "rand_pos_median": float(np.median(es.random_pos))}


def _load_teacher(path: str) -> tuple[MorphIK, dict]:
    from .checkpoint import load_checkpoint

    teacher = load_checkpoint(path)
    teacher.requires_grad_(False)
    return teacher, dict(getattr(teacher, "metadata", {}).get("progress") or {})


class _Stop:
    def __init__(self) -> None:
        self.flag = False

    def __call__(self, signum, frame) -> None:
        self.flag = True


def distill(cfg: DistillConfig, resume: bool = False, max_minutes: float = 0.0, train_pool=None, eval_pool=None,
            progress: bool = True) -> dict:
    """Run (or resume) a distillation; returns {"progress", "metrics", "stop", "ema"}."""
    from .checkpoint import export_model, load_state, save_state
    from .training import EvalSet, OnlineData

    world = int(os.environ.get("WORLD_SIZE", 1))
    rank = int(os.environ.get("RANK", 0))
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("gloo")
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    if train_pool is None:
        from .zoo import load_zoo
        train_pool = lambda: load_zoo(split="train", dofs=cfg.dofs)  # noqa: E731
    if eval_pool is None:
        from .zoo import load_zoo
        eval_pool = lambda: load_zoo(split="heldout", dofs=cfg.dofs)  # noqa: E731

    state = load_state(os.path.join(cfg.run_dir, "last.pt")) if resume else None
    teacher, teacher_prog = _load_teacher(cfg.teacher)
    mcfg = OneStepConfig(**{**ONESTEP_PRESETS[cfg.preset], **cfg.model})
    torch.manual_seed(cfg.seed)
    model = OneStepIK(mcfg)
    if state is None:
        model.init_from_teacher(teacher)
    ema = OneStepIK(mcfg)
    ema.load_state_dict(model.state_dict())
    ema.requires_grad_(False)
    decay = [p for p in model.parameters() if p.dim() >= 2]
    other = [p for p in model.parameters() if p.dim() < 2]
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": cfg.weight_decay},
                             {"params": other, "weight_decay": 0.0}], lr=cfg.lr, betas=(0.9, 0.99))
    gen = torch.Generator().manual_seed(cfg.seed * 1000 + rank)
    prog = {"step": 0, "samples": 0, "wall_s": 0.0,
            "teacher_samples": int(teacher_prog.get("samples", 0)), "teacher_step": int(teacher_prog.get("step", 0))}
    history: list = []
    if state is not None:
        model.load_state_dict(state["model"])
        ema.load_state_dict(state["ema"])
        opt.load_state_dict(state["optimizer"])
        prog.update(state["progress"])
        if len(state["rng"]["data"]) == world:
            gen.set_state(state["rng"]["data"][rank])
        else:
            gen.manual_seed(cfg.seed * 1000 + rank + 7919 * prog["step"])
        history = state.get("metrics", [])
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model)

    full = train_pool()
    pool = full if cfg.pool <= 0 else full.subset(slice(0, min(cfg.pool, len(full))))
    data = OnlineData(pool, collision_filter=cfg.collision_filter)
    is_main = rank == 0
    eval_set = EvalSet.build(eval_pool(), cfg.eval_robots, cfg.eval_targets, collision_filter=cfg.collision_filter) \
        if is_main else None
    if is_main:
        os.makedirs(cfg.run_dir, exist_ok=True)
    metrics_path = os.path.join(cfg.run_dir, "metrics.jsonl")

    def log_json(rec: dict) -> None:
        if is_main:
            with open(metrics_path, "a") as f:
                f.write(json.dumps(rec) + "\n")

    def full_state() -> dict:
        gens = [gen.get_state()]
        if world > 1:
            gens = [None] * world
            torch.distributed.all_gather_object(gens, gen.get_state())
        return {"format_version": 1, "model_config": asdict(mcfg), "train_config": asdict(cfg),
                "model": model.state_dict(), "ema": ema.state_dict(), "optimizer": opt.state_dict(),
                "progress": dict(prog), "rng": {"data": gens, "torch": torch.get_rng_state()}, "metrics": history}

    def save(export: bool) -> None:
        st = full_state()
        if is_main:
            save_state(st, os.path.join(cfg.run_dir, "last.pt"))
            if export and cfg.export_path:
                export_model(st, cfg.export_path)

    def do_eval() -> dict:
        res = evaluate_sampler(ema, eval_set)
        rec = {"kind": "eval", "step": prog["step"], "samples": prog["samples"], "wall_s": round(prog["wall_s"], 1),
               **res}
        history.append(rec)
        log_json(rec)
        log.info("eval step %d: held-out pos %.2f%% (random %.2f%%) ori %.1f deg, best ori %.1f deg", prog["step"],
                 res["pos_median"], res["rand_pos_median"], res["ori_median"], res["ori_best_median"])
        return rec

    if is_main and state is None:
        ref = evaluate_sampler(teacher, eval_set, steps=cfg.teacher_steps)
        log_json({"kind": "teacher_eval", **ref})
        log.info("teacher (%d steps): held-out pos %.2f%% ori %.1f deg", cfg.teacher_steps, ref["pos_median"],
                 ref["ori_median"])
        do_eval()

    stopper = _Stop()
    old = {s: signal.signal(s, stopper) for s in (signal.SIGINT, signal.SIGTERM)}
    t0, wall0 = time.time(), prog["wall_s"]
    last_ckpt = last_export = prog["wall_s"]
    per_step = cfg.targets_per_step * cfg.draws * world
    bar = None
    if is_main and progress:
        from tqdm import tqdm
        bar = tqdm(desc="distill", unit="step", initial=prog["step"], dynamic_ncols=True, mininterval=5.0)
    rate_t, rate_s = time.time(), prog["samples"]
    stop_reason = "steps"
    model.train()
    while prog["step"] < cfg.steps:
        step = prog["step"]
        lr = cfg.lr * min(1.0, (step + 1) / cfg.warmup_steps)
        for gp in opt.param_groups:
            gp["lr"] = lr
        ch, targets, _theta = data.batch(cfg.targets_per_step, gen)
        loss, parts = distillation_loss(net, teacher, ch, targets, cfg, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        with torch.no_grad():
            dcy = min(cfg.ema_decay, (1 + step) / (10 + step))
            for pe, pm in zip(ema.parameters(), model.parameters()):
                pe.mul_(dcy).add_(pm.detach(), alpha=1 - dcy)
        prog["step"] += 1
        prog["samples"] += per_step
        prog["wall_s"] = wall0 + time.time() - t0
        if bar is not None:
            bar.update(1)
        if prog["step"] % cfg.log_every:
            continue
        now = time.time()
        sps = (prog["samples"] - rate_s) / max(1e-9, now - rate_t)
        rate_t, rate_s = now, prog["samples"]
        log_json({"kind": "train", "step": prog["step"], "samples": prog["samples"], "wall_s": round(prog["wall_s"], 1),
                  "lr": lr, "grad_norm": float(gn), "samples_per_s": round(sps, 1),
                  **{k: round(v, 5) for k, v in parts.items()}})
        if bar is not None:
            bar.set_postfix(loss=f"{parts['loss']:.4f}", sps=f"{sps:.0f}", refresh=False)
        w = prog["wall_s"]
        flags = torch.tensor([float(stopper.flag or (max_minutes > 0 and (now - t0) / 60 >= max_minutes)),
                              float((w - last_ckpt) / 60 >= cfg.ckpt_every_minutes),
                              float((w - last_export) / 60 >= cfg.export_every_minutes)])
        if world > 1:
            torch.distributed.all_reduce(flags, op=torch.distributed.ReduceOp.MAX)
        stop, want_ckpt, want_export = (bool(f) for f in flags)
        if is_main and prog["step"] % cfg.eval_every_steps == 0:
            do_eval()
        if want_ckpt or want_export or stop:
            save(export=want_export or stop)
            last_ckpt = w
            if want_export or stop:
                last_export = w
        if stop:
            stop_reason = "signal" if stopper.flag else "time"
            break
    if bar is not None:
        bar.close()
    if stop_reason == "steps":
        save(export=True)
    for s, h in old.items():
        signal.signal(s, h)
    return {"progress": dict(prog), "metrics": history[-1] if history else {}, "stop": stop_reason, "ema": ema}


def main(argv: Optional[list] = None) -> None:
    """`python scripts/distill.py` / `morphik distill`: start or resume a distillation run."""
    import argparse

    ap = argparse.ArgumentParser(prog="morphik distill", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--name", default="morphik-cpu-fast", help="run name: runs/<name>/ and the export models/<name>.pt")
    ap.add_argument("--runs", default="runs")
    ap.add_argument("--export", default=None, help="export path (default models/<name>.pt; 'none' to skip)")
    ap.add_argument("--resume", action="store_true", help="continue runs/<name>/last.pt exactly")
    ap.add_argument("--preset", choices=list(ONESTEP_PRESETS), default=None)
    ap.add_argument("--teacher", default=None, help="the flow model to distil (an export or last.pt)")
    ap.add_argument("--teacher-steps", type=int, default=None)
    ap.add_argument("--targets-per-step", type=int, default=None)
    ap.add_argument("--draws", type=int, default=None)
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--lambda-fk", type=float, default=None)
    ap.add_argument("--w-ori", type=float, default=None)
    ap.add_argument("--pool", type=int, default=None, help="training robots (0: the whole train split)")
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--eval-every", type=int, default=None, help="steps between held-out evaluations")
    ap.add_argument("--max-minutes", type=float, default=0.0, help="stop and checkpoint after this long")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    run_dir = os.path.join(a.runs, a.name)
    if a.resume:
        from .checkpoint import load_state
        cfg = DistillConfig.from_dict(load_state(os.path.join(run_dir, "last.pt"))["train_config"])
    else:
        cfg = DistillConfig()
        cfg.export_path = os.path.join("models", f"{a.name}.pt")
    cfg.run_dir = run_dir
    if a.export is not None:
        cfg.export_path = None if a.export == "none" else a.export
    for flag, key in (("preset", "preset"), ("teacher", "teacher"), ("teacher_steps", "teacher_steps"),
                      ("targets_per_step", "targets_per_step"), ("draws", "draws"), ("lr", "lr"),
                      ("lambda_fk", "lambda_fk"), ("w_ori", "w_ori"), ("pool", "pool"), ("steps", "steps"),
                      ("threads", "threads"), ("eval_every", "eval_every_steps"), ("seed", "seed")):
        if getattr(a, flag) is not None:
            setattr(cfg, key, getattr(a, flag))
    out = distill(cfg, resume=a.resume, max_minutes=a.max_minutes, progress=not a.no_progress)
    if int(os.environ.get("RANK", 0)) == 0:
        print(json.dumps({"progress": out["progress"], "stop": out["stop"], "metrics": out["metrics"]}))


if __name__ == "__main__":
    main()
