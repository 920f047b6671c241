"""Real arms against generated ones: the prior's raw accuracy on both, with one selection rule and one error.

For every robot (canonical chain) and target (FK of a uniform in-limit configuration), the seed source draws 16
samples; the one with the lowest solver score (position / 1 mm + orientation / 1 deg, in the robot's units:
the canonical chain has reach 1, so 1 mm is 1e-3 of the robot's reach) is kept, exactly as
`Solver.solve(..., polish_steps=0)` selects. Reported per group: mean and median position error in % of reach,
mean orientation error in degrees, and the share of targets whose kept sample lies within 30 deg of the target
orientation.
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["raw_errors", "compare_groups", "real_chains", "generated_chains"]


def raw_errors(source: Any, chain: Any, targets: int, rng: np.random.Generator, reach: float,
               samples: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """(position error % of reach, orientation error deg) of the selected sample per target, canonical `chain`."""
    from ..robot.chain import pose_error

    T = chain.fk(chain.random_q(targets, rng))
    th = source(T, samples, rng)                                          # (K, S, n)
    K, S, n = th.shape
    ep, eo = pose_error(chain.fk(th.reshape(K * S, n)), np.repeat(T, S, axis=0))
    ep, eo = ep.reshape(K, S), eo.reshape(K, S)
    score = ep * reach / 1e-3 + np.degrees(eo)  # canonical unit = `reach` metres, so 1 mm = 1e-3 / reach
    k = np.argmin(score, axis=1)
    r = np.arange(K)
    return ep[r, k] / chain.reach * 100, np.degrees(eo[r, k])


def _summary(p: list, o: list) -> dict:
    p, o = np.concatenate(p), np.concatenate(o)
    return {"targets": int(p.size), "pos_mean": float(p.mean()), "pos_median": float(np.median(p)),
            "ori_mean": float(o.mean()), "within_30deg": float(np.mean(o <= 30.0))}


def compare_groups(net: Any, real: list, generated: list, targets: int = 32, seed: int = 0) -> dict:
    """`real`/`generated`: lists of (canonical chain, reach in metres). Returns a summary per group."""
    from ..solve.seeds import ModelSeeds, UniformSeeds

    out = {}
    for label, group in (("real (dev set)", real), ("generated (held-out)", generated)):
        for kind in ("model", "uniform"):
            rng = np.random.default_rng(seed)
            p, o = [], []
            for chain, reach in group:
                src = ModelSeeds(net, chain) if kind == "model" else UniformSeeds(chain)
                a, b = raw_errors(src, chain, targets, rng, reach)
                p.append(a)
                o.append(b)
            out[f"{label}, {kind} seeds"] = _summary(p, o)
    return out


def real_chains(manifest: str) -> list:
    from ..robot.chain import Chain
    from ..robots.real import read_manifest

    out = []
    for e in read_manifest(manifest):
        c = Chain.from_urdf(e["urdf"], tip=e["tip"], base=e["base"])
        out.append((c.canonical().chain, c.reach))
    return out


def generated_chains(per_class: int) -> list:
    from ..robots.zoo import load_zoo

    pool = load_zoo(split="heldout")
    out = []
    for d in (6, 7, 8, 9):
        idx = np.flatnonzero(pool.dof == d)[:per_class]
        for i in idx:
            c = pool.chain(int(i))
            out.append((c, 1.0))
    return out
