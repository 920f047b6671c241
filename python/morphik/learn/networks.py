"""Which network class a stored model config rebuilds: the flow model or the one-step student."""
from __future__ import annotations

from typing import Any

from torch import nn

__all__ = ["build_network"]


def build_network(model_config: dict[str, Any]) -> nn.Module:
    """`OneStepIK` for a config with `kind == "onestep"`, else `MorphIK` (every config before the student)."""
    if model_config.get("kind") == "onestep":
        from .onestep import OneStepConfig, OneStepIK

        return OneStepIK(OneStepConfig(**model_config))
    from .model import ModelConfig, MorphIK

    return MorphIK(ModelConfig(**{k: v for k, v in model_config.items() if k in ModelConfig.__dataclass_fields__}))
