"""`check.py speed`'s batch row over every arm of a manifest (the check itself times every 4th): one `solve` of 512
targets per arm with model seeds and with uniform seeds, 3 alternating repetitions, the median per arm; prints the
throughput of each and their ratio.

    python scripts/batch_ratio.py [--manifest ../shared/robots/manifest.json] [--batch 512] [--per-arm]

`--per-arm` also prints each arm's ratio, how many of 128 targets each seed source solves in the seed stage alone
(no refinement, no restarts), and the prior's raw best-of-16 (position % of reach, orientation deg).

Uses the acceptance check's own solvers and targets (`../shared/acceptance/check.py`). Pause any training run
first (SIGSTOP).
"""
from __future__ import annotations

from functools import partial

import numpy as np

from speed_order import check_arguments, load_check


def main() -> None:
    ap = check_arguments(__doc__)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--per-arm", action="store_true", help="a line per arm: ratio, seed-stage solve rates, raw prior")
    args = ap.parse_args()
    from pathlib import Path

    check = load_check(Path(args.check))
    rng = np.random.default_rng(4)
    total = {"model": 0.0, "uniform": 0.0}
    solved = {"model": 0, "uniform": 0}
    n = 0
    for R in check.load_manifest(args.manifest):
        B = np.stack([X.homogeneous for X in check.targets_for(R, args.batch, rng)])
        solvers = {"model": check.model_solver(R), "uniform": check.uniform_solver(R)}
        times, converged = alternating_batch_times(solvers, B)
        for k in solvers:
            total[k] += float(np.median(times[k]))
            solved[k] += converged[k]
        n += args.batch
        if args.per_arm:
            print(per_arm_line(R, solvers, B, times), flush=True)
    print(f"{Path(args.manifest).name}: model {n / total['model']:.0f} poses/s ({solved['model'] / n:.1%} converged), "
          f"uniform {n / total['uniform']:.0f} ({solved['uniform'] / n:.1%}), ratio {total['uniform'] / total['model']:.3f}")


def alternating_batch_times(solvers: dict, B: np.ndarray, reps: int = 3) -> tuple[dict, dict]:
    """Each solver's `solve(B)` after a warm-up at full size, `reps` rounds in alternating order (forwards, then
    backwards): (the times per solver, the targets each converged in the first round)."""
    from morphik.bench.turns import taking_turns

    times, first = taking_turns({k: partial(s.solve, B) for k, s in solvers.items()}, reps)
    return times, {k: int(r.converged.sum()) for k, r in first.items()}


def seed_stage_rate(R, seeds: str, options, B: np.ndarray) -> float:
    """The share of the first 128 targets of `B` that `seeds` solve in the seed stage alone: the solver of
    `options` without the refinement and the restarts."""
    import dataclasses

    import morphik

    o = dataclasses.replace(options, restarts=0, refine_steps=0)
    return float(morphik.Solver(R.full, tip=R.tip_name, base=R.base, seeds=seeds, options=o).solve(B[:128])
                 .converged.mean())


def per_arm_line(R, solvers, B, times) -> str:
    """One arm: the throughput ratio, the seed stage's solve rate per seed source, the prior's raw best-of-16."""
    stage = {k: seed_stage_rate(R, k, s.options, B) for k, s in solvers.items()}
    raw = solvers["model"].solve(B[:32], samples=16, polish_steps=0)
    ratio = np.median(times["uniform"]) / np.median(times["model"])
    return (f"{R.name:38s} {R.n} ratio {ratio:.2f}; seed stage alone solves model {stage['model']:.0%}, uniform "
            f"{stage['uniform']:.0%}; raw best-of-16 {np.mean(raw.position_error) / R.reach * 100:.1f}% / "
            f"{np.degrees(np.mean(raw.orientation_error)):.0f} deg")


if __name__ == "__main__":
    main()
