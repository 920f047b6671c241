"""`SolverOptions.active_set` on and off, side by side in one process, for both seed sources: batch-512
throughput (3 alternating repetitions per arm, the median), warm single-target medians, and how many targets the
seed stage alone solves (no refinement, no restarts) (results/active_set.md).

    python scripts/active_set_ab.py [--manifest ../shared/robots/manifest.json] [--batch 512] [--targets 16]
                                    [--per-arm]

Uses the acceptance check's own targets (`../shared/acceptance/check.py`); the solvers are the check's
(`Solver(R.full, tip, base, seeds=...)`) with only `active_set` set. Pause any training run first (SIGSTOP).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from batch_ratio import alternating_batch_times, seed_stage_rate  # neighbours in scripts/
from speed_order import check_arguments, load_check

ARMS = [(seeds, active) for active in (False, True) for seeds in ("model", "uniform")]


def label(seeds: str, active: bool) -> str:
    return f"{seeds} {'on' if active else 'off'}"


def main() -> None:
    ap = check_arguments(__doc__)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--per-arm", action="store_true", help="a line per arm")
    args = ap.parse_args()
    import morphik

    check = load_check(Path(args.check))
    rng = np.random.default_rng(4)
    batch_s = {k: 0.0 for k in ARMS}
    single = {k: [] for k in ARMS}
    stage = {k: [] for k in ARMS}
    solved = {k: 0 for k in ARMS}
    poses = 0
    for R in check.load_manifest(args.manifest):
        solvers = {(s, a): morphik.Solver(R.full, tip=R.tip_name, base=R.base, seeds=s,
                                          options=morphik.SolverOptions(active_set=a)) for s, a in ARMS}
        B = np.stack([X.homogeneous for X in check.targets_for(R, args.batch, rng)])
        singles = check.targets_for(R, args.targets, rng)
        times, converged = alternating_batch_times(solvers, B)
        for T in singles:  # warm: each solver's own call just before
            for k in ARMS:
                solvers[k].solve(T)
                t0 = time.perf_counter()
                solvers[k].solve(T)
                single[k].append(time.perf_counter() - t0)
        line = []
        for k, s in solvers.items():
            batch_s[k] += float(np.median(times[k]))
            solved[k] += converged[k]
            stage[k].append(seed_stage_rate(R, k[0], s.options, B))
            line.append(f"{label(*k)} {args.batch / np.median(times[k]):6.0f}/s {stage[k][-1]:4.0%}")
        poses += args.batch
        if args.per_arm:
            print(f"{R.name:38s} {R.n}  " + "; ".join(line), flush=True)
    print(f"| {Path(args.manifest).name} | batch {args.batch} [poses/s] | solved | seed stage alone | single target, "
          "warm [ms] |\n|---|---|---|---|---|")
    for k in ARMS:
        print(f"| {label(*k)} | {poses / batch_s[k]:.0f} | {solved[k] / poses:.1%} | {np.mean(stage[k]):.1%} | "
              f"{1e3 * np.median(single[k]):.3f} |")
    for seeds in ("model", "uniform"):
        print(f"{seeds} seeds, active set on / off: batch throughput "
              f"{batch_s[(seeds, False)] / batch_s[(seeds, True)]:.2f}x, single-target time "
              f"{np.median(single[(seeds, True)]) / np.median(single[(seeds, False)]):.2f}x")
    print(f"batch ratio model / uniform: off {batch_s[('uniform', False)] / batch_s[('model', False)]:.2f}, "
          f"on {batch_s[('uniform', True)] / batch_s[('model', True)]:.2f}")


if __name__ == "__main__":
    main()
