"""A training run: curriculum over the robot pool, periodic evaluation, checkpoints, exports, DDP, resume.

Curriculum: the robot pool grows through `TrainConfig.curriculum` stages (prefixes of the train split); a
stage ends after its budget (flow samples, minutes or steps) or once the model's best-of-16 error on its own
pool falls below `widen_ratio` times the random-seed error.

Multi-process: run `scripts/train.py` (or `morphik train`) under `torchrun`; DDP uses gloo on CPU and NCCL on
CUDA. Control decisions (evaluate, checkpoint, widen, stop) are made on rank 0 and broadcast.

Resume (`resume=True`) continues `<run_dir>/last.pt` exactly: model, EMA, optimiser, step, RNG, curriculum.
"""
from __future__ import annotations

import json
import logging
import os
import signal
import sys
import time
from dataclasses import asdict
from typing import Any, Callable, Optional

import torch

from .. import checkpoint as ckpt_mod
from ..._threads import set_threads
from ..model import MODEL_PRESETS, ModelConfig, MorphIK
from .config import TrainConfig, learning_rate
from .data import OnlineData
from .monitor import EvalSet, evaluate
from .step import TrainStep

__all__ = ["train", "StopOnSignal", "SaveCadence"]

log = logging.getLogger("morphik.learn.training")


def _dist_info() -> tuple[int, int]:
    if "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1:
        return int(os.environ.get("RANK", 0)), int(os.environ["WORLD_SIZE"])
    return 0, 1


def _load_pool(size: int, pool_fn: Callable[[], Any]):
    full = pool_fn()
    n = len(full) if size <= 0 else min(size, len(full))
    return full.subset(slice(0, n))


class StopOnSignal:
    """SIGINT/SIGTERM handler: ask a training loop to checkpoint and stop after the current step."""

    def __init__(self):
        self.flag = False

    def __call__(self, signum, frame):
        self.flag = True


def finish_run(bar: Any, stop_reason: str, save: Callable[..., None], handlers: dict,
               final_eval: Optional[Callable[[], None]] = None) -> None:
    """The end of a training loop (training and distillation): the progress bar closed; when the step budget ran
    out (not a signal or the clock, which saved already), a last evaluation and the final export; the signal
    handlers the loop replaced restored."""
    if bar is not None:
        bar.close()
    if stop_reason == "steps":
        if final_eval is not None:
            final_eval()
        save(export=True)
    for s, h in handlers.items():
        signal.signal(s, h)


class SaveCadence:
    """When a run writes its state (`last.pt`) and when it exports: every `ckpt_minutes` and `export_minutes` of
    the run's wall time, and whenever it stops (an export then too). One rule for training and distillation."""

    def __init__(self, wall: float, ckpt_minutes: float, export_minutes: float):
        self.last_ckpt = self.last_export = wall
        self.ckpt_minutes, self.export_minutes = ckpt_minutes, export_minutes

    def due(self, wall: float) -> tuple[bool, bool]:
        """(a state write is due, an export is due) at the run's wall time `wall` [s]."""
        return ((wall - self.last_ckpt) / 60.0 >= self.ckpt_minutes,
                (wall - self.last_export) / 60.0 >= self.export_minutes)

    def save_if_due(self, save: Callable[..., None], wall: float, want_ckpt: bool, want_export: bool,
                    stop: bool) -> None:
        """`save(export=...)` when a write or an export is due or the run stops, and the clocks restarted."""
        if want_ckpt or want_export or stop:
            save(export=want_export or stop)
            self.last_ckpt = wall
            if want_export or stop:
                self.last_export = wall


def train(cfg: TrainConfig, model_cfg: Optional[ModelConfig] = None, resume: bool = False,
          init_from: Optional[str] = None, train_pool=None, eval_pool=None, max_minutes: float = 0.0,
          device: Optional[str] = None) -> dict:
    """Run (or resume) training; returns the final state summary.

    Args:
        cfg: the run's training config (overrides the stored one on resume except where noted in train.py).
        model_cfg: model sizes; default the preset `cfg.preset`.
        resume: continue `<run_dir>/last.pt` exactly (model, EMA, optimiser, step, RNG, curriculum).
        init_from: start from an exported model (`models/<name>.pt`) with a fresh optimiser.
        train_pool / eval_pool: callables returning PackedChains (default: the zoo's train / held-out splits).
        max_minutes: stop (and checkpoint) after this many minutes of this process (0 = no limit).
        device: torch device (default: CUDA when available, else CPU).

    Returns:
        {"progress", "metrics" (the last evaluation), "stop" ("steps", "time" or "signal"), "model", "ema"}.
    """
    rank, world = _dist_info()
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    if world > 1 and not torch.distributed.is_initialized():
        backend = "nccl" if dev.type == "cuda" else "gloo"
        torch.distributed.init_process_group(backend)
        if dev.type == "cuda":
            dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
            torch.cuda.set_device(dev)
    if cfg.threads > 0:
        set_threads(cfg.threads, core=False)
    if train_pool is None:
        from ...robots.zoo import load_zoo
        train_pool = lambda: load_zoo(split="train", dofs=cfg.dofs)  # noqa: E731
    if eval_pool is None:
        from ...robots.zoo import load_zoo
        eval_pool = lambda: load_zoo(split="heldout", dofs=cfg.dofs)  # noqa: E731

    state = None
    if resume:
        state = ckpt_mod.load_state(os.path.join(cfg.run_dir, "last.pt"))
        model_cfg = ModelConfig(**state["model_config"])
    elif init_from:
        exp = torch.load(init_from, map_location="cpu", weights_only=False)
        model_cfg = ModelConfig(**exp["model_config"])
    model_cfg = model_cfg or ModelConfig(**MODEL_PRESETS[cfg.preset])

    torch.manual_seed(cfg.seed)
    model = MorphIK(model_cfg).to(dev)
    ema = MorphIK(model_cfg).to(dev)
    ema.load_state_dict(model.state_dict())
    ema.requires_grad_(False)
    stepper = TrainStep(model, loss=cfg.loss, draws=cfg.draws, grad_clip=cfg.grad_clip, ema_decay=cfg.ema_decay,
                        bf16=cfg.bf16, optimizer={"lr": cfg.lr, "weight_decay": cfg.weight_decay}, ema=ema)
    gen = torch.Generator().manual_seed(cfg.seed * 1000 + rank)
    prog = {"step": 0, "samples": 0, "wall_s": 0.0, "stage": 0, "stage_start_step": 0, "stage_start_wall": 0.0,
            "stage_start_samples": 0}
    history: list = []
    if state is not None:
        model.load_state_dict(state["model"])
        ema.load_state_dict(state["ema"])
        stepper.opt.load_state_dict(state["optimizer"])
        prog.update(state["progress"])
        if len(state["rng"]["data"]) == world:
            gen.set_state(state["rng"]["data"][rank])
        else:  # resumed on a different number of processes: fresh, distinct streams per rank
            gen.manual_seed(cfg.seed * 1000 + rank + 7919 * prog["step"])
        torch.set_rng_state(state["rng"]["torch"])
        history = state.get("metrics", [])
    elif init_from:
        sd = {k: v.float() for k, v in exp["ema"].items()}
        model.load_state_dict(sd)
        ema.load_state_dict(sd)
        prog.update({k: exp.get("progress", {}).get(k, prog[k]) for k in prog})
        history = list(exp.get("metrics", []))
    if world > 1:  # after loading, as every rank holds the same weights by then
        stepper.net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[dev.index] if dev.type == "cuda" else None)

    def make_data(stage: int) -> tuple[OnlineData, Any]:
        size = int(cfg.curriculum[min(stage, len(cfg.curriculum) - 1)][0])
        pool = _load_pool(size, train_pool)
        return OnlineData(pool, device=dev, collision_filter=cfg.collision_filter, margin=cfg.collision_margin), pool

    data, pool = make_data(prog["stage"])
    is_main = rank == 0
    eval_set = pool_eval = None
    if is_main:
        eval_set = EvalSet.build(eval_pool(), cfg.eval_robots, cfg.eval_targets, collision_filter=cfg.collision_filter)
        pool_eval = EvalSet.build(pool, cfg.eval_robots, cfg.eval_targets, seed=99, collision_filter=cfg.collision_filter)
    os.makedirs(cfg.run_dir, exist_ok=True) if is_main else None
    metrics_path = os.path.join(cfg.run_dir, "metrics.jsonl")

    def log_json(rec: dict) -> None:
        if is_main:
            with open(metrics_path, "a") as f:
                f.write(json.dumps(rec) + "\n")

    stopper = StopOnSignal()
    old_handlers = {}
    for s in (signal.SIGINT, signal.SIGTERM):
        try:
            old_handlers[s] = signal.signal(s, stopper)
        except ValueError:  # not the main thread
            pass

    def full_state() -> dict:
        gens = [gen.get_state()]
        if world > 1:
            gathered = [None] * world
            torch.distributed.all_gather_object(gathered, gen.get_state())
            gens = gathered
        return ckpt_mod.build_checkpoint(asdict(model_cfg), ema.state_dict(), train_config=asdict(cfg),
                                         progress=prog, metrics=history, model=model.state_dict(),
                                         optimizer=stepper.opt.state_dict(),
                                         rng={"data": gens, "torch": torch.get_rng_state()})

    def save(export: bool) -> None:
        st = full_state()  # collective under DDP: every rank calls it
        if is_main:
            ckpt_mod.save_state(st, os.path.join(cfg.run_dir, "last.pt"))
            if export and cfg.export_path:
                ckpt_mod.export_model(st, cfg.export_path)

    def budget_done() -> bool:
        stage = prog["stage"]
        if stage >= len(cfg.curriculum) - 1:
            return False
        budget = float(cfg.curriculum[stage][1])
        if cfg.curriculum_unit == "steps":
            return prog["step"] - prog["stage_start_step"] >= budget
        if cfg.curriculum_unit == "msamples":
            return (prog["samples"] - prog.get("stage_start_samples", 0)) / 1e6 >= budget
        return (prog["wall_s"] - prog["stage_start_wall"]) / 60.0 >= budget

    def do_eval() -> dict:
        res = evaluate(ema, eval_set)
        resp = evaluate(ema, pool_eval)
        rec = {"kind": "eval", "step": prog["step"], "samples": prog["samples"], "wall_s": round(prog["wall_s"], 1),
               "stage": prog["stage"], "pool": len(data), **res,
               "pool_pos_median": resp["pos_median"], "pool_ratio": resp["ratio_pos_median"],
               "pool_ori_median": resp["ori_median"]}
        history.append(rec)
        log_json(rec)
        log.info("eval step %d: held-out pos %.2f%% (random %.2f%%) ori %.1f deg (random %.1f); pool ratio %.2f",
                 prog["step"], res["pos_median"], res["rand_pos_median"], res["ori_median"], res["rand_ori_median"],
                 resp["ratio_pos_median"])
        return rec

    t_start = time.time()
    last_eval = prog["wall_s"]
    cadence = SaveCadence(prog["wall_s"], cfg.ckpt_every_minutes, cfg.export_every_minutes)
    per_step = cfg.targets_per_step * cfg.draws
    bar = None
    if is_main and cfg.progress:
        from tqdm import tqdm
        bar = tqdm(total=cfg.steps, initial=prog["step"], dynamic_ncols=True, mininterval=1.0 if sys.stderr.isatty() else 30.0)
    wall0 = prog["wall_s"]
    rate_t, rate_s = time.time(), prog["samples"]
    model.train()
    stop_reason = "steps"
    while prog["step"] < cfg.steps:
        step = prog["step"]
        stepper.set_lr(learning_rate(cfg, step))
        parts = stepper(data.batch(cfg.targets_per_step, gen), gen, step)
        prog["step"] += 1
        prog["samples"] += per_step * world
        prog["wall_s"] = wall0 + time.time() - t_start
        if bar is not None:
            bar.update(1)
        if prog["step"] % cfg.log_every == 0:
            now = time.time()
            sps = (prog["samples"] - rate_s) / max(1e-9, now - rate_t)
            rate_t, rate_s = now, prog["samples"]
            losses = {k: round(v, 5) for k, v in parts.items() if k != "grad_norm"}
            rec = {"kind": "train", "step": prog["step"], "samples": prog["samples"], "wall_s": round(prog["wall_s"], 1),
                   "lr": learning_rate(cfg, step), "grad_norm": parts["grad_norm"], "samples_per_s": round(sps, 1),
                   "stage": prog["stage"], "pool": len(data), **losses}
            log_json(rec)
            if bar is not None:
                bar.set_postfix(loss=f"{parts['loss']:.4f}", sps=f"{sps:.0f}", pool=len(data), refresh=False)
            # control decisions are made on rank 0 and broadcast, so all ranks act in the same step
            w = prog["wall_s"]
            if cfg.eval_every_steps > 0:
                want_eval = prog["step"] % cfg.eval_every_steps == 0
            else:
                want_eval = (w - last_eval) / 60.0 >= cfg.eval_every_minutes
            flags = [stopper.flag or (max_minutes > 0 and (time.time() - t_start) / 60 >= max_minutes),
                     want_eval, *cadence.due(w), False]
            if is_main:
                if want_eval:
                    rec = do_eval()
                    last_eval = w
                    flags[4] = rec["pool_ratio"] < cfg.widen_ratio and prog["stage"] < len(cfg.curriculum) - 1
                flags[4] = flags[4] or budget_done()
            if world > 1:
                tflags = torch.tensor([float(f) for f in flags])
                torch.distributed.broadcast(tflags[1:], 0)
                stop_t = tflags[:1].clone()
                torch.distributed.all_reduce(stop_t, op=torch.distributed.ReduceOp.MAX)
                flags = [bool(stop_t[0])] + [bool(x) for x in tflags[1:]]
            stop, _, want_ckpt, want_export, widen = flags
            if widen:
                prog["stage"] += 1
                prog["stage_start_step"], prog["stage_start_wall"] = prog["step"], prog["wall_s"]
                prog["stage_start_samples"] = prog["samples"]
                data, pool = make_data(prog["stage"])
                if is_main:
                    pool_eval = EvalSet.build(pool, cfg.eval_robots, cfg.eval_targets, seed=99,
                                              collision_filter=cfg.collision_filter)
                    log_json({"kind": "stage", "step": prog["step"], "stage": prog["stage"], "pool": len(data)})
                    log.info("curriculum: stage %d, pool %d robots", prog["stage"], len(data))
            cadence.save_if_due(save, w, want_ckpt, want_export, stop)
            if stop:
                stop_reason = "signal" if stopper.flag else "time"
                break
    finish_run(bar, stop_reason, save, old_handlers, do_eval if is_main else None)
    out = {"progress": dict(prog), "metrics": history[-1] if history else {}, "stop": stop_reason}
    out["model"], out["ema"] = model, ema
    if world > 1:
        torch.distributed.barrier()
    return out
