"""`check.py speed`'s batch row over every arm of a manifest (the check itself times every 4th): one `solve` of 512
targets per arm with model seeds and with uniform seeds, 3 alternating repetitions, the median per arm; prints the
throughput of each and their ratio.

    python scripts/batch_ratio.py [--manifest ../shared/robots/manifest.json] [--batch 512]

Uses the acceptance check's own solvers and targets (`../shared/acceptance/check.py`). Pause any training run
first (SIGSTOP).
"""
from __future__ import annotations

import time

import numpy as np

from speed_order import check_arguments, load_check


def main() -> None:
    ap = check_arguments(__doc__)
    ap.add_argument("--batch", type=int, default=512)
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
        for s in solvers.values():
            s.solve(B)
        times = {k: [] for k in solvers}
        for rep in range(3):
            for k in (("model", "uniform") if rep % 2 == 0 else ("uniform", "model")):
                t0 = time.perf_counter()
                res = solvers[k].solve(B)
                times[k].append(time.perf_counter() - t0)
                if rep == 0:
                    solved[k] += int(res.converged.sum())
        for k in solvers:
            total[k] += float(np.median(times[k]))
        n += args.batch
    print(f"{Path(args.manifest).name}: model {n / total['model']:.0f} poses/s ({solved['model'] / n:.1%} converged), "
          f"uniform {n / total['uniform']:.0f} ({solved['uniform'] / n:.1%}), ratio {total['uniform'] / total['model']:.3f}")


if __name__ == "__main__":
    main()
