"""Part 1 of the orientation diagnosis: what the paper's random-init row means.

The paper (Table III, "random init") reports best-of-16 errors of 53.1% of reach and 58.9 deg on real arms,
42.1% / 57.0 deg on its held-out generated robots, with +1/+3/+5 DLS columns after them. We recompute that row
under each candidate definition -- the angle (full rotation angle, or the quaternion half-angle
arccos|<q1,q2>|), the random init (uniform in the limits, or the clamped N(0, I) an untrained network returns)
and the selection rule -- on real arms and held-out generated robots, and fit the one-parameter family of
selection scores `position [reach] + alpha * orientation [rad]` to the paper's two raw numbers under each angle.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ...robot.chain import DEFAULT_DAMPING
from ..pipeline import dls_curve
from ..report import PAPER_TABLES
from .common import SELECTIONS, Draws, RobotGroup, half_angle_deg, select, uniform_draws

__all__ = ["PAPER_P99", "PAPER_RANDOM", "random_init_rows", "alpha_fit", "dls_rows", "rule_weight_rows"]

ALPHAS = (0.0, 0.0573, 0.125, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 4.0, 1e6)
"""Weights of the orientation [rad] beside the position [reach] in the selection score (0.0573: the solver's rule
on a 1 m arm, 1 mm = 1 deg; 1e6: orientation only)."""


def _paper_random(row: str) -> list:
    t = PAPER_TABLES.get("table3_performance_best_of_16", {}).get(row, {}).get("mean", {})
    return [(t[f"{c}_pos_pct"], t[f"{c}_ori_deg"]) for c in ("raw", "dls1", "dls3", "dls5")] if t else []


PAPER_RANDOM = {"real": _paper_random("Real, all (random init)"), "heldout": _paper_random("Heldout, all (random init)")}
"""The paper's random-init rows (Table III, means): (position %, orientation deg) raw and after 1, 3, 5 DLS steps."""
PAPER_P99 = {k: PAPER_TABLES.get("table3_performance_best_of_16", {}).get(row, {}).get("p99", {}).get("raw_ori_deg")
             for k, row in (("real", "Real, all (random init)"), ("heldout", "Heldout, all (random init)"))}
"""The paper's 99th percentile of the raw random-init orientation error [deg]: a half-angle never exceeds 90."""


def _row(d: Draws, k: np.ndarray) -> dict:
    r = np.arange(len(k))
    p, o = d.ep[r, k] * 100, d.eo[r, k]
    return {"pos_mean": float(p.mean()), "pos_median": float(np.median(p)),
            "ori_full_mean": float(np.degrees(o).mean()), "ori_half_mean": float(half_angle_deg(o).mean()),
            "ori_full_median": float(np.median(np.degrees(o))), "ori_half_median": float(np.median(half_angle_deg(o))),
            "ori_full_p99": float(np.percentile(np.degrees(o), 99)), "ori_half_p99": float(np.percentile(half_angle_deg(o), 99))}


def random_init_rows(group: RobotGroup, per_robot: int, seed: int = 0, kinds=("uniform", "gauss-x"),
                     rules=SELECTIONS) -> list[dict]:
    """Best-of-16 rows of `group` for each random init and selection rule (means and medians, both angles)."""
    out = []
    for kind in kinds:
        d = uniform_draws(group, per_robot, np.random.default_rng(seed), kind=kind)
        for rule in rules:
            out.append({"group": group.name, "init": kind, "select": rule, **_row(d, select(d, rule, group.reach_m))})
    return out


def alpha_fit(group: RobotGroup, per_robot: int, paper: tuple, seed: int = 0, kind: str = "uniform",
              alphas=ALPHAS) -> list[dict]:
    """For each alpha of the score `position + alpha * orientation [rad]`: the selected draw's mean position [%]
    and mean orientation under both angles, and the relative distance of each (position, angle) pair to the
    paper's `(pos %, ori deg)`: sqrt(((p - p*) / p*)^2 + ((o - o*) / o*)^2)."""
    d = uniform_draws(group, per_robot, np.random.default_rng(seed), kind=kind)
    out = []
    for a in alphas:
        k = np.argmin(d.ep + a * d.eo, axis=1)
        row = _row(d, k)
        dist = {m: float(np.hypot(row["pos_mean"] / paper[0] - 1, row[f"ori_{m}_mean"] / paper[1] - 1))
                for m in ("full", "half")}
        out.append({"alpha": a, **row, "dist_full": dist["full"], "dist_half": dist["half"]})
    return out


def dls_rows(group: RobotGroup, per_robot: int, rule: str, seed: int = 0, kind: str = "uniform",
             damping: Optional[float] = None, columns=(0, 1, 3, 5)) -> dict:
    """The random-init row with its DLS columns: best of 16 by `rule`, then `columns` DLS steps (the project's
    DLS, `damping` None: `DEFAULT_DAMPING`); means of position [%] and of both angles per column."""
    d = uniform_draws(group, per_robot, np.random.default_rng(seed), kind=kind)
    k = select(d, rule, group.reach_m)
    q0 = d.theta[np.arange(len(k)), k]
    _, ep, eo = dls_curve(group.chains, d.idx, q0, d.T, steps=max(columns),
                          damping=DEFAULT_DAMPING if damping is None else damping)
    return {"group": group.name, "select": rule, "damping": DEFAULT_DAMPING if damping is None else damping,
            "columns": list(columns), "pos_mean": [float(ep[:, c].mean() * 100) for c in columns],
            "ori_full_mean": [float(np.degrees(eo[:, c]).mean()) for c in columns],
            "ori_half_mean": [float(half_angle_deg(eo[:, c]).mean()) for c in columns],
            "pos_median": [float(np.median(ep[:, c]) * 100) for c in columns],
            "ori_full_median": [float(np.median(np.degrees(eo[:, c]))) for c in columns]}


RULE_WEIGHTS = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)
"""Weights of the orientation [deg] beside the position [mm] in the solver's rule (1: the rule itself)."""


def rule_weight_rows(net, group: RobotGroup, per_robot: int, seed: int = 0, weights=RULE_WEIGHTS) -> list[dict]:
    """`check.py model`'s three figures for the prior's best-of-16 picked by the score position [mm] + w *
    orientation [deg], for each weight w (w = 1: the solver's rule, what `solve(polish_steps=0)` returns): the raw
    position [% reach] and orientation, and the position after 3 DLS steps (`DEFAULT_DAMPING`) against uniform
    draws picked by the solver's rule and polished alike. Whether a selection rule alone can meet the raw and the
    +3 DLS bars at once."""
    from .common import prior_draws

    d = prior_draws(net, group, per_robot, np.random.default_rng(seed))
    u = uniform_draws(group, per_robot, np.random.default_rng(seed + 1))
    ku = select(u, "rule", group.reach_m)
    _, ep_u, _ = dls_curve(group.chains, u.idx, u.theta[np.arange(len(ku)), ku], u.T, steps=3)
    random3 = float(ep_u[:, -1].mean() * 100)
    reach = np.asarray(group.reach_m)[d.idx][:, None]
    out = []
    for w in weights:
        k = np.argmin(d.ep * reach / 1e-3 + w * np.degrees(d.eo), axis=1)
        _, ep, _ = dls_curve(group.chains, d.idx, d.theta[np.arange(len(k)), k], d.T, steps=3)
        plus3 = float(ep[:, -1].mean() * 100)
        out.append({"group": group.name, "weight": w, **_row(d, k), "plus3_pos_mean": plus3,
                    "random_plus3_pos_mean": random3, "plus3_ratio": random3 / plus3})
    return out


def prior_rows(net, group: RobotGroup, per_robot: int, seed: int = 0, rules=("rule", "position", "pose")) -> list[dict]:
    """The prior's raw best-of-16 (drawn as `Solver.solve` draws) on `group` under each selection rule, both
    angles; plus the rule's pick after 3 DLS steps (`DEFAULT_DAMPING`), "best orientation" (each target's lowest
    orientation error among its 16 draws) and "all draws" (every draw, unselected)."""
    from .common import prior_draws

    d = prior_draws(net, group, per_robot, np.random.default_rng(seed))
    out = [{"group": group.name, "select": r, **_row(d, select(d, r, group.reach_m))} for r in rules]
    k = select(d, "rule", group.reach_m)
    _, ep, eo = dls_curve(group.chains, d.idx, d.theta[np.arange(len(k)), k], d.T, steps=3)
    after = Draws(d.idx, None, None, None, ep[:, -1:], eo[:, -1:])
    out.append({"group": group.name, "select": "rule, then 3 DLS steps",
                **_row(after, np.zeros(len(k), dtype=np.int64))})
    out.append({"group": group.name, "select": "best orientation", **_row(d, select(d, "orientation"))})
    flat = Draws(np.repeat(d.idx, d.ep.shape[1]), None, None, None, d.ep.reshape(-1, 1), d.eo.reshape(-1, 1))
    out.append({"group": group.name, "select": "all draws", **_row(flat, np.zeros(flat.ep.shape[0], dtype=np.int64))})
    return out


def distinct_shapes(net, per_robot: int = 2, seed: int = 1, dofs=(6, 7)) -> dict:
    """Diversity, as the model card counts it: one `Solver.sample(T, n=128, seed=seed)` per pose (the default
    options), the in-spec samples that differ by >= 0.25 rad in some joint (`SampleSet.distinct`), mean over
    `per_robot` poses of each distinct example-robot-data arm with `dofs` joints."""
    from ... import robots
    from ...solve.solver import Solver

    rng = np.random.default_rng(seed)
    counts = []
    for e in robots.catalogue(dofs=dofs, sources=["example-robot-data"], distinct=True):
        solver = Solver(e.urdf, tip=e.tip, base=e.base, checkpoint=net)
        T = solver.chain.fk(solver.chain.random_q(per_robot, rng))
        for t in T:
            counts.append(len(solver.sample(t, n=128, seed=seed).distinct()))
    return {"arms_poses": len(counts), "distinct_mean": float(np.mean(counts))}
