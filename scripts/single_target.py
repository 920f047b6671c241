"""One target's solve per dev robot, the parts side by side: model seeds (default options), the same with
`polish_steps=0` (the seeds and the pick: no DLS), uniform seeds, and Robotics Toolbox's `ik_LM`, interleaved per
target (results/single_target.md).

    python scripts/single_target.py [--manifest ../shared/robots/manifest.json] [--targets 16] [--repeats 3]

Uses the acceptance check's own helpers (`../shared/acceptance/check.py`: its solvers and targets) and its
`ik_LM` call. Medians per call over every target and repeat. Pause any training run first (SIGSTOP).
"""
from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from speed_order import check_arguments, load_check  # its neighbour in scripts/ (the script's own folder)


def main() -> None:
    ap = check_arguments(__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    check = load_check(Path(args.check))
    import roboticstoolbox as rtb
    rng = np.random.default_rng(8)
    rows = []
    print("| robot | DoF | model seeds [ms] | polish_steps=0 [ms] | uniform seeds [ms] | ik_LM [ms] |")
    print("|---|---|---|---|---|---|")
    for R in check.load_manifest(args.manifest):
        model, uniform = check.model_solver(R), check.uniform_solver(R)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ets = rtb.Robot.URDF(R.urdf).ets(start=R.base, end=R.tip_name)
        calls = {"model": lambda T: model.solve(T), "raw": lambda T: model.solve(T, polish_steps=0),
                 "uniform": lambda T: uniform.solve(T),
                 "ik_LM": lambda T: ets.ik_LM(T.homogeneous, ilimit=30, slimit=100, tol=1e-10, joint_limits=True)}
        targets = check.targets_for(R, args.targets, rng)
        for call in calls.values():
            call(targets[0])
        times: dict[str, list] = {k: [] for k in calls}
        for _ in range(args.repeats):
            for T in targets:
                for k, call in calls.items():
                    t0 = time.perf_counter()
                    call(T)
                    times[k].append(time.perf_counter() - t0)
        med = {k: float(np.median(v)) * 1e3 for k, v in times.items()}
        rows.append(med)
        print(f"| {R.name} | {len(R.lo)} | " + " | ".join(f"{med[k]:.3f}" for k in calls) + " |", flush=True)
    print("| **median of robots** | | " + " | ".join(f"{np.median([r[k] for r in rows]):.3f}" for k in rows[0]) + " |")


if __name__ == "__main__":
    main()
