"""Part 14 of the orientation diagnosis: where the zero configuration puts the tip. Kinova's Jaco is the prior's
worst arm; its canonical zero configuration (each joint at the middle of its range) stretches the arm down joint
1's axis, a configuration the generator rarely makes. This measures the prior's raw best-of-16 on generated
robots binned by the distance of the zero configuration's tip from joint 1's axis, and the same distance and
error for named catalogue arms; part 15 (`straight_rows`) compares priors on the generator's straight robots
(`morphik.robots.zoo`, `straight_share`) and on the example-robot-data arms split by that distance.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

__all__ = ["axis_distance", "DISTANCE_BINS", "NEAR_AXIS", "generated_rows", "catalogue_rows", "straight_rows"]

DISTANCE_BINS = (0.0, 0.05, 0.15, 0.3, 0.6, 1.1)
"""Bin edges of the tip's distance from joint 1's axis, in units of the chain's reach."""
NEAR_AXIS = 0.3
"""A catalogue arm whose zero configuration's tip lies closer than this to joint 1's axis counts as near it."""


def axis_distance(chain: Any) -> float:
    """Distance of the zero configuration's tip from joint 1's axis line, over the chain's reach."""
    w, p, tip = chain.w[0], chain.p[0], chain.M[:3, 3]
    d = tip - p
    return float(np.linalg.norm(d - (d @ w) * w) / chain.reach)


def _raw(net: Any, chain: Any, targets: int, rng: np.random.Generator) -> tuple[float, float]:
    """Mean raw best-of-16 (solver's rule) of the prior on `chain`: position [% of reach], orientation [deg]."""
    from ..gap import raw_errors
    from ...solve.seeds import ModelSeeds

    p, o = raw_errors(ModelSeeds(net, chain), chain, targets, rng, 1.0)
    return float(p.mean()), float(o.mean())


def generated_rows(net: Any, per_class: int = 300, dofs: Sequence[int] = (6, 7), targets: int = 8,
                   bins: Sequence[float] = DISTANCE_BINS, seed: int = 0, straight_share: float = 0.0) -> list[dict]:
    """The zoo's first `per_class` held-out robots of each DoF class, binned by `axis_distance`: robots, mean
    raw position [% of reach] and orientation [deg] per bin (empty bins are left out). `straight_share=1`: the
    same indices drawn straight (never in any training split: indices below 200 are held out)."""
    from ...robots import zoo

    rng = np.random.default_rng(seed)
    dist, err = [], []
    for d in dofs:
        for chain in zoo.generate(int(d), per_class, seed=0, start=0, straight_share=straight_share):
            dist.append(axis_distance(chain))
            err.append(_raw(net, chain, targets, rng))
    dist, err = np.array(dist), np.array(err)
    rows = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        m = (dist >= lo) & (dist < hi)
        if m.any():
            rows.append({"lo": lo, "hi": hi, "robots": int(m.sum()), "pos": float(err[m, 0].mean()),
                         "ori": float(err[m, 1].mean())})
    if len(dist):
        rows.append({"lo": float(bins[0]), "hi": float(bins[-1]), "robots": len(dist), "pos": float(err[:, 0].mean()),
                     "ori": float(err[:, 1].mean()), "all": True})
    return rows


def catalogue_rows(net: Any, names: Sequence[str], targets: int = 32, seed: int = 0) -> list[dict]:
    """For each catalogue arm: `axis_distance` of its canonical chain and the prior's mean raw best-of-16."""
    from ... import robots
    from ...solve.solver import Solver

    rng = np.random.default_rng(seed)
    rows = []
    for name in names:
        e = robots.get(name)
        chain = Solver(e.urdf, e.tip, base=e.base, seeds="uniform").canonical.chain
        pos, ori = _raw(net, chain, targets, rng)
        rows.append({"robot": name, "distance": axis_distance(chain), "pos": pos, "ori": ori})
    return rows


def _mean_errors(rows: Sequence[dict]) -> dict:
    """Arms, mean position and orientation of catalogue rows (NaN for none)."""
    if not rows:
        return {"arms": 0, "pos": float("nan"), "ori": float("nan")}
    return {"arms": len(rows), "pos": float(np.mean([r["pos"] for r in rows])),
            "ori": float(np.mean([r["ori"] for r in rows]))}


def straight_rows(net: Any, names: Sequence[str], per_class: int = 50, targets: int = 8, arm_targets: int = 32,
                  seed: int = 0) -> dict:
    """One prior on straight generated robots (`per_class` of each of 6-9 DoF, binned as `generated_rows`) and on
    the catalogue arms `names`, summarised apart for arms nearer than `NEAR_AXIS` to their first axis. The same
    `seed` gives every prior the same robots and targets."""
    gen = generated_rows(net, per_class=per_class, dofs=(6, 7, 8, 9), targets=targets, seed=seed, straight_share=1.0)
    cat = catalogue_rows(net, names, targets=arm_targets, seed=seed)
    summary = {"near": _mean_errors([r for r in cat if r["distance"] < NEAR_AXIS]),
               "far": _mean_errors([r for r in cat if r["distance"] >= NEAR_AXIS]), "all": _mean_errors(cat)}
    return {"generated": gen, "catalogue": cat, "summary": summary}
