"""morphik: neural inverse kinematics for 6- to 9-DoF revolute arms the model has never seen.

The public API is what this module exports (`__all__`); everything else is internal. The pipeline's stages
are public too, so a caller can run or replace any of them:

    Chain (import, canonical form, FK)  ->  seed source  ->  Polisher (C++ DLS)  ->  select  ->  Pinocchio q

`Solver` wires them together for one robot.
"""
from . import robots, zoo
from .chain import CanonicalChain, Chain, DLSResult, DEFAULT_DAMPING
from .checkpoint import load_checkpoint
from .errors import (CheckpointError, InvalidChain, InvalidTarget, InvalidURDF, MorphikError, UnknownFrame,
                     UnknownRobot, UnsupportedJoint, URDFNotFound)
from .model import ModelConfig, MorphIK
from .onestep import OneStepConfig, OneStepIK
from .polish import Polisher
from .poses import as_poses
from .seeds import ConfigurationSeeds, ModelSeeds, SeedSource, UniformSeeds
from .solver import IKResult, SampleSet, Solver, SolverOptions

__version__ = "0.3.0"


def get_cmake_dir() -> str:
    """The folder of `morphikConfig.cmake` in the installed package (pybind11's convention): put it on
    `CMAKE_PREFIX_PATH` (or pass it as `morphik_DIR`) to `find_package(morphik)` from C++."""
    from pathlib import Path

    from . import _core

    return str(Path(_core.__file__).resolve().parent / "lib" / "cmake" / "morphik")


def __getattr__(name: str):
    """`morphik.view(solver)`: the 3D viewer, imported on first use (its dependencies are the `viewer` extra)."""
    if name == "view":
        from .viewer import view

        return view
    raise AttributeError(f"module 'morphik' has no attribute {name!r}")

__all__ = [
    # solving
    "Solver", "SolverOptions", "IKResult", "SampleSet",
    # the pipeline's stages
    "SeedSource", "ModelSeeds", "UniformSeeds", "ConfigurationSeeds", "Polisher", "as_poses",
    # kinematics
    "Chain", "CanonicalChain", "DLSResult", "DEFAULT_DAMPING",
    # networks
    "load_checkpoint", "MorphIK", "ModelConfig", "OneStepIK", "OneStepConfig",
    # errors
    "MorphikError", "UnsupportedJoint", "UnknownFrame", "UnknownRobot", "InvalidChain", "InvalidTarget",
    "InvalidURDF", "URDFNotFound", "CheckpointError",
    # robots
    "robots", "zoo",
    # C++
    "get_cmake_dir",
    "__version__",
]
