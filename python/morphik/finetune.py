"""Fine-tuning the pretrained model to one robot, and the per-robot cache of adapted weights.

Fine-tuning continues training on the solver's canonical chain alone with the training loss (online
collision-free samples, flow matching + FK loss, AdamW, EMA). Adapted weights are cached under the user's
cache directory by the chain's canonical fingerprint and a tag of the base weights, so the same robot hits
the cache whatever its URDF frames, base placement or joint conventions.
"""
from __future__ import annotations

import copy
import hashlib
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Optional, Union

import torch

from .training import LossConfig, OnlineData, flow_matching_loss, update_ema

if TYPE_CHECKING:  # pragma: no cover
    from .model import MorphIK
    from .solver import Solver

__all__ = ["FineTuner", "finetune_solver", "adapt_solver", "save_finetuned", "cache_path", "ADAPT_STEPS"]

ADAPT_STEPS = 1000
"""Fine-tuning budget of `Solver(..., adapt=True)` on a robot not in the cache (about a minute on 2 cores)."""
FINETUNE_FORMAT = 1


def cache_dir() -> Path:
    """Where adapted weights live: `$MORPHIK_CACHE_DIR`, else the user's cache dir (platformdirs)."""
    env = os.environ.get("MORPHIK_CACHE_DIR")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("morphik"))


def base_tag(net: "MorphIK") -> str:
    """A short hash of the base weights, so a new pretrained model never reuses stale adapted weights."""
    h = hashlib.sha1()
    for k, v in sorted(net.state_dict().items())[:8]:
        h.update(k.encode())
        h.update(v.detach().float().cpu().numpy().tobytes())
    return h.hexdigest()[:10]


def cache_path(solver: "Solver", net: Optional["MorphIK"] = None) -> Path:
    """The cache file for this solver's robot and base model."""
    tag = base_tag(net if net is not None else solver.net)
    return cache_dir() / "finetuned" / f"{solver.canonical.fingerprint()}-{tag}.pt"


def save_finetuned(net: "MorphIK", path: Union[str, os.PathLike], info: Optional[dict] = None) -> None:
    """Write fine-tuned weights (float32, so a reload is bit-identical) in the checkpoint format."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = {"format_version": 1, "finetune_format": FINETUNE_FORMAT, "model_config": net.config_dict(),
           "ema": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
           "progress": dict(info or {}), "metrics": [], "train_config": {"finetuned": True}}
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(out, tmp)
    os.replace(tmp, path)


class FineTuner:
    """Training state for one robot: a trainable copy of the model, its EMA, AdamW and the data stream.

    `run(steps)` can be called repeatedly; the optimiser and EMA carry over (used for learning curves)."""

    def __init__(self, solver: "Solver", net: Optional["MorphIK"] = None, batch_size: int = 256, lr: float = 3e-4,
                 draws: int = 4, ema_decay: float = 0.995, seed: int = 0, loss: Optional[LossConfig] = None):
        base = net if net is not None else solver.net
        device = next(base.parameters()).device
        self.model = copy.deepcopy(base).float().train()
        self.ema = copy.deepcopy(base).float().eval()
        for p in self.ema.parameters():
            p.requires_grad_(False)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=lr, weight_decay=0.0)
        self.data = OnlineData(solver._packed, device=device)
        self.gen = torch.Generator()
        self.gen.manual_seed(seed)
        self.loss_cfg = loss or LossConfig()
        self.batch_size, self.draws, self.ema_decay = batch_size, draws, ema_decay
        self.steps_done, self.seconds, self.last_loss = 0, 0.0, float("nan")
        self.name = solver.chain.name

    def run(self, steps: int, progress: bool = True) -> None:
        """`steps` more optimiser steps; Ctrl-C stops early and keeps the EMA of the last finished step."""
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=steps, desc=f"fine-tune {self.name}", unit="step", leave=False)
        t0 = time.perf_counter()
        try:
            for _ in range(steps):
                ch, targets, theta = self.data.batch(self.batch_size, self.gen)
                value, parts = flow_matching_loss(self.model, ch, targets, theta, self.loss_cfg, draws=self.draws,
                                                  generator=self.gen)
                self.opt.zero_grad(set_to_none=True)
                value.backward()
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), 1.0)
                self.opt.step()
                k = self.steps_done
                # EMA with a warm-up (short runs would otherwise barely move the averaged weights)
                update_ema(self.ema, self.model, min(self.ema_decay, (1 + k) / (10 + k)))
                self.steps_done, self.last_loss = k + 1, parts["loss"]
                if bar is not None:
                    bar.update(1)
                    if k % 20 == 0:
                        bar.set_postfix(loss=f"{self.last_loss:.4f}")
        except KeyboardInterrupt:
            pass  # keep the EMA of the last finished step
        finally:
            self.seconds += time.perf_counter() - t0
            if bar is not None:
                bar.close()


def finetune_solver(solver: "Solver", steps: int = 1000, batch_size: int = 256, lr: float = 3e-4, draws: int = 4,
                    ema_decay: float = 0.995, progress: bool = True, save: Optional[Union[str, os.PathLike]] = None,
                    seed: int = 0, loss: Optional[LossConfig] = None) -> dict:
    """Train the solver's model on its own robot for `steps` steps and install the EMA weights in place.

    Interrupting (Ctrl-C) keeps the EMA weights of the last finished step. Returns a summary dict
    (steps done, seconds, final loss). With `save`, writes a checkpoint `Solver(..., checkpoint=save)` loads.
    """
    if steps < 0:
        raise ValueError("steps must be >= 0")
    tuner = FineTuner(solver, batch_size=batch_size, lr=lr, draws=draws, ema_decay=ema_decay, seed=seed, loss=loss)
    tuner.run(steps, progress=progress)
    solver.net = tuner.ema
    info = {"finetune_steps": tuner.steps_done, "seconds": tuner.seconds, "final_loss": tuner.last_loss,
            "fingerprint": solver.canonical.fingerprint()}
    if save is not None:
        save_finetuned(tuner.ema, save, info)
    return info


def adapt_solver(solver: "Solver", steps: Optional[int] = None, progress: bool = True) -> bool:
    """Load this robot's adapted weights from the cache, or fine-tune `steps` (default `ADAPT_STEPS`) steps
    and cache them. Returns True on a cache hit."""
    from .checkpoint import load_checkpoint

    steps = ADAPT_STEPS if steps is None else steps
    path = cache_path(solver)
    if path.exists():
        solver.net = load_checkpoint(path, device=next(solver.net.parameters()).device)
        return True
    finetune_solver(solver, steps=steps, progress=progress, save=path)
    return False
