"""The one-step model's forward pass on the CPU for one robot, without torch: `FastOneStep`.

At batch 1 the network is a few MFLOP, but torch's eager dispatch costs several microseconds per op and its
thread pool stalls when another process holds a core. `FastOneStep` hands the network's weights over in one
structure (the safetensors bytes of `morphik.learn.weights.weights_bytes`, the format C++ reads) with the chain to
the compiled `morphik._core._OneStepForward`, which encodes the robot once (as the C++ `Solver` does) and runs
one call as the query token through the encoder plus one head evaluation per sample (Eigen, GIL released, large
batches over the core's threads). torch stays the path for training, bf16 and GPUs. A NumPy implementation of
the same pass is the test reference (tests/onestep_numpy.py); parity tests hold all three to 1e-4.
"""
from __future__ import annotations

import numpy as np
import torch

from ..robot.chain import Chain

__all__ = ["FastOneStep", "compiled_pass_runs"]


def compiled_pass_runs(net: torch.nn.Module) -> bool:
    """Whether the compiled forward pass computes `net`: a one-step student without a refinement stage (that one
    runs in torch; the C++ loader refuses it)."""
    from ..learn.onestep import OneStepIK

    return isinstance(net, OneStepIK) and net.config.refine_width == 0


class FastOneStep:
    """`OneStepIK` for one robot in float32: `fast(Tc (B,4,4), z (B,S,9)) -> x (B,S,9)` normalised joints, run
    by the compiled `_OneStepForward` (`self.cpp`). The caller's network is read, never changed (a half-precision
    network is exported as float32)."""

    def __init__(self, net: torch.nn.Module, chain: Chain, isa: str = "auto"):
        import morphik._core as _core

        from ..learn.weights import weights_bytes

        data = weights_bytes(net.state_dict(), net.config_dict(), "F32")
        self.cpp = _core._OneStepForward(data, chain.w, chain.p, chain.lower, chain.upper, chain.M, isa=isa)

    def modulation(self, Tc: np.ndarray) -> np.ndarray:
        """AdaLN modulation `(B, n_mod)` for canonical targets `Tc (B,4,4)`."""
        return self.cpp.modulation(Tc)

    def __call__(self, Tc: np.ndarray, z: np.ndarray) -> np.ndarray:
        return self.cpp.forward(Tc, z)
