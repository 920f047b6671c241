"""Training MorphIK: losses, online batches from the zoo, held-out evaluation, curriculum, EMA, DDP, checkpoints.

Data are made online (paper, "Dataset"): pick training robots, sample q uniformly within the limits, drop
capsule-self-colliding samples (C++ `self_collision_packed`), compute the target pose by torch FK. Each target
is encoded once and used for `draws` (noise, t) pairs.

Loss (paper, "Losses"): `lambda_fm * MSE(v, x_1 - x_0) + lambda_fk * gamma(t) * (w_p * L_pos + w_o * L_ori)` on
the one-step endpoint `q_hat = x_t + (1 - t) v`, with `gamma(t) = t^2` for `t >= 1/2` else 0; `L_pos` is
smooth-L1 on the tool position (canonical units, reach 1), `L_ori` the sign-invariant smooth-L1 on the
tool quaternion.

Curriculum: the robot pool grows through `TrainConfig.curriculum` stages (prefixes of the train split); a
stage ends after its budget (minutes or steps) or once the model's best-of-16 error on its own pool falls
below `widen_ratio` times the random-seed error.

Multi-process: run `scripts/train.py` under `torchrun`; DDP uses gloo on CPU and NCCL on CUDA.
"""
from __future__ import annotations

import json
import logging
import math
import os
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Optional

import numpy as np
import torch
import torch.nn.functional as F

from . import kinematics
from .model import MODEL_PRESETS, ChainTensors, ModelConfig, MorphIK, chain_tensors

__all__ = ["LossConfig", "TrainConfig", "flow_matching_loss", "OnlineData", "EvalSet", "evaluate", "train",
           "toy_chains", "time_gate"]

log = logging.getLogger("morphik.training")


# ------------------------------------------------------------------------------------------------
# configuration
@dataclass
class LossConfig:
    """Weights of the training objective (paper defaults: lambda_fk : lambda_fm = 6 : 1, w_p : w_o = 5 : 1)."""

    lambda_fm: float = 1.0
    lambda_fk: float = 6.0
    w_pos: float = 5.0
    w_ori: float = 1.0
    beta: float = 1.0            # smooth-L1 transition (canonical length units / quaternion units)
    gate_start: float = 0.5      # gamma(t) = t^2 for t >= gate_start, else 0


@dataclass
class TrainConfig:
    """Everything a run needs besides the model sizes; stored in every checkpoint."""

    preset: str = "cpu-xs"
    name: str = "morphik-cpu-xs"
    run_dir: str = "runs/morphik-cpu-xs"
    export_path: Optional[str] = "models/morphik-cpu-xs.pt"
    steps: int = 24_000                # sets the LR schedule; extend with --steps on --resume
    targets_per_step: int = 512       # per process; each gives `draws` flow samples
    draws: int = 4                    # (noise, t) pairs per encoded target
    lr: float = 5.4e-4
    lr_final: float = 8e-6
    lr_constant_frac: float = 0.35    # constant for this fraction of `steps`, then linear to lr_final
    warmup_steps: int = 100
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    bf16: bool = True                 # bf16 autocast for the network (FK and output layer stay fp32)
    loss: LossConfig = field(default_factory=LossConfig)
    collision_margin: float = 0.0
    collision_filter: bool = True
    # curriculum: [pool size (0 = the whole train split), budget]; budget in `curriculum_unit`
    curriculum: list = field(default_factory=lambda: [[64, 0.8], [512, 1.2], [5000, 2.5], [50000, 4.0], [0, 0.0]])
    curriculum_unit: str = "msamples"  # millions of flow samples; or "minutes" (wall) or "steps"
    widen_ratio: float = 0.45
    dofs: tuple = (6, 7, 8, 9)
    eval_every_minutes: float = 2.5
    eval_every_steps: int = 0         # > 0: evaluate on steps instead of minutes (tests)
    eval_robots: int = 64
    eval_targets: int = 4
    ckpt_every_minutes: float = 3.0
    export_every_minutes: float = 5.0
    log_every: int = 20
    seed: int = 0
    threads: int = 0                  # torch threads per process; 0 leaves torch's default
    progress: bool = True

    @staticmethod
    def from_dict(d: dict) -> "TrainConfig":
        d = dict(d)
        d["loss"] = LossConfig(**d.get("loss", {}))
        d["dofs"] = tuple(d.get("dofs", (6, 7, 8, 9)))
        return TrainConfig(**{k: v for k, v in d.items() if k in TrainConfig.__dataclass_fields__})


def learning_rate(cfg: TrainConfig, step: int) -> float:
    """Short linear warm-up, constant `lr` until `lr_constant_frac * steps`, then linear down to `lr_final`."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    s0 = cfg.lr_constant_frac * cfg.steps
    if step < s0:
        return cfg.lr
    frac = min(1.0, (step - s0) / max(1.0, cfg.steps - s0))
    return cfg.lr + frac * (cfg.lr_final - cfg.lr)


# ------------------------------------------------------------------------------------------------
# loss
def time_gate(t: torch.Tensor, start: float = 0.5) -> torch.Tensor:
    """gamma(t): t^2 for t >= start, else 0."""
    return torch.where(t >= start, t * t, torch.zeros_like(t))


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
    x_t = (1 - t[..., None]) * x_0 + t[..., None] * x_1
    with torch.autocast(device_type=dev.type, dtype=torch.bfloat16, enabled=bf16):
        v = model(chains, targets, x_t, t)
    v = v.float() if dt == torch.float32 else v.to(dt)
    dof = chains.dof.to(dt)[:, None]
    fm = (((v - (x_1 - x_0)) ** 2) * mask).sum(-1) / dof                      # (B, S) per-joint MSE
    gamma = time_gate(t, cfg.gate_start)
    sel = gamma.reshape(-1) > 0
    fk_term = torch.zeros((), device=dev, dtype=dt)
    pos_l = ori_l = torch.zeros((), device=dev, dtype=dt)
    if cfg.lambda_fk > 0 and bool(sel.any()):
        q_hat = (x_t + (1 - t[..., None]) * v).reshape(B * draws, n)[sel]
        rows = torch.arange(B, device=dev).repeat_interleave(draws)[sel]
        ch = chains.index(rows)
        T_hat = kinematics.fk(ch.w, ch.p, ch.M, ch.to_theta(q_hat))
        T_tgt = targets[rows]
        pos = F.smooth_l1_loss(T_hat[:, :3, 3], T_tgt[:, :3, 3], reduction="none", beta=cfg.beta).mean(-1)
        qh = kinematics.quaternion_from_matrix(T_hat[:, :3, :3])
        qt = kinematics.quaternion_from_matrix(T_tgt[:, :3, :3])
        ori = torch.minimum(F.smooth_l1_loss(qh, qt, reduction="none", beta=cfg.beta).mean(-1),
                            F.smooth_l1_loss(-qh, qt, reduction="none", beta=cfg.beta).mean(-1))
        g = gamma.reshape(-1)[sel]
        fk_term = (g * (cfg.w_pos * pos + cfg.w_ori * ori)).sum() / (B * draws)
        pos_l, ori_l = pos.mean(), ori.mean()
    loss = cfg.lambda_fm * fm.mean() + cfg.lambda_fk * fk_term
    return loss, {"loss": float(loss.detach()), "fm": float(fm.detach().mean()), "pos": float(pos_l.detach()),
                  "ori": float(ori_l.detach())}


# ------------------------------------------------------------------------------------------------
# data
def toy_chains(count: int, dofs=(6, 7, 8, 9), seed: int = 0):
    """Random unit-scale packed chains with symmetric limits, for tests and benchmarks (not the zoo recipe)."""
    from .chain import PackedChains

    rng = np.random.default_rng(seed)
    R = count
    w = np.zeros((R, 9, 3)); p = np.zeros((R, 9, 3)); lo = np.zeros((R, 9)); up = np.zeros((R, 9))
    M = np.tile(np.eye(4), (R, 1, 1)); dof = np.zeros(R, dtype=np.int64); radii = np.zeros((R, 9))
    for r in range(R):
        n = int(dofs[r % len(dofs)])
        dirs = rng.normal(size=(n, 3)); dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        seg = rng.dirichlet(2 * np.ones(n + 1)) if n > 0 else np.ones(1)
        pts = np.zeros((n + 1, 3))
        for k in range(1, n + 1):
            d = rng.normal(size=3); d /= np.linalg.norm(d)
            pts[k] = pts[k - 1] + seg[k - 1] * d
        tool = pts[-1] + seg[-1] * np.array([0.0, 0.0, 1.0])
        half = rng.uniform(0.9, np.pi, size=n)
        A = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        A *= np.sign(np.linalg.det(A))
        w[r, :n], p[r, :n], lo[r, :n], up[r, :n], dof[r], radii[r, :n] = dirs, pts[:n], -half, half, n, 0.01
        M[r, :3, :3], M[r, :3, 3] = A, tool
    return PackedChains(w, p, lo, up, M, dof, radii)


class OnlineData:
    """Collision-free training triplets (chain, target pose, theta) drawn online from a pool of packed chains."""

    def __init__(self, pool, device="cpu", collision_filter: bool = True, margin: float = 0.0):
        self.pool = pool
        self.tensors = chain_tensors(pool, device=device, dtype=torch.float32)
        self.lower64 = torch.as_tensor(pool.lower, dtype=torch.float64)
        self.range64 = torch.as_tensor(pool.upper - pool.lower, dtype=torch.float64)
        self.collision_filter, self.margin, self.device = collision_filter, margin, device

    def __len__(self) -> int:
        return len(self.pool)

    def sample_q(self, idx: torch.Tensor, generator: torch.Generator) -> np.ndarray:
        """Collision-free configurations `(len(idx), 9)` float64 for the chains `idx` (resampling collisions)."""
        theta = self.lower64[idx] + torch.rand(len(idx), 9, generator=generator, dtype=torch.float64) * self.range64[idx]
        theta = theta.numpy()
        if not self.collision_filter:
            return theta
        from . import _core

        ii = idx.numpy()
        todo = np.arange(len(ii))
        P = self.pool
        for _ in range(20):
            j = ii[todo]
            col, _d = _core.self_collision_packed(P.w[j], P.p[j], P.M[j], P.dof[j], np.ascontiguousarray(theta[todo]),
                                                  P.radii[j], float(self.margin))
            todo = todo[np.asarray(col, dtype=bool)]
            if len(todo) == 0:
                break
            fresh = self.lower64[ii[todo]] + torch.rand(len(todo), 9, generator=generator,
                                                        dtype=torch.float64) * self.range64[ii[todo]]
            theta[todo] = fresh.numpy()
        return theta

    def batch(self, n: int, generator: torch.Generator) -> tuple[ChainTensors, torch.Tensor, torch.Tensor]:
        """(chains, targets (n,4,4), theta (n,9)) float32 on the data device."""
        idx = torch.randint(len(self.pool), (n,), generator=generator)
        theta = torch.as_tensor(self.sample_q(idx, generator), dtype=torch.float32, device=self.device)
        ch = self.tensors.index(idx.to(self.device))
        with torch.no_grad():
            targets = kinematics.fk(ch.w, ch.p, ch.M, theta)
        return ch, targets, theta


# ------------------------------------------------------------------------------------------------
# evaluation
@dataclass
class EvalSet:
    """A fixed set of (chain, target) pairs and the random-seed baseline on it (same numbers every time)."""

    chains: ChainTensors
    targets: torch.Tensor
    random_pos: np.ndarray     # best-of-16 random-seed position error, % of reach, per target
    random_ori: np.ndarray     # orientation error [deg] of that seed
    random_ori_best: np.ndarray = None  # best-of-16 orientation error [deg] (selected by orientation)

    @staticmethod
    def build(pool, robots: int = 64, targets: int = 4, seed: int = 1234, collision_filter: bool = True) -> "EvalSet":
        R = len(pool)
        pick = np.unique(np.linspace(0, R - 1, min(robots, R)).round().astype(int))
        sub = pool.subset(pick)
        data = OnlineData(sub, collision_filter=collision_filter)
        g = torch.Generator().manual_seed(seed)
        idx = torch.arange(len(sub)).repeat_interleave(targets)
        theta = torch.as_tensor(data.sample_q(idx, g), dtype=torch.float64)
        ch64 = chain_tensors(sub, dtype=torch.float64).index(idx)
        T = kinematics.fk(ch64.w, ch64.p, ch64.M, theta)
        # random baseline: 16 uniform in-limit seeds, best by position
        S = 16
        u = torch.rand(len(idx), S, 9, generator=g, dtype=torch.float64)
        th_r = ch64.lower[:, None] + u * (ch64.upper - ch64.lower)[:, None]
        pos, ori = _errors(ch64, th_r, T)
        best = pos.argmin(1)
        ar = torch.arange(len(idx))
        return EvalSet(ch64.to(dtype=torch.float32), T.float(), (pos[ar, best] * 100).numpy(),
                       np.degrees(ori[ar, best].numpy()), np.degrees(ori.min(1).values.numpy()))


def _errors(ch: ChainTensors, theta: torch.Tensor, T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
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
    pos, ori = _errors(es.chains.to(dtype=torch.float64), th.cpu().double(), es.targets.double())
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


# ------------------------------------------------------------------------------------------------
# training loop
def _dist_info() -> tuple[int, int]:
    if "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1:
        return int(os.environ.get("RANK", 0)), int(os.environ["WORLD_SIZE"])
    return 0, 1


@torch.no_grad()
def update_ema(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """ema <- decay * ema + (1 - decay) * model, parameter by parameter."""
    for pe, pm in zip(ema.parameters(), model.parameters()):
        pe.mul_(decay).add_(pm.detach(), alpha=1 - decay)


def _load_pool(cfg: TrainConfig, size: int, pool_fn):
    full = pool_fn()
    n = len(full) if size <= 0 else min(size, len(full))
    return full.subset(slice(0, n))


class _Stop:
    def __init__(self):
        self.flag = False

    def __call__(self, signum, frame):
        self.flag = True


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
    """
    from . import checkpoint as ckpt_mod

    rank, world = _dist_info()
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    if world > 1 and not torch.distributed.is_initialized():
        backend = "nccl" if dev.type == "cuda" else "gloo"
        torch.distributed.init_process_group(backend)
        if dev.type == "cuda":
            dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
            torch.cuda.set_device(dev)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    if train_pool is None:
        from .zoo import load_zoo
        train_pool = lambda: load_zoo(split="train", dofs=cfg.dofs)  # noqa: E731
    if eval_pool is None:
        from .zoo import load_zoo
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
    decay_params = [p for n_, p in model.named_parameters() if p.dim() >= 2]
    other = [p for n_, p in model.named_parameters() if p.dim() < 2]
    opt = torch.optim.AdamW([{"params": decay_params, "weight_decay": cfg.weight_decay},
                             {"params": other, "weight_decay": 0.0}], lr=cfg.lr, betas=(0.9, 0.99))
    gen = torch.Generator().manual_seed(cfg.seed * 1000 + rank)
    prog = {"step": 0, "samples": 0, "wall_s": 0.0, "stage": 0, "stage_start_step": 0, "stage_start_wall": 0.0,
            "stage_start_samples": 0}
    history: list = []
    if state is not None:
        model.load_state_dict(state["model"])
        ema.load_state_dict(state["ema"])
        opt.load_state_dict(state["optimizer"])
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

    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda" else None)

    def make_data(stage: int) -> tuple[OnlineData, Any]:
        size = int(cfg.curriculum[min(stage, len(cfg.curriculum) - 1)][0])
        pool = _load_pool(cfg, size, train_pool)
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

    stopper = _Stop()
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
        return {"format_version": 1, "model_config": asdict(model_cfg), "train_config": asdict(cfg),
                "model": model.state_dict(), "ema": ema.state_dict(), "optimizer": opt.state_dict(),
                "progress": dict(prog), "rng": {"data": gens, "torch": torch.get_rng_state()}, "metrics": history}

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
    last_ckpt = last_export = last_eval = prog["wall_s"]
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
        for gparam in opt.param_groups:
            gparam["lr"] = learning_rate(cfg, step)
        ch, targets, theta = data.batch(cfg.targets_per_step, gen)
        loss, parts = flow_matching_loss(net, ch, targets, theta, cfg.loss, draws=cfg.draws, generator=gen,
                                         bf16=cfg.bf16)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        update_ema(ema, model, min(cfg.ema_decay, (1 + step) / (10 + step)))
        prog["step"] += 1
        prog["samples"] += per_step * world
        prog["wall_s"] = wall0 + time.time() - t_start
        if bar is not None:
            bar.update(1)
        if prog["step"] % cfg.log_every == 0:
            now = time.time()
            sps = (prog["samples"] - rate_s) / max(1e-9, now - rate_t)
            rate_t, rate_s = now, prog["samples"]
            rec = {"kind": "train", "step": prog["step"], "samples": prog["samples"], "wall_s": round(prog["wall_s"], 1),
                   "lr": learning_rate(cfg, step), "grad_norm": float(gn), "samples_per_s": round(sps, 1),
                   "stage": prog["stage"], "pool": len(data), **{k: round(v, 5) for k, v in parts.items()}}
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
                     want_eval, (w - last_ckpt) / 60.0 >= cfg.ckpt_every_minutes,
                     (w - last_export) / 60.0 >= cfg.export_every_minutes, False]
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
        if is_main:
            do_eval()
        save(export=True)
    for s, h in old_handlers.items():
        signal.signal(s, h)
    out = {"progress": dict(prog), "metrics": history[-1] if history else {}, "stop": stop_reason}
    out["model"], out["ema"] = model, ema
    if world > 1:
        torch.distributed.barrier()
    return out
