"""Grow a one-step student without changing what it computes (net2net), to train on with more capacity.

Two growths: a wider head MLP (`widen_export`) and a refinement stage (`refine_export`, see
`OneStepIK.refine`), whose output layer and modulation start at 0, so the grown network's outputs equal the
original's exactly until training moves them.

Each head block's MLP `Linear(W, W*m) -> GELU -> Linear(W*m, W)` gets `W*(m' - m)` more hidden units. Their
input weights are copies of existing units' (with a little noise, so they do not stay copies), their biases 0 and
their output weights 0: the widened network's outputs equal the original's exactly, and training grows the new
units from there. The per-target part of the network (encoder, conditioning, AdaLN) is untouched, so one target's
forward pass reads the same weights; each sample's head pass costs about m'/m times as much.

    python scripts/widen.py results/s13_step193140.pt runs/s13_wide.pt --mult 4
"""
from __future__ import annotations

import copy
import os
from typing import Union

import torch

from ..errors import InvalidArgument

__all__ = ["widen_head_state", "widen_export", "refine_export"]


def widen_head_state(state: dict, blocks: int, mult_from: int, mult_to: int, seed: int = 0,
                     noise: float = 0.1) -> dict:
    """A copy of the state dict `state` with every head block's MLP widened from `mult_from` to `mult_to` times
    the head width (float32 weights; the outputs are unchanged)."""
    if mult_to <= mult_from:
        raise InvalidArgument(f"widening needs mult_to > mult_from, got {mult_from} -> {mult_to}")
    g = torch.Generator().manual_seed(seed)
    out = {k: (v.float() if v.is_floating_point() else v).clone() for k, v in state.items()}
    for i in range(blocks):
        w0, b0 = out[f"blocks.{i}.mlp.0.weight"], out[f"blocks.{i}.mlp.0.bias"]
        w2 = out[f"blocks.{i}.mlp.2.weight"]
        hidden, width = w0.shape
        if hidden != mult_from * width:
            raise InvalidArgument(f"block {i}: hidden width {hidden} is not {mult_from} x {width}")
        extra = (mult_to - mult_from) * width
        src = torch.randint(0, hidden, (extra,), generator=g)
        rows = w0[src] + noise * float(w0.std()) * torch.randn(extra, width, generator=g)
        out[f"blocks.{i}.mlp.0.weight"] = torch.cat([w0, rows])
        out[f"blocks.{i}.mlp.0.bias"] = torch.cat([b0, torch.zeros(extra)])
        out[f"blocks.{i}.mlp.2.weight"] = torch.cat([w2, torch.zeros(w2.shape[0], extra)], dim=1)
    return out


def _grow_export(src: Union[str, os.PathLike], dst: Union[str, os.PathLike], grow, changes: dict) -> dict:
    """Write `dst`: the student export `src` with its EMA weights replaced by `grow(float32 state, model_config)`
    (stored in float16 as exports are) and `changes` applied to its model config and its recipe's model; config,
    recipe, progress and metrics otherwise carried over. Returns the new model config."""
    from .._files import atomic_torch_save
    from .checkpoint import load_state

    ck = copy.deepcopy(load_state(src))
    mc = ck.get("model_config") or {}
    if mc.get("kind") != "onestep":
        raise InvalidArgument(f"'{src}' is not a one-step student export")
    state = grow({k: v.float() if v.is_floating_point() else v for k, v in ck["ema"].items()}, mc)
    ck["ema"] = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    ck["model_config"] = dict(mc, **changes)
    tc = ck.get("train_config")
    if tc is not None:
        ck["train_config"] = dict(tc, model=dict(tc.get("model") or {}, **changes))
    atomic_torch_save(ck, dst)
    return ck["model_config"]


def widen_export(src: Union[str, os.PathLike], dst: Union[str, os.PathLike], mult: int, seed: int = 0) -> dict:
    """Write `dst`: the student export `src` with its head MLPs widened to `mult` x the head width. Returns its
    model config."""
    return _grow_export(src, dst, lambda state, mc: widen_head_state(state, int(mc["head_blocks"]),
                                                                      int(mc["head_mlp_mult"]), mult, seed=seed),
                        dict(head_mlp_mult=mult))


def refine_export(src: Union[str, os.PathLike], dst: Union[str, os.PathLike], width: int = 64, blocks: int = 2,
                  seed: int = 0) -> dict:
    """Write `dst`: the student export `src` with a refinement stage of `width` x `blocks` added (fresh input
    layer and blocks; its output layer and modulation 0, so the outputs are unchanged). Returns its model
    config."""
    from .onestep import OneStepConfig, OneStepIK

    if width < 1 or blocks < 1:
        raise InvalidArgument(f"a refinement stage needs width and blocks >= 1, got {width} x {blocks}")
    changes = dict(refine_width=int(width), refine_blocks=int(blocks))

    def grow(state: dict, mc: dict) -> dict:
        if int(mc.get("refine_width", 0)) > 0:
            raise InvalidArgument(f"'{src}' already has a refinement stage")
        torch.manual_seed(seed)
        grown = {**mc, **changes}
        net = OneStepIK(OneStepConfig(**{k: v for k, v in grown.items() if k in OneStepConfig.__dataclass_fields__}))
        return {**net.state_dict(), **state}  # the refinement's layers keep their initialisation (output layer 0)

    return _grow_export(src, dst, grow, changes)
