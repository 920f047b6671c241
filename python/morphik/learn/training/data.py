"""Training data, made online (paper, "Dataset"): uniform configurations within the limits, the capsule
self-collision filter (C++ `self_collision_packed`), and the target pose by torch FK.

Each batch is `(chains, targets (B,4,4), theta (B,9))`; the loss then encodes each target once and uses it for
several (noise, t) draws.
"""
from __future__ import annotations

import logging
from typing import Sequence

import numpy as np
import torch

from .. import kinematics
from ..tokens import ChainTensors, chain_tensors

__all__ = ["OnlineData", "toy_chains", "RESAMPLE_ROUNDS"]

log = logging.getLogger("morphik.learn.training")

RESAMPLE_ROUNDS = 20
"""Colliding configurations are drawn again at most this many times (a robot that collides in nearly every
configuration would otherwise loop for ever); what still collides then is kept and logged."""


def toy_chains(count: int, dofs: Sequence[int] = (6, 7, 8, 9), seed: int = 0):
    """Random unit-scale packed chains with symmetric limits, for tests and benchmarks (not the zoo recipe)."""
    from ...robot.chain import PackedChains

    rng = np.random.default_rng(seed)
    R = count
    w = np.zeros((R, 9, 3)); p = np.zeros((R, 9, 3)); lo = np.zeros((R, 9)); up = np.zeros((R, 9))
    M = np.tile(np.eye(4), (R, 1, 1)); dof = np.zeros(R, dtype=np.int64); radii = np.zeros((R, 9))
    for r in range(R):
        n = int(dofs[r % len(dofs)])
        dirs = rng.normal(size=(n, 3)); dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        seg = rng.dirichlet(2 * np.ones(n + 1)) if n > 0 else np.ones(1)
        pts = np.zeros((n + 1, 3))
        for k in range(1, n + 1):
            d = rng.normal(size=3); d /= np.linalg.norm(d)
            pts[k] = pts[k - 1] + seg[k - 1] * d
        tool = pts[-1] + seg[-1] * np.array([0.0, 0.0, 1.0])
        half = rng.uniform(0.9, np.pi, size=n)
        A = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        A *= np.sign(np.linalg.det(A))
        w[r, :n], p[r, :n], lo[r, :n], up[r, :n], dof[r], radii[r, :n] = dirs, pts[:n], -half, half, n, 0.01
        M[r, :3, :3], M[r, :3, 3] = A, tool
    return PackedChains(w, p, lo, up, M, dof, radii)


class OnlineData:
    """Collision-free training triplets (chain, target pose, theta) drawn online from a pool of packed chains."""

    def __init__(self, pool, device="cpu", collision_filter: bool = True, margin: float = 0.0):
        self.pool = pool
        self.tensors = chain_tensors(pool, device=device, dtype=torch.float32)
        self.lower64 = torch.as_tensor(pool.lower, dtype=torch.float64)
        self.range64 = torch.as_tensor(pool.upper - pool.lower, dtype=torch.float64)
        self.collision_filter, self.margin, self.device = collision_filter, margin, device
        self.kept_colliding = 0  # configurations still colliding after RESAMPLE_ROUNDS (kept, logged)

    def __len__(self) -> int:
        return len(self.pool)

    def _uniform(self, idx: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        return self.lower64[idx] + torch.rand(len(idx), 9, generator=generator, dtype=torch.float64) * self.range64[idx]

    def _collides(self, rows: np.ndarray, theta: np.ndarray) -> np.ndarray:
        import morphik._core as _core

        P = self.pool
        col, _ = _core.self_collision_packed(P.w[rows], P.p[rows], P.M[rows], P.dof[rows], np.ascontiguousarray(theta),
                                             P.radii[rows], float(self.margin))
        return np.asarray(col, dtype=bool)

    def sample_q(self, idx: torch.Tensor, generator: torch.Generator) -> np.ndarray:
        """Collision-free configurations `(len(idx), 9)` float64 [rad] for the chains `idx`.

        Colliding draws are replaced by fresh uniform draws, checked again, up to `RESAMPLE_ROUNDS` times.
        """
        theta = self._uniform(idx, generator).numpy()
        if not self.collision_filter:
            return theta
        ii = idx.numpy()
        todo = np.arange(len(ii))
        for _ in range(RESAMPLE_ROUNDS):
            todo = todo[self._collides(ii[todo], theta[todo])]
            if len(todo) == 0:
                return theta
            theta[todo] = self._uniform(torch.as_tensor(ii[todo]), generator).numpy()
        left = todo[self._collides(ii[todo], theta[todo])]
        if len(left):
            log.log(logging.WARNING if self.kept_colliding == 0 else logging.DEBUG,
                    "%d configuration(s) of robot(s) %s still collide after %d redraws; kept (later ones are "
                    "counted in OnlineData.kept_colliding)", len(left), sorted(set(ii[left].tolist()))[:10],
                    RESAMPLE_ROUNDS)
            self.kept_colliding += len(left)
        return theta

    def batch(self, n: int, generator: torch.Generator) -> tuple[ChainTensors, torch.Tensor, torch.Tensor]:
        """(chains, targets (n,4,4), theta (n,9)) float32 on the data device."""
        idx = torch.randint(len(self.pool), (n,), generator=generator)
        theta = torch.as_tensor(self.sample_q(idx, generator), dtype=torch.float32, device=self.device)
        ch = self.tensors.index(idx.to(self.device))
        with torch.no_grad():
            targets = kinematics.fk(ch.w, ch.p, ch.M, theta)
        return ch, targets, theta
