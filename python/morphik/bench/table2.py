"""Table II: the null-space spread. 128 model samples per pose, 3 DLS steps each; in spec = within 1% of
reach and 2 degrees; distinct_0.25 = greedy count of in-spec samples differing by >= 0.25 rad in some joint
from every kept one; std = the standard deviation over in-spec samples per joint, averaged over the joints,
then over poses."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ..robot.chain import N_MAX
from .pipeline import dls_curve, model_seeds, random_targets
from .report import PAPER_TABLES, cell, markdown_table
from .sets import DOFS, RobotSet

__all__ = ["SPEC_POSITION", "SPEC_ORIENTATION", "DISTINCT_THRESHOLD", "distinct_counts", "Table2Result", "table2",
           "table2_markdown"]

SPEC_POSITION = 0.01
"""Table II's spec: 1% of reach ..."""
SPEC_ORIENTATION = float(np.radians(2.0))
"""... and 2 degrees."""
DISTINCT_THRESHOLD = 0.25


def distinct_counts(angles: np.ndarray, ok: np.ndarray, threshold: float = DISTINCT_THRESHOLD) -> np.ndarray:
    """Greedy distinct count per pose, vectorised over poses: `angles (P,S,n)`, `ok (P,S)` -> `(P,)`.

    Same rule as `SampleSet.distinct`: in index order, an in-spec sample is kept when it differs from every kept
    one by >= threshold in some joint."""
    P, S = ok.shape
    kept = np.zeros((P, S), dtype=bool)
    for i in range(S):
        d = np.abs(angles - angles[:, i:i + 1]).max(axis=2)  # (P,S)
        conflict = (kept & (d < threshold)).any(axis=1)
        kept[:, i] = ok[:, i] & ~conflict
    return kept.sum(axis=1)


@dataclass
class Table2Result:
    """Per pose: its robot, in-spec count of `samples`, distinct count and spread (NaN below 2 in spec)."""

    robots: RobotSet
    pose_robot: np.ndarray  # (P,) robot of each pose
    in_spec: np.ndarray  # (P,) count of `samples`
    distinct: np.ndarray  # (P,)
    std: np.ndarray  # (P,) rad; nan with < 2 in-spec samples
    samples: int


def table2(net, robots: RobotSet, poses: int, rng: np.random.Generator, samples: int = 128, dls_steps: int = 3,
           flow_steps: int = 10, damping: Optional[float] = None, chunk_poses: int = 64,
           progress: bool = True) -> Table2Result:
    """`poses` random poses per robot, `samples` model samples each, `dls_steps` DLS steps: in spec, distinct, std."""
    idx, _, T = random_targets(robots.chains, poses, rng)
    N = len(idx)
    ins, dist, std = np.zeros(N, np.int64), np.zeros(N, np.int64), np.full(N, np.nan)
    starts = range(0, N, chunk_poses)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc=f"{robots.group}: null space", unit="chunk", leave=False)
    for s in starts:
        sl = slice(s, min(N, s + chunk_poses))
        ii, TT = idx[sl], T[sl]
        seeds = model_seeds(net, robots.chains, ii, TT, samples, flow_steps, seed=int(rng.integers(2**31)))
        rows = np.repeat(ii, samples)
        q, ep, eo = dls_curve(robots.chains, rows, seeds.reshape(-1, N_MAX), np.repeat(TT, samples, axis=0),
                              dls_steps, damping)
        ok = ((ep[:, -1] < SPEC_POSITION) & (eo[:, -1] < SPEC_ORIENTATION)).reshape(-1, samples)
        q = q.reshape(-1, samples, N_MAX)
        ins[sl] = ok.sum(1)
        dist[sl] = distinct_counts(q, ok)
        cnt = ok.sum(1)
        dof = robots.dof[ii]
        mean = (q * ok[..., None]).sum(1) / np.maximum(cnt, 1)[:, None]
        var = (((q - mean[:, None, :]) ** 2) * ok[..., None]).sum(1) / np.maximum(cnt - 1, 1)[:, None]
        jstd = np.sqrt(var)
        active = np.arange(N_MAX)[None, :] < dof[:, None]
        s_pose = (jstd * active).sum(1) / dof
        std[sl] = np.where(cnt >= 2, s_pose, np.nan)
    return Table2Result(robots, idx, ins, dist, std, samples)


def table2_markdown(results: Sequence[Table2Result]) -> str:
    """Table II as markdown, ours with the paper's number in parentheses."""
    paper = PAPER_TABLES.get("table2_nullspace_128_samples_3_dls", {})
    head = ["group (robots × poses)", f"in spec / {results[0].samples}", "distinct_0.25", "std [rad]"]
    rows = []
    for r in results:
        dof = r.robots.dof[r.pose_robot]
        groups = [(d, dof == d) for d in DOFS if (dof == d).any()] + [(None, np.ones(len(dof), bool))]
        for d, m in groups:
            key = f"{r.robots.group.lower()}_{d}dof" if d else None
            p = paper.get(key, {}) if key else {}
            n_rob = int(np.sum(r.robots.dof == d)) if d else len(r.robots)
            label = f"{r.robots.group} {d}-DoF" if d else f"{r.robots.group}, all"
            rows.append([f"{label} ({n_rob} × {int(m.sum() // max(n_rob, 1))})",
                         cell(float(np.mean(r.in_spec[m])), p.get("in_spec_of_128"), ".1f"),
                         cell(float(np.mean(r.distinct[m])), p.get("distinct_0_25"), ".1f"),
                         cell(float(np.nanmean(r.std[m])) if np.isfinite(r.std[m]).any() else float("nan"),
                              p.get("std_rad"), ".2f")])
    return markdown_table(head, rows)
