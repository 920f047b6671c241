"""Checkpoints: the full resume state (`runs/<name>/last.pt`) and the small shipped export (`models/<name>.pt`).

Both carry the model config, so `MorphIK(ModelConfig(**ckpt["model_config"]))` rebuilds the network. Writes are
atomic (temporary file in the same folder, then `os.replace`). The export holds the EMA weights in half
precision, the configs, the training progress and the evaluation history (a few MB).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Union

import torch

from .errors import CheckpointError
from .model import ModelConfig, MorphIK

__all__ = ["save_state", "load_state", "export_model", "load_checkpoint", "DEFAULT_MODEL", "default_checkpoint_path"]

FORMAT_VERSION = 1
DEFAULT_MODEL = "morphik-cpu-xs"
"""File stem of the shipped checkpoint (`models/<DEFAULT_MODEL>.pt`)."""


def _atomic_save(obj, path: Union[str, os.PathLike]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def save_state(state: dict, path: Union[str, os.PathLike]) -> None:
    """Write a full training state (model, EMA, optimiser, progress, RNG, metrics, configs) atomically."""
    _atomic_save(state, path)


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
    out = {"format_version": FORMAT_VERSION, "model_config": state["model_config"],
           "train_config": state.get("train_config", {}),
           "ema": {k: (v.detach().to("cpu", torch.float16) if v.is_floating_point() else v.cpu())
                   for k, v in state["ema"].items()},
           "progress": state.get("progress", {}), "metrics": state.get("metrics", [])}
    _atomic_save(out, path)


def default_checkpoint_path() -> Path:
    """Where the shipped model is: the installed package's `morphik/models/` or the repository's `models/`."""
    here = Path(__file__).resolve().parent
    for d in (here / "models", here.parent.parent / "models", Path.cwd() / "models"):
        cand = d / f"{DEFAULT_MODEL}.pt"
        if cand.exists():
            return cand
    raise CheckpointError(f"no shipped checkpoint '{DEFAULT_MODEL}.pt' in {here / 'models'} or "
                          f"{here.parent.parent / 'models'}; pass a path")


def load_checkpoint(path: Optional[Union[str, os.PathLike]] = None, device: Union[str, torch.device] = "cpu") -> MorphIK:
    """A ready `MorphIK` in eval mode (float32) from an export or a full state; no path: the shipped default.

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
    model = MorphIK(ModelConfig(**ck["model_config"]))
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ck["ema"].items()})
    model.metadata = {k: ck.get(k) for k in ("progress", "train_config")}
    model.metadata["metrics"] = ck.get("metrics", [])
    return model.to(device).eval()
