"""Fine-tuning a network to one robot, and the per-robot cache of adapted weights.

Fine-tuning continues training on one canonical chain alone with the training objective and the shared
training step (`morphik.learn.training.TrainStep`: online collision-free samples, flow matching + FK loss, AdamW,
EMA), with its own measured optimiser settings (`FINETUNE_OPTIMIZER`). It takes a network and a packed chain
and returns a new network; the solver installs it (`Solver.finetune`, `Solver(..., adapt=True)`).

Adapted weights are cached in `morphik._files.cache_dir("finetuned")` by the chain's canonical fingerprint
and a tag of the base weights, so the same robot hits the cache whatever its URDF frames, base placement or
joint conventions, and a new base model never reuses stale weights.
"""
from __future__ import annotations

import copy
import hashlib
import logging
import os
import signal
import time
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Optional, Union

import torch

from .._files import atomic_torch_save, cache_dir
from .checkpoint import build_checkpoint
from ..errors import CheckpointError, InvalidArgument
from .training import LossConfig, OnlineData, TrainStep, ema_copy

if TYPE_CHECKING:  # pragma: no cover
    from ..robot.chain import PackedChains
    from .training.anchored import AnchorConfig

AnchorWeights = Union[None, "AnchorConfig", Mapping[str, float]]
"""What `anchor=` takes: None (the defaults), an `AnchorConfig`, or a mapping of its fields."""

__all__ = ["ADAPT_STEPS", "ADAPT_BATCH_SIZE", "ADAPT_LR", "FINETUNE_OPTIMIZER", "FineTuner", "finetune_network",
           "anchor_config", "AnchorWeights",
           "adapted_network", "save_finetuned", "cache_path", "base_tag", "adapt_steps", "adapt_batch_size", "ADAPT_STEPS_ONE_STEP",
           "ADAPT_BATCH_SIZE_ONE_STEP"]

log = logging.getLogger("morphik.learn.finetune")

ADAPT_STEPS = 1000
"""The fine-tuning budget of `Solver.finetune()` and `Solver(..., adapt=True)` for a flow network."""
ADAPT_STEPS_ONE_STEP = 600
"""The same budget for a one-step network, at `ADAPT_BATCH_SIZE_ONE_STEP` targets per step: the anchored FK
objective converges in far fewer steps than flow matching (dev arms KUKA KR6 / Trossen vx300s: raw error
15.7% -> 4.9% and 11.8% -> 3.6% of reach in 200 steps, 10 s each on 2 cores; models/morphik-cpu-fast.md), so
600 steps stay well inside the 60 s target."""
ADAPT_BATCH_SIZE_ONE_STEP = 128


def adapt_batch_size(net: torch.nn.Module) -> int:
    """Targets per fine-tuning step for `net`."""
    from .onestep import OneStepIK

    return ADAPT_BATCH_SIZE_ONE_STEP if isinstance(net, OneStepIK) else ADAPT_BATCH_SIZE


def adapt_steps(net: torch.nn.Module) -> int:
    """The default fine-tuning budget for `net` (read at call time, so tests can patch the constants)."""
    from .onestep import OneStepIK

    return ADAPT_STEPS_ONE_STEP if isinstance(net, OneStepIK) else ADAPT_STEPS


ADAPT_BATCH_SIZE = 256
"""Targets per fine-tuning step."""
ADAPT_LR = 3e-4
"""Fine-tuning learning rate (constant)."""
FINETUNE_OPTIMIZER = {"lr": ADAPT_LR, "weight_decay": 0.0, "betas": (0.9, 0.999)}
"""AdamW settings of fine-tuning (measured for Table IV: no weight decay, PyTorch's default betas)."""
FINETUNE_DRAWS = 4
"""(noise, t) pairs per fine-tuning target."""
FINETUNE_EMA_DECAY = 0.995
"""EMA decay of fine-tuning (short runs need a short average)."""
FINETUNE_FORMAT = 1


def base_tag(net: torch.nn.Module) -> str:
    """A short hash of all the weights of `net`, so a new base model never reuses stale adapted weights."""
    h = hashlib.sha1()
    for k, v in sorted(net.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().float().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:10]


def cache_path(fingerprint: str, net: torch.nn.Module) -> Path:
    """The cache file of the robot with canonical `fingerprint` adapted from the base network `net`."""
    return cache_dir("finetuned") / f"{fingerprint}-{base_tag(net)}.pt"


def save_finetuned(net: torch.nn.Module, path: Union[str, os.PathLike], info: Optional[dict] = None) -> None:
    """Write fine-tuned weights (float32, so a reload is bit-identical) as a checkpoint `load_checkpoint` reads."""
    weights = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    atomic_torch_save(build_checkpoint(net.config_dict(), weights, train_config={"finetuned": True},
                                       progress=dict(info or {}), finetune_format=FINETUNE_FORMAT), path)


def anchor_config(anchor: AnchorWeights = None) -> AnchorConfig:
    """The anchored objective's weights: `AnchorConfig()` for None, a given `AnchorConfig`, or one made of a
    mapping of its fields (e.g. `{"w_ori": 2.0}`: results/orientation.md, section 13, measures that trade)."""
    from dataclasses import fields

    from .training.anchored import AnchorConfig

    if anchor is None:
        return AnchorConfig()
    if isinstance(anchor, AnchorConfig):
        return anchor
    if not isinstance(anchor, Mapping):
        raise InvalidArgument(f"anchor must be an AnchorConfig or a mapping of its fields, got {type(anchor).__name__}")
    known = {f.name for f in fields(AnchorConfig)}
    unknown = sorted(set(anchor) - known)
    if unknown:
        raise InvalidArgument(f"unknown anchor weight(s) {unknown}; AnchorConfig has {sorted(known)}")
    return AnchorConfig(**{k: float(v) for k, v in anchor.items()})


def one_step_objective(net: torch.nn.Module, draws: int, anchor: AnchorWeights = None):
    """For a one-step network, the anchored FK objective (`training.anchored`: a frozen copy of `net` keeps the
    draws in their solution branches) with `anchor_config(anchor)`'s weights; None (the flow-matching
    objective) for a flow network, which takes no anchor."""
    from .onestep import OneStepIK
    from .training.anchored import anchored_fk_loss

    if not isinstance(net, OneStepIK):
        if anchor is not None:
            raise InvalidArgument("anchor weights apply to a one-step network; a flow network fine-tunes on its "
                                  "training loss (pass loss=LossConfig(...))")
        return None
    cfg = anchor_config(anchor)
    frozen = copy.deepcopy(net).float().eval().requires_grad_(False)

    def objective(model, chains, targets, theta, generator):
        return anchored_fk_loss(model, frozen, chains, targets, cfg, draws=draws, generator=generator)

    return objective


class _DeferredInterrupt:
    """While installed, SIGINT sets `flag` (and puts the previous handler back, so a second one acts at once);
    outside the main thread, where no handler can be installed, nothing is deferred."""

    def __init__(self):
        self.flag, self._installed, self._old = False, False, None
        try:
            self._old = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        except ValueError:  # not the main thread
            pass

    def _handle(self, signum, frame) -> None:
        self.flag = True
        self.restore()

    def restore(self) -> None:
        """Put the previous SIGINT handler back (once; one not set from Python becomes the default)."""
        if self._installed:
            self._installed = False
            signal.signal(signal.SIGINT, signal.SIG_DFL if self._old is None else self._old)


class FineTuner:
    """Fine-tuning state for one robot: a trainable copy of `net`, its EMA, AdamW and the data stream.

    `run(steps)` can be called repeatedly; the optimiser and EMA carry over (used for learning curves). The
    result is `ema` (eval mode, float32, on `net`'s device).

    Args:
        net: the base network (not modified). packed: the robot's canonical chain, packed (`Solver.packed`).
        batch_size, lr, draws, ema_decay, seed, loss: the recipe (defaults: the adapt budget's).
        anchor: a one-step network's objective weights (`anchor_config`; None: `AnchorConfig()`).
        name: shown on the progress bar.
    """

    def __init__(self, net: torch.nn.Module, packed: "PackedChains", batch_size: int = ADAPT_BATCH_SIZE,
                 lr: float = ADAPT_LR, draws: int = FINETUNE_DRAWS, ema_decay: float = FINETUNE_EMA_DECAY,
                 seed: int = 0, loss: Optional[LossConfig] = None, name: str = "robot", anchor: AnchorWeights = None):
        if batch_size < 1:
            raise InvalidArgument(f"batch_size must be >= 1, got {batch_size}")
        device = next(net.parameters()).device
        model = copy.deepcopy(net).float().train().requires_grad_(True)  # `net` may be a frozen EMA
        self.step = TrainStep(model, loss=loss, draws=draws, grad_clip=1.0, ema_decay=ema_decay,
                              optimizer={**FINETUNE_OPTIMIZER, "lr": lr}, ema=ema_copy(model),
                              objective=one_step_objective(net, draws, anchor))
        self.data = OnlineData(packed, device=device)
        self.gen = torch.Generator()
        self.gen.manual_seed(seed)
        self.batch_size = batch_size
        self.steps_done, self.seconds, self.last_loss = 0, 0.0, float("nan")
        self.name = name

    @property
    def model(self) -> torch.nn.Module:
        """The network being trained."""
        return self.step.model

    @property
    def ema(self) -> torch.nn.Module:
        """The EMA of the trained weights: the fine-tuned network."""
        return self.step.ema

    def run(self, steps: int, progress: bool = True) -> None:
        """`steps` more optimiser steps; Ctrl-C stops early and keeps the EMA of the last finished step.

        In the main thread Ctrl-C (SIGINT) is deferred to the end of the step in flight, so it never lands
        inside the EMA update (a half-updated EMA is no step's weights); a second Ctrl-C interrupts at once."""
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=steps, desc=f"fine-tune {self.name}", unit="step", leave=False)
        t0 = time.perf_counter()
        interrupted = _DeferredInterrupt()
        try:
            for _ in range(steps):
                k = self.steps_done
                parts = self.step(self.data.batch(self.batch_size, self.gen), self.gen, k)
                self.steps_done, self.last_loss = k + 1, parts["loss"]
                if bar is not None:
                    bar.update(1)
                    if k % 20 == 0:
                        bar.set_postfix(loss=f"{self.last_loss:.4f}")
                if interrupted.flag:
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            log.warning("fine-tuning interrupted after %d steps; keeping the EMA of the last one", self.steps_done)
        finally:
            interrupted.restore()
            self.seconds += time.perf_counter() - t0
            if bar is not None:
                bar.close()

    def summary(self) -> dict:
        """Steps done, seconds spent, the last step's loss."""
        return {"finetune_steps": self.steps_done, "seconds": self.seconds, "final_loss": self.last_loss}


def finetune_network(net: torch.nn.Module, packed: "PackedChains", steps: Optional[int] = None,
                     batch_size: Optional[int] = None, lr: float = ADAPT_LR, draws: int = FINETUNE_DRAWS,
                     ema_decay: float = FINETUNE_EMA_DECAY, seed: int = 0, loss: Optional[LossConfig] = None,
                     progress: bool = True, name: str = "robot",
                     anchor: AnchorWeights = None) -> tuple[torch.nn.Module, dict]:
    """Fine-tune a copy of `net` on the one chain in `packed` for `steps` steps (None: `ADAPT_STEPS`).

    `net` is left unchanged. Interrupting (Ctrl-C) keeps the EMA weights of the last finished step. `anchor`: a
    one-step network's objective weights (`anchor_config`: an `AnchorConfig` or a mapping of its fields).

    Returns:
        (the fine-tuned network, eval mode, on `net`'s device; summary: finetune_steps, seconds, final_loss).
    """
    steps = adapt_steps(net) if steps is None else int(steps)
    if steps < 0:
        raise InvalidArgument(f"steps must be >= 0, got {steps}")
    if len(packed) != 1:
        raise InvalidArgument(f"fine-tuning takes one packed chain, got {len(packed)}")
    batch_size = adapt_batch_size(net) if batch_size is None else int(batch_size)
    tuner = FineTuner(net, packed, batch_size=batch_size, lr=lr, draws=draws, ema_decay=ema_decay, seed=seed,
                      loss=loss, name=name, anchor=anchor)
    tuner.run(steps, progress=progress)
    return tuner.ema, tuner.summary()


def adapted_network(net: torch.nn.Module, packed: "PackedChains", fingerprint: str, steps: Optional[int] = None,
                    progress: bool = True) -> tuple[torch.nn.Module, bool]:
    """This robot's adapted weights: from the cache when there, else `finetune_network` for `steps` steps
    (None: `ADAPT_STEPS`) and cached.

    Args:
        net: the base network. packed: the robot's canonical chain, packed.
        fingerprint: the canonical fingerprint (`CanonicalChain.fingerprint()`), the cache key with the base tag.

    Returns:
        (the adapted network on `net`'s device, whether it came from the cache).
    """
    from .checkpoint import load_checkpoint

    path = cache_path(fingerprint, net)
    device = next(net.parameters()).device
    if path.exists():
        try:
            return load_checkpoint(path, device=device), True
        except CheckpointError as e:  # a damaged cache entry: fine-tune again and overwrite it
            log.warning("ignoring the cached adapted weights: %s", e)
    adapted, summary = finetune_network(net, packed, steps=steps, progress=progress)
    save_finetuned(adapted, path, {**summary, "fingerprint": fingerprint})
    return adapted, False
