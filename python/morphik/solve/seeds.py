"""Seed sources: where a solve's starting configurations come from (the first stage of the pipeline).

A seed source is any callable `source(Tc, samples, rng) -> theta` taking canonical targets `Tc (B,4,4)`, a
sample count and a `numpy.random.Generator`, and returning canonical joint angles `theta (B, samples, n)`
inside the canonical limits. Three ship with morphik:

- `ModelSeeds`: the learned prior (a one-step `OneStepIK`, or a flow `MorphIK` integrated over `flow_steps`);
- `UniformSeeds`: uniform within the joint limits, the baseline every benchmark compares against;
- `ConfigurationSeeds`: configurations the caller already has (e.g. the current state of the robot).

All randomness comes from `rng`, so a fixed seed reproduces a solve exactly.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Optional, Protocol

import numpy as np

from ..robot.chain import Chain, PackedChains, network_view, pack

if TYPE_CHECKING:  # torch loads with the first network, not with `import morphik`
    import torch

__all__ = ["SeedSource", "ModelSeeds", "UniformSeeds", "ConfigurationSeeds", "MODEL_CHUNK"]

MODEL_CHUNK = 8192
"""Samples per network call: larger requests run in chunks so memory stays bounded."""
FAST_PATH_SAMPLES = 1024
"""With `bf16`, calls of up to this many samples run in the compiled forward pass and larger ones in torch's
AMX path. Without it the compiled pass takes every call: it is faster than torch at every size on the CPU
(tests/test_fastpath.py, results/sampler.md)."""


class SeedSource(Protocol):
    """Canonical targets `(B,4,4)`, a sample count and a generator -> canonical angles `(B, samples, n)`."""

    def __call__(self, Tc: np.ndarray, samples: int, rng: np.random.Generator) -> np.ndarray: ...


class UniformSeeds:
    """Seeds uniform within the joint limits of `chain` (the canonical chain)."""

    def __init__(self, chain: Chain):
        self.lower, self.upper = chain.lower.copy(), chain.upper.copy()

    def __call__(self, Tc: np.ndarray, samples: int, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.lower, self.upper, size=(Tc.shape[0], samples, self.lower.shape[0]))


class ConfigurationSeeds:
    """Given canonical configurations `(n,)`, `(B, n)` or `(B, K, n)`, repeated or cut to `samples` per target."""

    def __init__(self, theta: Any):
        self.theta = np.asarray(theta, dtype=np.float64)

    def __call__(self, Tc: np.ndarray, samples: int, rng: np.random.Generator) -> np.ndarray:
        th = self.theta
        if th.ndim == 1:
            th = th[None, None]
        elif th.ndim == 2:
            th = th[:, None]
        th = np.broadcast_to(th, (Tc.shape[0], th.shape[1], th.shape[2]))
        reps = -(-samples // th.shape[1])
        return np.ascontiguousarray(np.tile(th, (1, reps, 1))[:, :samples])


class ModelSeeds:
    """Seeds from the learned prior for one canonical chain.

    A one-step network (`OneStepIK`) encodes the robot once (`robot_cache`), so each call costs the query token's pass through the encoder plus one head evaluation per sample; on the
    CPU it runs in the compiled forward pass (`morphik.solve.fastpath.FastOneStep`, no torch dispatch). A flow
    network (`MorphIK`) runs its encoder per target and `flow_steps` Euler steps.

    `cpp`: a `_core.Solver` of this chain and network (what `morphik.Solver` builds): its robot encoding and
    forward pass serve the fast path, so the seeds are the ones its `solve` draws from the same noise.

    The network sees the chain's `network_view` (each range at most one turn around its middle, as in training
    and in the C++ Solver), applied here so that no caller can forget it; `view=False` gives it the limits as
    they are (only to measure what the view buys).
    """

    def __init__(self, net: torch.nn.Module, chain: Chain, flow_steps: int = 10, threads: Optional[int] = None,
                 bf16: bool = False, fast_path_samples: int = FAST_PATH_SAMPLES, noise_scale: float = 1.0,
                 cpp: Any = None, packed: Optional[PackedChains] = None, view: bool = True):
        import torch

        from ..learn.tokens import chain_tensors
        from ..learn.onestep import OneStepIK
        from .fastpath import compiled_pass_runs

        if view:
            chain = network_view(chain)
        self.net = net
        self.n = chain.n
        self.flow_steps = int(flow_steps)
        self.threads = threads
        p0 = next(net.parameters())
        self.device, self.dtype = p0.device, p0.dtype
        self.lower, self.upper = chain.lower.copy(), chain.upper.copy()
        self.packed: PackedChains = pack([chain]) if packed is None else packed  # `Solver.packed`: packed once
        self.tensors = chain_tensors(self.packed, device=self.device, dtype=self.dtype)
        self.one_step = isinstance(net, OneStepIK)
        self._cache = self.fast = self._angles = None
        self.bf16 = bool(bf16)
        self.noise_scale = float(noise_scale)
        self.fast_path_samples = int(fast_path_samples)
        lo, hi = chain.lower, chain.upper
        self._mid, self._half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        if self.one_step:
            if cpp is not None and self.device.type == "cpu":
                self.fast = cpp  # the C++ Solver's encoding and forward pass, mapped to angles in the same call
                self._angles = lambda Tc, z, lower, upper: cpp.model_seeds(Tc, z)
                if not self.bf16:
                    self.fast_path_samples = 1 << 62
            elif self.device.type == "cpu" and compiled_pass_runs(net):
                from .fastpath import FastOneStep

                self.fast = FastOneStep(net, chain)
                self._forward = self.fast.cpp.forward
                # forward and the map to angles in one compiled call (the same arithmetic as `_to_theta`)
                self._angles = self.fast.cpp.angles
                if not self.bf16:
                    self.fast_path_samples = 1 << 62
        self.n_max = int(self.tensors.w.shape[1])

    @property
    def cache(self) -> Any:
        """The one-step network's robot encoding in torch (`OneStepIK.robot_cache`), computed on first use: the
        compiled forward pass keeps its own, so a solver that runs in C++ never computes this one."""
        if self._cache is None:
            import torch

            with torch.inference_mode():
                self._cache = self.net.robot_cache(self.tensors)
        return self._cache

    def with_noise_scale(self, noise_scale: float) -> "ModelSeeds":
        """The same prior at another temperature (shares the network and the compiled forward pass)."""
        import copy

        other = copy.copy(self)
        other.noise_scale = float(noise_scale)
        return other

    def __call__(self, Tc: np.ndarray, samples: int, rng: np.random.Generator) -> np.ndarray:
        B = Tc.shape[0]
        if self.fast is not None and B * samples <= min(self.fast_path_samples, MODEL_CHUNK):
            return self._fast(Tc, samples, rng)  # the batch-1 path: no torch, no thread switch, one call
        return self._chunked(Tc, samples, rng)

    def noise(self, B: int, samples: int, rng: np.random.Generator) -> np.ndarray:
        """The noise `(B, samples, n_max)` float32 that `self(Tc, samples, rng)` draws for B targets, in the same
        order (chunk by chunk for large requests), temperature applied: what the C++ Solver takes."""
        if self.fast is not None and B * samples <= min(self.fast_path_samples, MODEL_CHUNK):
            return self._noise((B, samples, self.n_max), rng)
        z = np.empty((B, samples, self.n_max), dtype=np.float32)
        per = max(1, MODEL_CHUNK // max(1, samples))
        for s in range(0, B, per):
            b = min(B, s + per) - s
            for k in range(0, samples, MODEL_CHUNK):
                kk = min(samples, k + MODEL_CHUNK) - k
                z[s:s + b, k:k + kk] = self._noise((b, kk, self.n_max), rng)
        return z

    def _noise(self, shape: tuple, rng: np.random.Generator) -> np.ndarray:
        z = rng.standard_normal(shape, dtype=np.float32)
        if self.noise_scale != 1.0 and self.one_step:  # a flow's ODE starts from N(0, I)
            z *= np.float32(self.noise_scale)
        return z

    def _fast(self, Tc: np.ndarray, samples: int, rng: np.random.Generator) -> np.ndarray:
        return self._fast_theta(Tc, self._noise((Tc.shape[0], samples, self.n_max), rng))

    def _fast_theta(self, Tc: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Canonical angles of the fast path for noise `z`: one compiled call when the core maps them itself."""
        if self._angles is not None:
            return self._angles(Tc, z, self.lower, self.upper)
        return self._to_theta(self._forward(Tc, z))

    def _to_theta(self, x: np.ndarray) -> np.ndarray:
        """Normalised joints `(..., n_max)` -> canonical angles `(..., n)`, clamped to the limits (= clip(x, -1, 1))."""
        theta = self._mid + self._half * x[..., :self.n]
        np.minimum(theta, self.upper, out=theta)
        return np.maximum(theta, self.lower, out=theta)

    def _chunked(self, Tc: np.ndarray, samples: int, rng: np.random.Generator) -> np.ndarray:
        import torch

        from .._threads import threads

        B = Tc.shape[0]
        out = np.empty((B, samples, self.n))
        per = max(1, MODEL_CHUNK // max(1, samples))      # targets per chunk
        with threads(self.threads, core=False), torch.inference_mode():
            for s in range(0, B, per):
                b = min(B, s + per) - s
                for k in range(0, samples, MODEL_CHUNK):
                    kk = min(samples, k + MODEL_CHUNK) - k
                    z = self._noise((b, kk, self.n_max), rng)
                    if self.fast is not None and b * kk <= self.fast_path_samples:
                        out[s:s + per, k:k + kk] = self._fast_theta(Tc[s:s + per], z)
                    else:
                        T = torch.as_tensor(Tc[s:s + per], dtype=self.dtype, device=self.device)
                        out[s:s + per, k:k + kk] = self._draw(T, torch.from_numpy(z).to(self.device, self.dtype))
        return out

    def _draw(self, T: torch.Tensor, z: torch.Tensor) -> np.ndarray:
        """Canonical angles `(b, k, n)` for targets `T (b,4,4)` and noise `z (b, k, n_max)`."""
        import torch

        from ..learn.flow import euler

        b = T.shape[0]
        ch = self.tensors.index(torch.zeros(b, dtype=torch.long, device=self.device))
        z = z * ch.mask[:, None, :].to(z.dtype)
        if self.one_step:
            with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
                ada, mask = self.net.encode_query(self.cache, T)
                x = self.net.head(ada, mask, z, ch, T).float()
        else:
            cond = self.net.encode(ch, T)
            x = euler(lambda x_t, t: self.net.velocity(cond, x_t, t), z, self.flow_steps)
        theta = ch.to_theta(x.clamp(-1.0, 1.0))[..., :self.n]
        return np.clip(theta.double().cpu().numpy(), self.lower, self.upper)
