"""Table III: best of 16 model samples vs best of 16 uniform seeds, raw and after 1, 3, 5 DLS steps.

"Best of 16": per target the sample of lowest raw score (`pipeline.raw_score`) is kept, then polished by the
DLS (`morphik.robot.chain.DEFAULT_DAMPING`, adaptive) and reported after 0, 1, 3, 5 steps; "random init" runs the
same selection and DLS on 16 configurations uniform within the limits. Targets are FK of uniform configurations.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from .pipeline import best_of, dls_curve, model_seeds, packed_errors, random_targets, uniform_seeds
from .report import PAPER_TABLES, cell, markdown_table
from .sets import DOFS, RobotSet

__all__ = ["DLS_COLUMNS", "Table3Result", "table3", "table3_markdown", "acceptance_lines", "summarize"]

DLS_COLUMNS = (0, 1, 3, 5)


def summarize(x: np.ndarray) -> dict:
    """mean, median, p99 of a sample (NaN for an empty one)."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return dict(mean=float("nan"), median=float("nan"), p99=float("nan"))
    return dict(mean=float(np.mean(x)), median=float(np.median(x)), p99=float(np.percentile(x, 99)))


@dataclass
class Table3Result:
    """Per target errors for one robot set: `pos_pct (N, len(columns))`, `ori_deg (N, len(columns))`, for the
    model and the random-init baseline, with the robot index of every target."""

    robots: RobotSet
    idx: np.ndarray
    columns: tuple
    pos_pct: np.ndarray
    ori_deg: np.ndarray
    rand_pos_pct: np.ndarray
    rand_ori_deg: np.ndarray

    def groups(self) -> list[tuple[str, np.ndarray, int]]:
        """(label, target mask, robot count) per DoF class present, then all."""
        out = []
        dof = self.robots.dof[self.idx]
        for d in DOFS:
            m = dof == d
            if m.any():
                out.append((f"{self.robots.group} {d}-DoF", m, int(np.sum(self.robots.dof == d))))
        out.append((f"{self.robots.group}, all", np.ones(len(self.idx), bool), len(self.robots)))
        return out

    def ratio(self, column: int) -> float:
        """random-init mean position error / ours, at DLS column `column` (0 = raw)."""
        k = self.columns.index(column)
        return float(np.mean(self.rand_pos_pct[:, k]) / max(np.mean(self.pos_pct[:, k]), 1e-300))

    def per_robot_means(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, columns) mean position % and orientation degrees per robot."""
        R = len(self.robots)
        cnt = np.bincount(self.idx, minlength=R)[:, None]
        P = np.stack([np.bincount(self.idx, self.pos_pct[:, k], minlength=R) for k in range(len(self.columns))], 1)
        O = np.stack([np.bincount(self.idx, self.ori_deg[:, k], minlength=R) for k in range(len(self.columns))], 1)
        return P / np.maximum(cnt, 1), O / np.maximum(cnt, 1)


def table3(net, robots: RobotSet, per_robot: int, rng: np.random.Generator, columns: Sequence[int] = DLS_COLUMNS,
           n_samples: int = 16, flow_steps: int = 10, damping: Optional[float] = None,
           progress: bool = True, select: str = "pose") -> Table3Result:
    """Best-of-`n_samples` model seeds and random seeds on `per_robot` random reachable targets per robot,
    errors after each number of DLS steps in `columns`."""
    idx, _, T = random_targets(robots.chains, per_robot, rng)
    steps = max(columns)
    seeds = model_seeds(net, robots.chains, idx, T, n_samples, flow_steps, seed=int(rng.integers(2**31)),
                        progress=f"{robots.group}: model" if progress else None)
    best = best_of(robots.chains, idx, seeds, T, select)
    rbest = best_of(robots.chains, idx, uniform_seeds(robots.chains, idx, n_samples, rng), T, select)
    cols = list(columns)

    def curve(q):
        if steps == 0:
            ep, eo = packed_errors(robots.chains, idx, q, T)
            return ep[:, None] * 100, np.degrees(eo)[:, None]
        _, ep, eo = dls_curve(robots.chains, idx, q, T, steps, damping)
        return ep[:, cols] * 100, np.degrees(eo[:, cols])

    p, o = curve(best)
    rp, ro = curve(rbest)
    return Table3Result(robots, idx, tuple(cols), p, o, rp, ro)


def _paper_t3(label: str) -> Optional[dict]:
    return PAPER_TABLES.get("table3_performance_best_of_16", {}).get(label)


def table3_markdown(results: Sequence[Table3Result], raw_only: bool = False) -> str:
    """Table III as markdown, ours with the paper's number in parentheses."""
    names = {0: "raw", 1: "+1 DLS", 3: "+3 DLS", 5: "+5 DLS"}
    keys = {0: "raw", 1: "dls1", 3: "dls3", 5: "dls5"}
    cols = [c for c in results[0].columns if not raw_only or c == 0]
    head = ["group (robots)", "stat"]
    for c in cols:
        head += [f"{names[c]} pos %", f"{names[c]} ori °"]
    rows = []
    for r in results:
        blocks = [(lab, m, n, r.pos_pct, r.ori_deg, lab) for lab, m, n in r.groups()]
        allm = np.ones(len(r.idx), bool)
        lab = f"{r.robots.group}, all (random init)"
        blocks.append((lab, allm, len(r.robots), r.rand_pos_pct, r.rand_ori_deg,
                       "Heldout, all (random init)" if r.robots.group == "Heldout" else "Real, all (random init)"))
        for label, m, n, P, O, pkey in blocks:
            paper = _paper_t3(pkey)
            for stat in ("mean", "median", "p99"):
                row = [f"{label} ({n})" if stat == "mean" else "", stat]
                for c in cols:
                    k = r.columns.index(c)
                    pp = paper[stat].get(f"{keys[c]}_pos_pct") if paper else None
                    po = paper[stat].get(f"{keys[c]}_ori_deg") if paper else None
                    row += [cell(summarize(P[m, k])[stat], pp, ".3f"), cell(summarize(O[m, k])[stat], po, ".2f")]
                rows.append(row)
    return markdown_table(head, rows)


def acceptance_lines(results: Sequence[Table3Result]) -> list[str]:
    """The acceptance figure: random-init+3 DLS mean / ours+3 DLS mean (bar >= 3x), and the raw ratio."""
    out = []
    for r in results:
        raw = r.ratio(0)
        s = f"{r.robots.group}: raw ratio {raw:.2f}x (random {np.mean(r.rand_pos_pct[:, 0]):.3f}% / ours {np.mean(r.pos_pct[:, 0]):.3f}%)"
        if 3 in r.columns:
            k = r.columns.index(3)
            d3 = r.ratio(3)
            s += (f"; +3 DLS ratio {d3:.2f}x (random {np.mean(r.rand_pos_pct[:, k]):.4f}% / ours "
                  f"{np.mean(r.pos_pct[:, k]):.4f}%) -> {'PASS' if d3 >= 3 else 'FAIL'} (bar 3x)")
        out.append(s)
    return out
