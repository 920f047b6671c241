"""morphik: neural inverse kinematics for 6- to 9-DoF revolute arms the model has never seen.

The public API is what this module exports; everything else is internal.
"""
from .chain import CanonicalChain, Chain, DLSResult
from .errors import (CheckpointError, InvalidChain, InvalidTarget, MorphikError, UnknownFrame,
                     UnsupportedJoint)

__version__ = "0.1.0"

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
    "__version__",
]
