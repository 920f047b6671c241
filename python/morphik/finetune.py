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

__all__ = ["finetune_solver", "adapt_solver", "save_finetuned", "cache_path", "ADAPT_STEPS"]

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


def finetune_solver(solver: "Solver", steps: int = 1000, batch_size: int = 256, lr: float = 3e-4, draws: int = 4,
                    ema_decay: float = 0.995, progress: bool = True, save: Optional[Union[str, os.PathLike]] = None,
                    seed: int = 0, loss: Optional[LossConfig] = None) -> dict:
    """Train the solver's model on its own robot for `steps` steps and install the EMA weights in place.

    Interrupting (Ctrl-C) keeps the EMA weights of the last finished step. Returns a summary dict
    (steps done, seconds, final loss). With `save`, writes a checkpoint `Solver(..., checkpoint=save)` loads.
    """
    if steps < 0:
        raise ValueError("steps must be >= 0")
    base = solver.net
    device = next(base.parameters()).device
    model = copy.deepcopy(base).float().train()
    ema = copy.deepcopy(base).float().eval()
    for p in ema.parameters():
        p.requires_grad_(False)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=0.0)
    data = OnlineData(solver._packed, device=device)
    gen = torch.Generator()
    gen.manual_seed(seed)
    loss_cfg = loss or LossConfig()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=steps, desc=f"fine-tune {solver.chain.name}", unit="step", leave=False)
    t0, done, last = time.perf_counter(), 0, float("nan")
    try:
        for step in range(steps):
            ch, targets, theta = data.batch(batch_size, gen)
            value, parts = flow_matching_loss(model, ch, targets, theta, loss_cfg, draws=draws, generator=gen)
            opt.zero_grad(set_to_none=True)
            value.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            # EMA with a warm-up (short runs would otherwise barely move the averaged weights)
            update_ema(ema, model, min(ema_decay, (1 + step) / (10 + step)))
            done, last = step + 1, parts["loss"]
            if bar is not None:
                bar.update(1)
                if step % 20 == 0:
                    bar.set_postfix(loss=f"{last:.4f}")
    except KeyboardInterrupt:
        pass  # keep the EMA of the last finished step
    finally:
        if bar is not None:
            bar.close()
    solver.net = ema
    info = {"finetune_steps": done, "seconds": time.perf_counter() - t0, "final_loss": last,
            "fingerprint": solver.canonical.fingerprint()}
    if save is not None:
        save_finetuned(ema, save, info)
    return info


def adapt_solver(solver: "Solver", steps: int = ADAPT_STEPS, progress: bool = True) -> bool:
    """Load this robot's adapted weights from the cache, or fine-tune `steps` steps and cache them.

    Returns True on a cache hit."""
    from .checkpoint import load_checkpoint

    path = cache_path(solver)
    if path.exists():
        solver.net = load_checkpoint(path, device=next(solver.net.parameters()).device)
        return True
    finetune_solver(solver, steps=steps, progress=progress, save=path)
    return False
