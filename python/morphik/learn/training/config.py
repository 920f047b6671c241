"""What a training run is set up with: the loss weights, the run's recipe, and its learning-rate schedule.

`TrainConfig` is stored in every checkpoint (`train_config`), so `--resume` continues with the same recipe.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

__all__ = ["LossConfig", "TrainConfig", "learning_rate", "warmup_then_decay"]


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
        """The config stored in a checkpoint (unknown keys are ignored, missing ones take the defaults)."""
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


def warmup_then_decay(lr: float, step: int, warmup_steps: int, warmup_from: int = 0, decay_start: int = 0,
                      decay_steps: int = 0, final: float = 1.0) -> float:
    """A linear warm-up over `warmup_steps` from `warmup_from` (a run's first step), then `lr`, or, from
    `decay_start` on (when both it and `decay_steps` are > 0), falling linearly to `lr * final` over
    `decay_steps` and staying there: distillation's schedule (`DistillConfig`)."""
    value = lr * min(1.0, (step - warmup_from + 1) / warmup_steps)
    if decay_start > 0 and decay_steps > 0 and step >= decay_start:
        value *= 1.0 - (1.0 - final) * min(1.0, (step - decay_start) / decay_steps)
    return value
