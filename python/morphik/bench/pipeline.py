"""The solve pipeline batched over many robots at once, for the tables: targets, seeds (model or uniform),
errors, best-of-k selection and the DLS, on packed canonical chains (position errors in reach units).

Nothing runs in Python per target: every step is one `morphik._core` call (`fk_packed`, `dls_packed`) or one
network call per chunk.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
import torch

import morphik._core as _core
from ..robot.chain import DEFAULT_DAMPING, N_MAX, PackedChains, pose_error
from ..errors import InvalidArgument

__all__ = ["random_targets", "model_seeds", "uniform_seeds", "packed_errors", "raw_score", "best_of", "dls_curve"]


def random_targets(chains: PackedChains, per_robot: int, rng: np.random.Generator):
    """`per_robot` reachable targets per robot: (robot index (N,), configurations (N,9), poses (N,4,4))."""
    idx = np.repeat(np.arange(len(chains)), per_robot)
    C = chains.subset(idx)
    q = rng.uniform(C.lower, C.upper)
    return idx, q, _core.fk_packed(C.w, C.p, C.M, C.dof, np.ascontiguousarray(q))


def model_seeds(net, chains: PackedChains, idx: np.ndarray, T: np.ndarray, n_samples: int = 16, steps: int = 10,
                chunk_samples: int = 2048, seed: int = 0, progress: Optional[str] = None) -> np.ndarray:
    """Model samples `(N, S, 9)` float64 [rad] for targets `T (N,4,4)` of robots `chains[idx]`, in chunks."""
    N = len(idx)
    out = np.zeros((N, n_samples, N_MAX))
    per = max(1, chunk_samples // n_samples)
    starts = range(0, N, per)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc=progress, unit="chunk", leave=False)
    g = torch.Generator(device=next(net.parameters()).device)
    g.manual_seed(seed)
    with torch.inference_mode():
        for s in starts:
            sl = slice(s, min(N, s + per))
            th = net.sample(chains.subset(idx[sl]), T[sl], n_samples=n_samples, steps=steps, generator=g)
            out[sl] = th.double().cpu().numpy()
    return out


def uniform_seeds(chains: PackedChains, idx: np.ndarray, n_samples: int, rng: np.random.Generator) -> np.ndarray:
    """`n_samples` configurations uniform within the limits per target: `(N, S, 9)` [rad] (padding 0)."""
    lo, hi = chains.lower[idx][:, None, :], chains.upper[idx][:, None, :]
    return lo + (hi - lo) * rng.random((len(idx), n_samples, N_MAX))


def packed_errors(chains: PackedChains, idx: np.ndarray, q: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (reach units) and orientation (rad) errors of `q (N,9)` or `(N,S,9)` against `T (N,4,4)`."""
    shape = q.shape[:-1]
    S = int(np.prod(shape[1:])) if len(shape) > 1 else 1
    rows = np.repeat(idx, S)
    C = chains.subset(rows)
    Tq = _core.fk_packed(C.w, C.p, C.M, C.dof, np.ascontiguousarray(q.reshape(-1, N_MAX)))
    ep, eo = pose_error(Tq, np.repeat(T, S, axis=0))
    return ep.reshape(shape), eo.reshape(shape)


def raw_score(ep: np.ndarray, eo: np.ndarray, select: str = "pose") -> np.ndarray:
    """Selection score of the best-of-k rule: "pose" = position (reach units) + orientation (rad);
    "position" = position only (as ../shared/acceptance/check.py and the training monitor select)."""
    if select == "position":
        return ep
    if select != "pose":
        raise InvalidArgument(f"select must be 'pose' or 'position', got {select!r}")
    return ep + eo


def best_of(chains: PackedChains, idx: np.ndarray, seeds: np.ndarray, T: np.ndarray, select: str = "pose") -> np.ndarray:
    """Per target the seed of lowest raw score: `(N,9)`."""
    ep, eo = packed_errors(chains, idx, seeds, T)
    pick = np.argmin(raw_score(ep, eo, select), axis=1)
    return seeds[np.arange(len(idx)), pick]


def dls_curve(chains: PackedChains, idx: np.ndarray, q: np.ndarray, T: np.ndarray, steps: int = 5,
              damping: Optional[float] = None, chunk: int = 65536):
    """DLS from `q (N,9)`: (q after `steps`, position error (N, steps+1), orientation error (N, steps+1));
    column k is the error after k steps. `damping` None: `morphik.robot.chain.DEFAULT_DAMPING` (the solver's)."""
    damping = DEFAULT_DAMPING if damping is None else damping
    N = len(idx)
    qo, ep, eo = np.zeros_like(q), np.zeros((N, steps + 1)), np.zeros((N, steps + 1))
    for s in range(0, N, chunk):
        sl = slice(s, min(N, s + chunk))
        C = chains.subset(idx[sl])
        qo[sl], ep[sl], eo[sl] = _core.dls_packed(C.w, C.p, C.M, C.dof, C.lower, C.upper,
                                                  np.ascontiguousarray(q[sl]), np.ascontiguousarray(T[sl]),
                                                  int(steps), float(damping), 1.0, 1.0, True)
    return qo, ep, eo
