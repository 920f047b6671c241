"""Part 13 of the orientation diagnosis: the fine-tuning objective's weights. `Solver.finetune()` keeps each draw
near the starting map (`lambda_anchor`, for `sample()`'s diversity) while the FK loss pulls it onto the target
(`w_pos`, `w_ori`). Each variant fine-tunes the shipped prior on one catalogue arm with the default budget and
is measured as `check.py finetune` measures it (raw best-of-16 of `solve(samples=16, polish_steps=0)` on 64
targets, before and after), plus the distinct arm shapes of `sample(n=128)`, the anchor's reason to exist.
"""
from __future__ import annotations

import time
from typing import Optional, Sequence

import numpy as np

from ...errors import InvalidArgument

__all__ = ["parse_variant", "finetune_weights"]


def parse_variant(text: str) -> dict:
    """'lambda_anchor=1,w_ori=2' -> {'lambda_anchor': 1.0, 'w_ori': 2.0} (checked by `anchor_config`)."""
    from ...learn.finetune import anchor_config

    out = {}
    for part in filter(None, text.split(",")):
        key, sep, value = part.partition("=")
        if not sep:
            raise InvalidArgument(f"a variant is key=value pairs separated by commas, got {text!r}")
        out[key.strip()] = float(value)
    anchor_config(out)
    return out


def _raw(solver, T: np.ndarray) -> tuple[float, float, float]:
    """Raw best-of-16 by the solver's rule: mean position [% of reach], mean and median orientation [deg]."""
    r = solver.solve(T, samples=16, polish_steps=0, seed=0)
    o = np.degrees(r.orientation_error)
    return float(np.mean(r.position_error) / solver.chain.reach * 100), float(o.mean()), float(np.median(o))


def _distinct(solver, T: np.ndarray) -> float:
    """Mean distinct arm shapes of `sample(n=128)` over targets `T`."""
    return float(np.mean([len(solver.sample(X, n=128, seed=k).distinct()) for k, X in enumerate(T)]))


def finetune_weights(robot_names: Sequence[str], variants: Sequence[dict], targets: int = 64,
                     distinct_targets: int = 10, checkpoint: Optional[str] = None, seed: int = 3) -> list[dict]:
    """One row per (arm, variant): raw best-of-16 before and after the default fine-tuning budget with the
    variant's `anchor=` weights, its seconds, and the distinct arm shapes before and after."""
    from ... import robots
    from ...solve.solver import Solver

    rows = []
    for name in robot_names:
        e = robots.get(name)
        for v in variants:
            solver = Solver(e.pinocchio_model(), e.tip, base=e.base, checkpoint=checkpoint)
            T = solver.chain.fk(solver.chain.random_q(targets + distinct_targets, np.random.default_rng(seed)))
            T_raw, T_sample = T[:targets], T[targets:]
            before, d_before = _raw(solver, T_raw), _distinct(solver, T_sample)
            t0 = time.perf_counter()
            solver.finetune(progress=False, anchor=v)
            seconds = time.perf_counter() - t0
            after, d_after = _raw(solver, T_raw), _distinct(solver, T_sample)
            rows.append({"robot": name, "dof": solver.chain.n, "variant": dict(v), "before": before, "after": after,
                         "seconds": seconds, "distinct_before": d_before, "distinct_after": d_after})
    return rows
