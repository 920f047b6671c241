"""Table V: the time of each stage of `Solver.solve` per batch of poses, on this machine.

Stages are timed by calling them (`Solver.seed_source`, `Solver.polish_canonical`) and the whole pipeline by
`Solver.solve`; "select" is the rest of `solve` (target mapping, scoring, argmin, Pinocchio q): the whole call
less the two stages, per repetition. Pass a solver with the paper's pipeline (model -> DLS -> select):
`SolverOptions(refine_steps=0, restarts=0, final_steps=0)`, as `morphik evaluate` does.
"""
from __future__ import annotations

import time
from typing import Callable, Optional, Sequence

import numpy as np
import torch

from .._threads import threads
from .report import PAPER_TABLES, cell, markdown_table

__all__ = ["timing", "timing_markdown", "PIPELINE_OPTIONS"]

PIPELINE_OPTIONS = {"refine_steps": 0, "restarts": 0, "final_steps": 0}
"""`SolverOptions` fields that make `solve` the paper's pipeline (no refinement, restarts or final steps)."""


def timing(solver, batches: Sequence[int] = (1, 8, 64, 512), samples: int = 16, polish_steps: int = 3,
           repeats: Optional[Callable[[int], int]] = None, rng: Optional[np.random.Generator] = None,
           single_thread_below: int = 64) -> list[dict]:
    """Median wall times [ms] of the stages of `solver.solve` per batch of poses: model (the seed source),
    DLS (`polish_steps` steps on every seed), select (the rest of `solve`), total (`solve()`).

    Batches below `single_thread_below` poses run on one thread (torch and C++).
    """
    rng = rng or np.random.default_rng(0)
    chain = solver.chain
    repeats = repeats or (lambda b: max(3, min(30, 512 // b)))
    rows = []
    for B in batches:
        T = chain.fk(chain.random_q(B, rng))
        with threads(1 if B < single_thread_below else 0):
            rows.append(_time_batch(solver, T, samples, polish_steps, repeats(B), rng))
    return rows


def _time_batch(solver, T: np.ndarray, samples: int, polish_steps: int, n_rep: int, rng: np.random.Generator) -> dict:
    B = T.shape[0]
    Tc = solver.canonical.to_canonical_pose(T)
    Tk = np.repeat(Tc, samples, axis=0)
    solver.solve(T, samples=samples, polish_steps=polish_steps)  # warm-up
    tm, td, tt = [], [], []
    for _ in range(n_rep):
        with torch.inference_mode():
            t0 = time.perf_counter()
            th = solver.seed_source(Tc, samples, rng)
            t1 = time.perf_counter()
            solver.polish_canonical(th.reshape(B * samples, -1), Tk, polish_steps)
            t2 = time.perf_counter()
            solver.solve(T, samples=samples, polish_steps=polish_steps)
            t3 = time.perf_counter()
        tm.append(t1 - t0), td.append(t2 - t1), tt.append(t3 - t2)
    tm, td, tt = (np.array(x) for x in (tm, td, tt))
    m, d, t = (1e3 * float(np.median(x)) for x in (tm, td, tt))
    sel = 1e3 * float(np.median(np.maximum(tt - tm - td, 0.0)))
    return dict(poses=B, model_ms=m, model_per_pose_ms=m / B, dls_ms=d, select_ms=sel, total_ms=t, total_per_pose_ms=t / B)


def timing_markdown(rows: Sequence[dict], device: str) -> str:
    """Table V as markdown, ours with the paper's number (one RTX 5080) in parentheses."""
    paper = {r["poses"]: r for r in PAPER_TABLES.get("table5_timing_rtx5080", [])}
    head = ["poses", "model ms", "model ms / pose", "+3 DLS ms", "select ms", "total ms", "total ms / pose"]
    out = []
    for r in rows:
        p = paper.get(r["poses"], {})
        out.append([r["poses"], cell(r["model_ms"], p.get("model_ms"), ".2f"),
                    cell(r["model_per_pose_ms"], p.get("model_per_pose_ms"), ".3f"),
                    cell(r["dls_ms"], p.get("dls3_ms"), ".2f"), cell(r["select_ms"], p.get("select_ms"), ".2f"),
                    cell(r["total_ms"], p.get("total_ms"), ".2f"),
                    cell(r["total_per_pose_ms"], p.get("total_per_pose_ms"), ".3f")])
    return f"Ours on {device} (paper on one RTX 5080 in parentheses)\n\n" + markdown_table(head, out)
