"""Checkpoints: the full resume state (`runs/<name>/last.pt`) and the small shipped export (`models/<name>.pt`).

Every checkpoint is a dict made by `build_checkpoint` and carries `format_version` (`FORMAT_VERSION`) and the
model config, so `MorphIK(ModelConfig(**ckpt["model_config"]))` rebuilds the network. Keys:

- always: `format_version`, `model_config`, `train_config`, `ema` (the weights to use), `progress` (step,
  samples seen, wall time, curriculum stage), `metrics` (the evaluation history);
- a resume state also: `model` (the raw weights), `optimizer`, `rng`;
- fine-tuned weights also: `finetune_format`.

Writes are atomic (`morphik._files.atomic_torch_save`). The export holds the EMA weights in half precision,
the configs, the training progress and the evaluation history (a few MB).
"""
from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any, Optional, Union

import torch

from .._files import PACKAGE_DIR, atomic_torch_save
from ..errors import CheckpointError
from .model import ModelConfig, MorphIK

__all__ = ["FORMAT_VERSION", "build_checkpoint", "save_state", "load_state", "export_model", "load_checkpoint",
           "load_model", "DEFAULT_MODEL", "default_checkpoint_path"]

FORMAT_VERSION = 1
"""Version of the checkpoint dict's layout; `load_state` refuses others."""
DEFAULT_MODEL = "morphik-cpu-fast"
"""File stem of the shipped checkpoint (`models/<DEFAULT_MODEL>.pt`): the one-step student. Its teacher, the flow
model `models/morphik-cpu-xs.pt`, ships beside it (distillation and the flow baselines load it by path)."""


def build_checkpoint(model_config: dict, ema: dict, *, train_config: Optional[dict] = None,
                     progress: Optional[dict] = None, metrics: Optional[list] = None, model: Optional[dict] = None,
                     optimizer: Optional[dict] = None, rng: Optional[dict] = None, **extra: Any) -> dict:
    """The checkpoint dict, the one place its layout is written down.

    Args:
        model_config: `asdict(ModelConfig)`. ema: the state dict of the weights to use.
        train_config: the recipe (`asdict(TrainConfig)`, or a note such as `{"finetuned": True}`).
        progress: step, samples, wall_s, curriculum stage. metrics: the evaluation history.
        model, optimizer, rng: the raw weights, optimiser state and RNG states of a resume state.
        extra: further top-level keys (e.g. `finetune_format`).
    """
    ck = {"format_version": FORMAT_VERSION, "model_config": dict(model_config), "train_config": dict(train_config or {}),
          "ema": ema, "progress": dict(progress or {}), "metrics": list(metrics or [])}
    for key, value in (("model", model), ("optimizer", optimizer), ("rng", rng)):
        if value is not None:
            ck[key] = value
    ck.update(extra)
    return ck


def save_state(state: dict, path: Union[str, os.PathLike]) -> None:
    """Write a full training state (model, EMA, optimiser, progress, RNG, metrics, configs) atomically."""
    atomic_torch_save(state, path)


def load_state(path: Union[str, os.PathLike]) -> dict:
    """Read a full training state written by `save_state`."""
    if not os.path.exists(path):
        raise CheckpointError(f"no training state at '{path}'")
    st = torch.load(path, map_location="cpu", weights_only=False)
    if st.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"'{path}': format_version {st.get('format_version')}, expected {FORMAT_VERSION}")
    return st


def export_model(state: dict, path: Union[str, os.PathLike]) -> None:
    """Write the shipped form of a training state: EMA weights in float16 + configs + progress + metrics."""
    half = {k: (v.detach().to("cpu", torch.float16) if v.is_floating_point() else v.cpu())
            for k, v in state["ema"].items()}
    atomic_torch_save(build_checkpoint(state["model_config"], half, train_config=state.get("train_config"),
                                       progress=state.get("progress"), metrics=state.get("metrics")), path)


def default_checkpoint_path() -> Path:
    """Where the shipped model is: the installed package's `morphik/models/` or the repository's `models/`."""
    here = PACKAGE_DIR
    for d in (here / "models", here.parents[1] / "models", Path.cwd() / "models"):
        cand = d / f"{DEFAULT_MODEL}.pt"
        if cand.exists():
            return cand
    raise CheckpointError(f"no shipped checkpoint '{DEFAULT_MODEL}.pt' in {here / 'models'} or "
                          f"{here.parents[1] / 'models'}; pass a path")


def load_checkpoint(path: Optional[Union[str, os.PathLike]] = None, device: Union[str, torch.device] = "cpu") -> torch.nn.Module:
    """A ready network (`OneStepIK` or `MorphIK`) in eval mode (float32) from an export or a full state; no path:
    the shipped default.

    A full state (`last.pt`) loads its EMA weights.
    """
    path = Path(path) if path is not None else default_checkpoint_path()
    if not path.exists():
        raise CheckpointError(f"no checkpoint at '{path}'")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"'{path}' is not a morphik checkpoint: {e}") from e
    if not isinstance(ck, dict) or "model_config" not in ck or "ema" not in ck:
        raise CheckpointError(f"'{path}' lacks 'model_config' or 'ema'")
    from .networks import build_network

    model = build_network(ck["model_config"])
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ck["ema"].items()})
    model.metadata = {k: ck.get(k) for k in ("progress", "train_config")}
    model.metadata["metrics"] = ck.get("metrics", [])
    return model.to(device).eval()


def load_model(path: Optional[Union[str, os.PathLike]] = None, device: Union[str, torch.device] = "cpu",
               quiet: bool = False) -> tuple[MorphIK, str]:
    """`load_checkpoint(path)` and a label naming it (file, step, samples, hours of training).

    With no path and no shipped checkpoint: an untrained tiny model, with a `UserWarning` unless `quiet`
    (for smoke runs of the benchmarks; their numbers are not the model's). Returns (model, label).
    """
    def labelled(p):
        net = load_checkpoint(p, device=device)
        prog = (getattr(net, "metadata", None) or {}).get("progress") or {}
        extra = ", ".join(x for x in (f"step {prog['step']}" if "step" in prog else "",
                                      f"{prog['samples']:,} samples" if "samples" in prog else "",
                                      f"{prog['wall_s'] / 3600:.2f} h" if "wall_s" in prog else "") if x)
        return net, os.path.basename(str(p)) + (f" ({extra})" if extra else "")

    if path is not None:
        return labelled(path)
    try:
        return labelled(default_checkpoint_path())
    except CheckpointError as e:
        if not quiet:
            warnings.warn(f"{e}; using an UNTRAINED tiny model (numbers are not the model's)", stacklevel=2)
        torch.manual_seed(0)
        return MorphIK(ModelConfig.tiny()).to(device).eval(), "untrained tiny model"
