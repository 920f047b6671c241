"""Distil the flow model (teacher, `MorphIK`, several Euler steps) into the one-step student (`OneStepIK`).

Why distillation: one Euler step of a flow model returns the conditional *mean* of the solutions (every noise
draw lands on the same blurred average), so a one-step sampler must learn the flow's whole ODE map z -> x.
Regressing the teacher's ODE endpoint for the same noise keeps the teacher's diversity (different z land in
different solution branches), and the FK loss on the student's output (paper, "Losses") lets the student
become more accurate than its teacher.

Loss per sample: `lambda_d * MSE(x_s(z), x_T(z)) + lambda_fk * (w_p * L_pos + w_o * L_ori)` with `x_T(z)` the
teacher's `teacher_steps`-step Euler endpoint (clamped to the limits, no gradient) and the FK terms the
paper's smooth-L1 position and sign-invariant quaternion losses on FK(x_s(z)); `lambda_wta` adds the same
FK loss on each target's most accurate draw only (winner takes all: the raw best-of-16 a solve selects is
what improves, while the other draws stay on the teacher's branches).

Data: the zoo's training robots, online (uniform q within limits, capsule self-collision filter, torch FK):
on CPU `morphik.learn.training.OnlineData` (the C++ filter); on a GPU `DeviceData`, the same recipe made on the
device (torch filter `morphik.learn.capsules`, same verdicts), so data never binds a GPU run to the CPU.
`device` picks where teacher, student and data live ("auto": CUDA when available); bf16 autocast there.

Runs under `torchrun` (DDP, gloo on CPU, NCCL on CUDA). State: `<run_dir>/last.pt` (student, EMA, optimiser,
RNG, progress), written atomically every few minutes and on SIGINT/SIGTERM; the EMA export (`export_path`)
carries the samples seen, counting the teacher's own training samples, and `curve_path` a learning-curve PNG
written with each export. `init_from` starts a new run from a student export (weights, EMA, progress and
history carried on, fresh optimiser with its own warm-up).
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

from . import kinematics
from .flow import euler
from .model import MorphIK
from .tokens import ChainTensors, chain_tensors
from .training.config import warmup_then_decay
from .training.loop import SaveCadence, StopOnSignal, finish_run
from .training.loss import pose_losses
from .training.monitor import sample_errors
from .training.step import TrainStep
from .onestep import ONESTEP_PRESETS, OneStepConfig, OneStepIK
from ..errors import InvalidArgument

__all__ = ["DistillConfig", "DeviceData", "teacher_map", "distillation_loss", "distill", "evaluate_sampler",
           "plot_curve", "resolve_device"]

log = logging.getLogger("morphik.learn.distill")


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
    lr_decay_start: int = 0        # step where a linear decay of the LR begins (0: constant after warm-up)
    lr_decay_steps: int = 0        # ... reaching lr * lr_final this many steps later, and staying there
    lr_final: float = 0.1
    weight_decay: float = 0.01
    refine_lr_mult: float = 1.0    # the refinement stage's parameters (`refine*`) at this many times the LR
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    lambda_d: float = 1.0
    lambda_fk: float = 2.0
    lambda_wta: float = 0.0        # FK loss on the best of each target's draws only (winner takes all)
    teacher_polish: int = 0        # DLS steps (C++, on the CPU) on the teacher's endpoints before they become targets
    teacher_exact: bool = False    # with teacher_polish: the MSE only on polished endpoints in spec (1e-3 of reach,
                                   # 1 deg); the others pull the student through the FK terms alone
    self_polish: int = 0           # DLS steps (C++, CPU) on the student's own outputs: the targets of `lambda_self`
    lambda_self: float = 0.0       # weight of the MSE to those polished outputs (each draw pulled to the exact
                                   # solution of its own branch: a Gauss-Newton target, no collapse onto one branch)
    w_pos: float = 5.0
    w_ori: float = 1.0
    beta: float = 0.1              # smooth-L1 transition (reach units / quaternion units)
    bf16: bool = True
    steps: int = 1_000_000         # upper bound; runs usually stop on time or signal
    pool: int = 0                  # training robots (prefix of the train split); 0: all
    zoo_per_class: int = 0         # zoo robots per DoF class (0: the zoo's default); the held-out split is the same
    straight_share: float = 0.0    # share of training robots drawn straight (`morphik.robots.zoo`: zero configurations
                                   # near the first axis, as Jaco's); the held-out split stays the default zoo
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
    device: str = "auto"           # "auto": CUDA when available, else CPU
    data: str = "auto"             # "online" (CPU, C++ filter), "device" (torch filter on the device); "auto":
                                   # "device" on CUDA, "online" on CPU
    init_from: Optional[str] = None  # a student export the run started from (fresh optimiser)
    curve_path: Optional[str] = None  # learning-curve PNG, written with every export
    compile: bool = False          # torch.compile the student's training forward and the teacher's map

    @staticmethod
    def from_dict(d: dict) -> "DistillConfig":
        d = {k: v for k, v in d.items() if k in DistillConfig.__dataclass_fields__}
        if "dofs" in d:
            d["dofs"] = tuple(d["dofs"])
        return DistillConfig(**d)


RESAMPLE_ROUNDS = 20
"""Colliding draws are redrawn at most this many times (as `morphik.learn.training.OnlineData` does)."""


def resolve_device(device: str = "auto") -> torch.device:
    """"auto" -> CUDA when available, else CPU; anything else as `torch.device`."""
    if device in (None, "", "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


class DeviceData:
    """`OnlineData`'s recipe made on one device (a GPU): uniform q within the limits, the capsule self-collision
    filter of `morphik.learn.capsules` (the C++ rule; colliding draws redrawn up to `RESAMPLE_ROUNDS` times,
    what still collides is kept and counted), targets by torch FK. Same `batch` as `OnlineData`; the generator
    must live on `device`. Redraws are checked `candidates` at a time (same distribution, fewer kernel launches).
    """

    def __init__(self, pool, device="cpu", collision_filter: bool = True, margin: float = 0.0,
                 filter_dtype: torch.dtype = torch.float64, candidates: int = 4):
        self.pool, self.device = pool, torch.device(device)
        self.tensors = chain_tensors(pool, device=self.device, dtype=torch.float32)
        f = lambda x: torch.as_tensor(x, dtype=filter_dtype, device=self.device)  # noqa: E731
        self.w, self.p, self.M, self.radii = f(pool.w), f(pool.p), f(pool.M), f(pool.radii)
        self.lower, self.range = f(pool.lower), f(pool.upper - pool.lower)
        self.dof = torch.as_tensor(pool.dof, dtype=torch.long, device=self.device)
        self.collision_filter, self.margin, self.dtype = collision_filter, margin, filter_dtype
        self.candidates = max(1, int(candidates))
        self.kept_colliding = 0

    def __len__(self) -> int:
        return len(self.pool)

    def _uniform(self, idx: torch.Tensor, generator: Optional[torch.Generator]) -> torch.Tensor:
        u = torch.rand(len(idx), self.lower.shape[1], generator=generator, dtype=self.dtype, device=self.device)
        return self.lower[idx] + u * self.range[idx]

    def collides(self, idx: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        """(len(idx),) bool: configurations `theta` of chains `idx` in self-collision."""
        from .capsules import self_collision

        col, _ = self_collision(self.w[idx], self.p[idx], self.M[idx], self.dof[idx], theta, self.radii[idx],
                                self.margin)
        return col

    def sample_q(self, idx: torch.Tensor, generator: Optional[torch.Generator]) -> torch.Tensor:
        """Collision-free configurations `(len(idx), 9)` [rad] (filter dtype, on the device) for chains `idx`.

        Rejection sampling as `OnlineData` does (first free draw of a sequence of uniform draws, at most
        1 + `RESAMPLE_ROUNDS` draws per configuration), made in fewer, larger filter calls: each round checks
        several draws of every pending configuration at once (at least `candidates`) and keeps the first free one.
        """
        theta = self._uniform(idx, generator)
        if not self.collision_filter:
            return theta
        todo = torch.arange(len(idx), device=self.device)
        used = 1
        col = self.collides(idx, theta)
        while True:
            todo = todo[col]
            if todo.numel() == 0 or used > RESAMPLE_ROUNDS:
                break
            # at least `candidates` draws per pending row, more while few rows are pending (robots that collide
            # almost everywhere), so a round costs at most about as much as the first check
            k = min(max(self.candidates, len(idx) // todo.numel()), RESAMPLE_ROUNDS + 1 - used)
            used += k
            rows = idx[todo].repeat(k)                                      # candidate c of row r at c*len+r
            cand = self._uniform(rows, generator)
            free = ~self.collides(rows, cand).reshape(k, -1)                # (k, pending)
            first = (free.cumsum(0) == 0).sum(0).clamp(max=k - 1)           # first free candidate (last if none)
            got = free.any(0)
            pick = cand.reshape(k, -1, cand.shape[-1])[first, torch.arange(todo.numel(), device=self.device)]
            theta[todo] = pick
            col = ~got
        if todo.numel():
            self.kept_colliding += int(todo.numel())
            log.warning("%d configuration(s) of robot(s) %s still collide after %d redraws; kept", todo.numel(),
                        sorted(set(idx[todo].tolist()))[:10], RESAMPLE_ROUNDS)
        return theta

    def batch(self, n: int, generator: Optional[torch.Generator]) -> tuple[ChainTensors, torch.Tensor, torch.Tensor]:
        """(chains, targets (n,4,4), theta (n,9)) float32 on the device."""
        idx = torch.randint(len(self.pool), (n,), generator=generator, device=self.device)
        theta = self.sample_q(idx, generator).float()
        ch = self.tensors.index(idx)
        with torch.no_grad():
            targets = kinematics.fk(ch.w, ch.p, ch.M, theta)
        return ch, targets, theta


@torch.no_grad()
def teacher_map(teacher: MorphIK, chains: ChainTensors, targets: torch.Tensor, z: torch.Tensor, steps: int,
                bf16: bool = False) -> torch.Tensor:
    """The teacher's Euler ODE endpoint `(B,S,9)` in normalised joints for noise `z (B,S,9)`, clamped to [-1, 1]."""
    with torch.autocast(device_type=z.device.type, dtype=torch.bfloat16, enabled=bf16):
        cond = teacher.encode(chains, targets)
        x = euler(lambda x_t, t: teacher.velocity(cond, x_t, t), z * cond.mask[:, None, :].to(z.dtype), steps)
    return x.float().clamp(-1.0, 1.0)


EXACT_POSITION = 1e-3
"""A polished teacher endpoint is in spec within this position error [reach] ..."""
EXACT_ORIENTATION = float(np.radians(1.0))
"""... and this orientation error [rad] (`DistillConfig.teacher_exact`)."""


def polish_targets(chains: ChainTensors, targets: torch.Tensor, x: torch.Tensor, steps: int,
                   with_spec: bool = False):
    """The teacher's endpoints `x (B,S,9)` (normalised) after `steps` C++ DLS steps towards their targets: each
    draw moves to the exact solution of its own branch, so a student regressing them learns accuracy without
    the collapse onto one branch that an FK loss on every draw causes. Runs on the CPU (`_core.dls_packed`).
    `with_spec`: also the mask `(B,S)` of endpoints within `EXACT_POSITION` and `EXACT_ORIENTATION`."""
    import morphik._core as _core
    from ..robot.chain import DEFAULT_DAMPING

    B, S, n = x.shape
    dev = x.device
    rows = torch.arange(B).repeat_interleave(S)
    ch = chains.to(device="cpu", dtype=torch.float64).index(rows)
    theta = ch.to_theta(x.detach().to("cpu", torch.float64).reshape(B * S, n))
    T = targets.detach().to("cpu", torch.float64)[rows]
    q, ep, eo = _core.dls_packed(ch.w.numpy(), ch.p.numpy(), ch.M.numpy(), ch.dof.numpy(), ch.lower.numpy(),
                                 ch.upper.numpy(), theta.numpy(), T.numpy(), int(steps), DEFAULT_DAMPING, 1.0, 1.0,
                                 True)
    out = ch.to_x(torch.from_numpy(q)).reshape(B, S, n).to(device=dev, dtype=x.dtype).clamp(-1.0, 1.0)
    if not with_spec:
        return out
    spec = (ep[:, -1] < EXACT_POSITION) & (eo[:, -1] < EXACT_ORIENTATION)
    return out, torch.from_numpy(spec).reshape(B, S).to(dev)


def fk_losses(chains: ChainTensors, x: torch.Tensor, targets: torch.Tensor, beta: float
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-sample smooth-L1 position and sign-invariant quaternion losses `(B*S,)` of normalised joints `x (B,S,9)`."""
    B, S, n = x.shape
    rows = torch.arange(B, device=x.device).repeat_interleave(S)
    ch = chains.index(rows)
    T_hat = kinematics.fk(ch.w, ch.p, ch.M, ch.to_theta(x.reshape(B * S, n)))
    return pose_losses(T_hat, targets[rows], beta=beta)


def distillation_loss(student: torch.nn.Module, teacher: MorphIK, chains: ChainTensors, targets: torch.Tensor,
                      cfg: DistillConfig, generator: Optional[torch.Generator] = None, as_tensors: bool = False,
                      teacher_fn=None) -> tuple[torch.Tensor, dict]:
    """The student's objective on one batch of targets `(B,4,4)`, `cfg.draws` noise draws each.

    Returns (loss, parts): parts "loss", "mse", "pos", "ori" as floats, or as detached 0-d tensors with
    `as_tensors` (no device synchronisation). `teacher_fn` replaces `teacher_map` (a compiled copy of it)."""
    B = targets.shape[0]
    n = chains.w.shape[1]
    z = torch.randn(B, cfg.draws, n, generator=generator, device=targets.device) * chains.mask[:, None, :].float()
    x_t = (teacher_fn or teacher_map)(teacher, chains, targets, z, cfg.teacher_steps, bf16=cfg.bf16)
    exact = None
    if cfg.teacher_polish > 0 and cfg.teacher_exact:
        x_t, exact = polish_targets(chains, targets, x_t, cfg.teacher_polish, with_spec=True)
    elif cfg.teacher_polish > 0:
        x_t = polish_targets(chains, targets, x_t, cfg.teacher_polish)
    with torch.autocast(device_type=targets.device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
        x_s = student(chains, targets, z)
    x_s = x_s.float()
    mask = chains.mask[:, None, :].float()
    dof = chains.dof.float()[:, None]

    def per_draw_mse(target: torch.Tensor) -> torch.Tensor:  # (B,S): over each draw's joints
        return (((x_s - target) ** 2) * mask).sum(-1) / dof

    mse = per_draw_mse(x_t)
    if exact is not None:  # only exact solutions are regressed; the mean stays over every draw
        mse = mse * exact.to(mse.dtype)
    pos, ori = fk_losses(chains, x_s, targets, cfg.beta)
    per_sample = cfg.w_pos * pos + cfg.w_ori * ori
    fk = per_sample.mean()
    loss = cfg.lambda_d * mse.mean() + cfg.lambda_fk * fk
    extra = {}
    if cfg.lambda_self > 0 and cfg.self_polish > 0:
        x_p = polish_targets(chains, targets, x_s.detach(), cfg.self_polish)
        self_mse = per_draw_mse(x_p).mean()
        loss = loss + cfg.lambda_self * self_mse
        extra["self_mse"] = self_mse.detach()
    if cfg.lambda_wta > 0:
        # best-of-draws objective: only each target's most accurate draw is pulled onto the target, so the
        # other draws keep the teacher's branches (an FK loss on every draw collapses them onto one)
        loss = loss + cfg.lambda_wta * per_sample.view(B, cfg.draws).min(dim=1).values.mean()
    parts = {"loss": loss.detach(), "mse": mse.detach().mean(), "pos": pos.detach().mean(), "ori": ori.detach().mean(),
             **extra}
    if not as_tensors:
        parts = {k: float(v) for k, v in parts.items()}
    return loss, parts


@torch.no_grad()
def evaluate_sampler(net: torch.nn.Module, es: Any, samples: int = 16, steps: int = 1, seed: int = 0) -> dict:
    """Raw best-of-`samples` on an `EvalSet` (best by position, as the acceptance check selects): position
    [% of reach] and orientation [deg] of that sample, and the best orientation over the samples."""
    dev = next(net.parameters()).device
    g = torch.Generator(device=dev).manual_seed(seed)
    th = net.sample(es.chains.to(dev), es.targets.to(dev), n_samples=samples, steps=steps, generator=g).double().cpu()
    pos, ori = sample_errors(es.chains.to(dtype=torch.float64), th, es.targets.double())
    best = pos.argmin(1)
    ar = torch.arange(pos.shape[0])
    p, o = (pos[ar, best] * 100).numpy(), np.degrees(ori[ar, best].numpy())
    # the solver's own rule (morphik.solve.polish.Polisher.score): 1 mm of a 1 m arm weighs as much as 1 degree
    sel = (pos * 1000 + torch.rad2deg(ori)).argmin(1)
    sp, so = (pos[ar, sel] * 100).numpy(), np.degrees(ori[ar, sel].numpy())
    return {"sel_pos_mean": float(sp.mean()), "sel_ori_mean": float(so.mean()), "sel_pos_median": float(np.median(sp)),
            "sel_ori_median": float(np.median(so)),"pos_median": float(np.median(p)), "pos_mean": float(p.mean()), "ori_median": float(np.median(o)),
            "ori_mean": float(o.mean()), "ori_best_median": float(np.median(np.degrees(ori.min(1).values.numpy()))),
            "rand_pos_median": float(np.median(es.random_pos))}


def _load_teacher(path: str) -> tuple[MorphIK, dict]:
    from .checkpoint import load_checkpoint

    teacher = load_checkpoint(path)
    teacher.requires_grad_(False)
    return teacher, dict(getattr(teacher, "metadata", {}).get("progress") or {})


def _load_student_export(path: str) -> dict:
    """A `OneStepIK` export (or full state) to start a run from; raises `CheckpointError` for anything else."""
    from .checkpoint import load_state
    from ..errors import CheckpointError

    ck = load_state(path)
    if ck.get("model_config", {}).get("kind") != "onestep":
        raise CheckpointError(f"'{path}' is not a one-step student (model_config kind "
                              f"{ck.get('model_config', {}).get('kind')!r}); init_from takes a OneStepIK export")
    return ck


def plot_curve(metrics_path: str, png_path: str, title: Optional[str] = None) -> None:
    """The learning curve of a run's `metrics.jsonl` as a PNG: training loss terms and the held-out raw
    best-of-16 errors (and the random-seed baseline) against samples seen. Written atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .._files import atomic_write

    recs = []
    with open(metrics_path) as f:
        for line in f:
            try:
                recs.append(json.loads(line))
            except ValueError:
                continue  # a line cut by an interrupted write
    train = [r for r in recs if r.get("kind") == "train"]
    ev = [r for r in recs if r.get("kind") == "eval"]
    ref = [r for r in recs if r.get("kind") == "teacher_eval"]
    fig = Figure(figsize=(11, 4.2))
    FigureCanvasAgg(fig)
    a1, a2 = fig.subplots(1, 2)
    if train:
        x = [r["samples"] / 1e6 for r in train]
        for key in ("loss", "mse", "pos", "ori"):
            a1.plot(x, [r[key] for r in train], lw=1, label=key)
        a1.set_yscale("log")
        a1.legend(fontsize=8)
    a1.set_xlabel("student samples [M]")
    a1.set_title("training loss", fontsize=10)
    if ev:
        x = [r["samples"] / 1e6 for r in ev]
        a2.plot(x, [r["pos_median"] for r in ev], "o-", ms=3, color="C0", label="position median [% reach]")
        a2.plot(x, [r["rand_pos_median"] for r in ev], "--", color="C0", alpha=0.5, label="random seeds")
        if ref:
            a2.axhline(ref[-1]["pos_median"], ls=":", color="C2", label="teacher position median")
        a2.set_ylabel("position [% of reach]")
        b2 = a2.twinx()
        b2.plot(x, [r["ori_median"] for r in ev], "s-", ms=3, color="C3", label="orientation median [deg]")
        b2.set_ylabel("orientation [deg]")
        h1, l1 = a2.get_legend_handles_labels()
        h2, l2 = b2.get_legend_handles_labels()
        a2.legend(h1 + h2, l1 + l2, fontsize=8)
    a2.set_xlabel("student samples [M]")
    a2.set_title("held-out raw best-of-16 (EMA, 1 step)", fontsize=10)
    last = (train or ev or [{}])[-1]
    if title is None:
        title = os.path.basename(os.path.dirname(os.path.abspath(metrics_path)))
    if last:
        title += f": {last.get('samples', 0) / 1e6:.1f} M samples, {last.get('wall_s', 0) / 60:.1f} min"
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    atomic_write(png_path, lambda tmp: fig.savefig(tmp, dpi=90))


def learning_rate(cfg: DistillConfig, step: int, warmup_from: int = 0) -> float:
    """The LR at `step`: `training.config.warmup_then_decay` with this config's `lr`, `warmup_steps`,
    `lr_decay_start`, `lr_decay_steps` and `lr_final`."""
    return warmup_then_decay(cfg.lr, step, cfg.warmup_steps, warmup_from, cfg.lr_decay_start, cfg.lr_decay_steps,
                             cfg.lr_final)


def distill(cfg: DistillConfig, resume: bool = False, max_minutes: float = 0.0, train_pool=None, eval_pool=None,
            progress: bool = True, device: Optional[str] = None, stop_at: float = 0.0) -> dict:
    """Run (or resume) a distillation; returns {"progress", "metrics", "stop", "ema", "device", "data"}.

    `device` overrides `cfg.device`; `max_minutes` bounds the training loop's wall time, `stop_at` (a
    `time.time()` value, 0: none) the moment it stops; either way it checkpoints and exports first."""
    from .._threads import set_threads
    from .checkpoint import build_checkpoint, export_model, load_state, save_state
    from .training import EvalSet, OnlineData

    world = int(os.environ.get("WORLD_SIZE", 1))
    rank = int(os.environ.get("RANK", 0))
    dev = resolve_device(device or cfg.device)
    if dev.type == "cuda":
        if dev.index is None:
            dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        torch.cuda.set_device(dev)
        torch.backends.cuda.matmul.allow_tf32 = True
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    data_kind = cfg.data if cfg.data != "auto" else ("device" if dev.type == "cuda" else "online")
    if data_kind not in ("online", "device"):
        raise InvalidArgument(f"data must be 'auto', 'online' or 'device', got {cfg.data!r}")
    if data_kind == "online" and dev.type != "cpu":
        raise InvalidArgument("data='online' draws on the CPU; on a GPU use data='device' (or 'auto')")
    if cfg.threads > 0:
        set_threads(cfg.threads, core=False)
    zoo_kw = {"per_class": cfg.zoo_per_class} if cfg.zoo_per_class > 0 else {}
    if train_pool is None:
        from ..robots.zoo import load_zoo
        train_pool = lambda: load_zoo(split="train", dofs=cfg.dofs, straight_share=cfg.straight_share,  # noqa: E731
                                      progress=progress, **zoo_kw)
    if eval_pool is None:
        from ..robots.zoo import load_zoo
        eval_pool = lambda: load_zoo(split="heldout", dofs=cfg.dofs, **zoo_kw)  # noqa: E731

    state = load_state(os.path.join(cfg.run_dir, "last.pt")) if resume else None
    init = _load_student_export(cfg.init_from) if (state is None and cfg.init_from) else None
    if init is not None:
        cfg.model = {k: v for k, v in init["model_config"].items() if k in OneStepConfig.__dataclass_fields__}
    teacher, teacher_prog = _load_teacher(cfg.teacher)
    mcfg = OneStepConfig(**{**ONESTEP_PRESETS[cfg.preset], **cfg.model})
    torch.manual_seed(cfg.seed)
    model = OneStepIK(mcfg)
    prog = {"step": 0, "samples": 0, "wall_s": 0.0,
            "teacher_samples": int(teacher_prog.get("samples", 0)), "teacher_step": int(teacher_prog.get("step", 0))}
    history: list = []
    if init is not None:
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in init["ema"].items()})
        prog.update({k: v for k, v in (init.get("progress") or {}).items() if k in prog})
        prog["warmup_from"] = prog["step"]
        history = list(init.get("metrics") or [])
        log.info("starting from %s (step %d, %d samples), fresh optimiser", cfg.init_from, prog["step"],
                 prog["samples"])
    elif state is None:
        model.init_from_teacher(teacher)
    ema = OneStepIK(mcfg)
    ema.load_state_dict(model.state_dict())
    ema.requires_grad_(False)
    if state is not None:
        model.load_state_dict(state["model"])
        ema.load_state_dict(state["ema"])
    teacher.to(dev)
    model.to(dev)
    ema.to(dev)
    # training's step: the objective is the distillation loss (teacher_fn and net are set below, before any step)
    stepper = TrainStep(model, grad_clip=cfg.grad_clip, ema_decay=cfg.ema_decay, ema=ema,
                        optimizer=dict(lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.9, 0.99),
                                       lr_mults={"refine": cfg.refine_lr_mult},
                                       **({"fused": True} if dev.type == "cuda" else {})),  # one kernel on a GPU
                        objective=lambda net_, ch, targets, _theta, g: distillation_loss(
                            net_, teacher, ch, targets, cfg, g, as_tensors=True, teacher_fn=teacher_fn))
    opt = stepper.opt
    gen = torch.Generator(device=dev).manual_seed(cfg.seed * 1000 + rank)
    if state is not None:
        opt.load_state_dict(state["optimizer"])
        prog.update(state["progress"])
        saved = state["rng"]["data"]
        try:
            if len(saved) != world or state["rng"].get("device", "cpu") != dev.type:
                raise InvalidArgument("saved for another world size or device")
            gen.set_state(saved[rank])
        except (ValueError, RuntimeError):
            gen.manual_seed(cfg.seed * 1000 + rank + 7919 * prog["step"])
        history = state.get("metrics", [])
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda" else None)
    teacher_fn = None
    if cfg.compile:   # fewer, fused kernels; the first steps pay the compilation (a minute or two)
        net = torch.compile(net)
        teacher_fn = torch.compile(teacher_map)
    stepper.net = net

    full = train_pool()
    pool = full if cfg.pool <= 0 else full.subset(slice(0, min(cfg.pool, len(full))))
    if data_kind == "device":
        data = DeviceData(pool, dev, collision_filter=cfg.collision_filter)
    else:
        data = OnlineData(pool, collision_filter=cfg.collision_filter)
    is_main = rank == 0
    eval_set = EvalSet.build(eval_pool(), cfg.eval_robots, cfg.eval_targets, collision_filter=cfg.collision_filter) \
        if is_main else None
    if is_main:
        os.makedirs(cfg.run_dir, exist_ok=True)
    metrics_path = os.path.join(cfg.run_dir, "metrics.jsonl")
    log.info("distilling on %s (data: %s, bf16: %s), %d robots, %d targets x %d draws per step", dev, data_kind,
             cfg.bf16, len(pool), cfg.targets_per_step, cfg.draws)

    def log_json(rec: dict) -> None:
        if is_main:
            with open(metrics_path, "a") as f:
                f.write(json.dumps(rec) + "\n")

    if is_main and init is not None and not os.path.exists(metrics_path):
        for rec in history:  # the starting export's held-out curve, so this run's curve continues it
            log_json(rec)

    def full_state() -> dict:
        gens = [gen.get_state()]
        if world > 1:
            gens = [None] * world
            torch.distributed.all_gather_object(gens, gen.get_state())
        return build_checkpoint(asdict(mcfg), ema.state_dict(), train_config=asdict(cfg), progress=prog,
                                metrics=history, model=model.state_dict(), optimizer=opt.state_dict(),
                                rng={"data": gens, "torch": torch.get_rng_state(), "device": dev.type})

    def save(export: bool) -> None:
        st = full_state()
        if is_main:
            save_state(st, os.path.join(cfg.run_dir, "last.pt"))
            if export and cfg.export_path:
                export_model(st, cfg.export_path)
            if export and cfg.curve_path:
                try:
                    plot_curve(metrics_path, cfg.curve_path)
                except Exception as e:  # noqa: BLE001  (a missing plot must not stop a run)
                    log.warning("learning curve not written: %s", e)

    def do_eval() -> dict:
        res = evaluate_sampler(ema, eval_set)
        rec = {"kind": "eval", "step": prog["step"], "samples": prog["samples"], "wall_s": round(prog["wall_s"], 1),
               **res}
        history.append(rec)
        log_json(rec)
        log.info("eval step %d: held-out pos %.2f%% (random %.2f%%) ori %.1f deg, best ori %.1f deg; solver's "
                 "rule: mean pos %.2f%% ori %.1f deg", prog["step"], res["pos_median"], res["rand_pos_median"],
                 res["ori_median"], res["ori_best_median"], res["sel_pos_mean"], res["sel_ori_mean"])
        return rec

    if is_main and state is None:
        ref = evaluate_sampler(teacher, eval_set, steps=cfg.teacher_steps)
        log_json({"kind": "teacher_eval", **ref})
        log.info("teacher (%d steps): held-out pos %.2f%% ori %.1f deg", cfg.teacher_steps, ref["pos_median"],
                 ref["ori_median"])
        do_eval()

    stopper = StopOnSignal()
    old = {s: signal.signal(s, stopper) for s in (signal.SIGINT, signal.SIGTERM)}
    t0, wall0 = time.time(), prog["wall_s"]
    cadence = SaveCadence(prog["wall_s"], cfg.ckpt_every_minutes, cfg.export_every_minutes)
    per_step = cfg.targets_per_step * cfg.draws * world
    warmup_from = int(prog.get("warmup_from", 0))
    bar = None
    if is_main and progress:
        from tqdm import tqdm
        bar = tqdm(desc="distill", unit="step", initial=prog["step"], dynamic_ncols=True, mininterval=5.0)
    rate_t, rate_s = time.time(), prog["samples"]
    stop_reason = "steps"
    model.train()
    while prog["step"] < cfg.steps:
        step = prog["step"]
        lr = learning_rate(cfg, step, warmup_from)
        stepper.set_lr(lr)
        parts = stepper(data.batch(cfg.targets_per_step, gen), gen, step, as_tensors=True)
        gn = parts.pop("grad_norm")
        prog["step"] += 1
        prog["samples"] += per_step
        prog["wall_s"] = wall0 + time.time() - t0
        if bar is not None:
            bar.update(1)
        if prog["step"] % cfg.log_every:
            continue
        parts = {k: float(v) for k, v in parts.items()}
        now = time.time()
        prog["wall_s"] = wall0 + now - t0
        sps = (prog["samples"] - rate_s) / max(1e-9, now - rate_t)
        rate_t, rate_s = now, prog["samples"]
        log_json({"kind": "train", "step": prog["step"], "samples": prog["samples"], "wall_s": round(prog["wall_s"], 1),
                  "lr": lr, "grad_norm": float(gn), "samples_per_s": round(sps, 1),
                  **{k: round(v, 5) for k, v in parts.items()}})
        if bar is not None:
            bar.set_postfix(loss=f"{parts['loss']:.4f}", sps=f"{sps:.0f}", refresh=False)
        w = prog["wall_s"]
        out_of_time = (max_minutes > 0 and (now - t0) / 60 >= max_minutes) or (stop_at > 0 and now >= stop_at)
        flags = torch.tensor([float(stopper.flag or out_of_time),
                              *(float(due) for due in cadence.due(w))])
        if world > 1:
            flags = flags.to(dev)
            torch.distributed.all_reduce(flags, op=torch.distributed.ReduceOp.MAX)
        stop, want_ckpt, want_export = (bool(f) for f in flags.tolist())
        if is_main and prog["step"] % cfg.eval_every_steps == 0:
            do_eval()
        cadence.save_if_due(save, w, want_ckpt, want_export, stop)
        if stop:
            stop_reason = "signal" if stopper.flag else "time"
            break
    finish_run(bar, stop_reason, save, old)
    return {"progress": dict(prog), "metrics": history[-1] if history else {}, "stop": stop_reason, "ema": ema,
            "device": str(dev), "data": data_kind}


RUN_FIELDS = ("run_dir", "export_path", "ckpt_every_minutes", "export_every_minutes", "device", "data", "threads",
              "curve_path", "init_from", "steps", "compile")
"""DistillConfig fields that say where and how a run runs rather than what it learns (`--init-from` resets them)."""
