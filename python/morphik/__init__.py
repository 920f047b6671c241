"""morphik: neural inverse kinematics for 6- to 9-DoF revolute arms the model has never seen.

The public API is what this module exports (`__all__`): the solver and its results, the kinematic chain, the
checkpoint loader, the viewer and the errors users catch most (every other error is in `morphik.errors`).
The pipeline's stages and the networks live in their modules, for callers who run or replace one of them:

    Chain (import, canonical form, FK)  ->  seed source  ->  Polisher (C++ DLS)  ->  select  ->  Pinocchio q
    morphik.robot.chain  morphik.solve.seeds (ModelSeeds, UniformSeeds, ConfigurationSeeds)  morphik.solve.polish
                                                                                        morphik.solve.select

The subpackages, in the order data flows: `robot` (one chain), `robots` (catalogue, zoo), `learn` (networks,
training), `solve` (the pipeline and `Solver`), `bench` (the paper's tables), `viewer`, `commands` and `cli`.

`Solver` wires them together for one robot. `import morphik` loads no torch: the network, and torch with it,
loads with the first model-seeded `Solver` (or `load_checkpoint`).
"""
from __future__ import annotations

from importlib import metadata as _metadata
from typing import TYPE_CHECKING, Any, Optional

from . import robots, zoo  # noqa: F401  (submodules: morphik.robots.get(...), morphik.zoo.generate(...))
from .robot.chain import Chain
from .errors import InvalidChain, InvalidTarget, MorphikError, UnknownFrame, UnsupportedJoint, URDFNotFound
from .solve.solver import IKResult, SampleSet, Solver, SolverOptions

if TYPE_CHECKING:
    import torch

try:
    __version__ = _metadata.version("morphik")
except _metadata.PackageNotFoundError:  # a source tree on sys.path, not installed
    __version__ = "0+unknown"


def get_cmake_dir() -> str:
    """The folder of `morphikConfig.cmake` in the installed package (pybind11's convention): put it on
    `CMAKE_PREFIX_PATH` (or pass it as `morphik_DIR`) to `find_package(morphik)` from C++."""
    from pathlib import Path

    from . import _core

    return str(Path(_core.__file__).resolve().parent / "lib" / "cmake" / "morphik")


def load_checkpoint(path: Optional[str] = None, device: Any = "cpu") -> "torch.nn.Module":
    """The network of a checkpoint (default: the shipped prior), in eval mode on `device`
    (`morphik.learn.checkpoint.load_checkpoint`; imports torch)."""
    from .learn.checkpoint import load_checkpoint as _load

    return _load(path, device=device)


def view(solver: Solver, *args: Any, **kwargs: Any) -> Any:
    """The 3D viewer in the browser for `solver` (`morphik.viewer.view`; needs the `viewer` extra)."""
    from .viewer import view as _view

    return _view(solver, *args, **kwargs)


_MOVED = {
    "CanonicalChain": "robot.chain", "DLSResult": "robot.chain", "DEFAULT_DAMPING": "robot.chain",
    "ModelConfig": "learn.model", "MorphIK": "learn.model", "OneStepConfig": "learn.onestep", "OneStepIK": "learn.onestep",
    "Polisher": "solve.polish", "as_poses": "robot.poses",
    "SeedSource": "solve.seeds", "ModelSeeds": "solve.seeds", "UniformSeeds": "solve.seeds",
    "ConfigurationSeeds": "solve.seeds",
    "UnknownRobot": "errors", "InvalidURDF": "errors", "CheckpointError": "errors",
}
"""Names exported before 0.4, still reachable as `morphik.<name>` (imported on first use) but not public here:
import them from their modules."""


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(f".{_MOVED[name]}", __name__), name)
    raise AttributeError(f"module 'morphik' has no attribute {name!r}")


__all__ = [
    "Solver", "SolverOptions", "IKResult", "SampleSet", "Chain", "load_checkpoint", "view", "get_cmake_dir",
    "MorphikError", "UnsupportedJoint", "UnknownFrame", "InvalidChain", "InvalidTarget", "URDFNotFound",
]
