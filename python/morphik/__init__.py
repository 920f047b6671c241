"""morphik: neural inverse kinematics for 6- to 9-DoF revolute arms the model has never seen.

The public API is what this module exports; everything else is internal.
"""
from .chain import CanonicalChain, Chain, DLSResult
from .errors import (CheckpointError, InvalidChain, InvalidTarget, MorphikError, UnknownFrame,
                     UnsupportedJoint)

__version__ = "0.1.0"

# Torch-backed names load on first use, so `import morphik` for kinematics alone stays light.
_LAZY = {
    "Solver": "solver", "SolverOptions": "solver", "IKResult": "solver", "SampleSet": "solver",
    "load_checkpoint": "checkpoint", "ModelConfig": "model", "MorphIK": "model",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    if name in ("zoo", "robots", "metrics"):
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'morphik' has no attribute '{name}'")


__all__ = [
    "Chain",
    "CanonicalChain",
    "DLSResult",
    "MorphikError",
    "UnsupportedJoint",
    "UnknownFrame",
    "InvalidChain",
    "InvalidTarget",
    "CheckpointError",
    "Solver",
    "SolverOptions",
    "IKResult",
    "SampleSet",
    "load_checkpoint",
    "ModelConfig",
    "MorphIK",
    "__version__",
]
