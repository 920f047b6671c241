"""DLS steps per target of the lazy polish, simulated: each seed source's seeds for the same targets, ordered
best-first by the solver's rule (`Polisher.score`), `solve()`'s 8 steps per seed until the first is in spec;
the steps so spent, per target. It counts work, not time: the model's forward pass comes on top.

    python scripts/lazy_steps.py --manifest erd.json --arms icub_left_arm,panda,ur5 [--targets 256]

Uses the acceptance check's own solvers and targets (`../shared/acceptance/check.py`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from morphik.solve.solver import POLISH_STEPS as STEPS_PER_SEED
from speed_order import check_arguments, load_check


def steps_to_spec(polisher, theta: np.ndarray, Tc: np.ndarray, most: int = 20) -> np.ndarray:
    """For each seed `theta (K,n)`, the first DLS step count that brings it in spec (`Polisher.in_spec`; most + 1:
    never)."""
    first = np.full(theta.shape[0], most + 1)
    cur = theta.copy()
    for k in range(1, most + 1):
        cur, ep, eo = polisher(cur, Tc, 1, early_stop=False)
        first[(first > most) & polisher.in_spec(ep, eo)] = k
    return first


def main() -> None:
    ap = check_arguments(__doc__)
    ap.add_argument("--arms", required=True, help="comma-separated arm names of the manifest")
    ap.set_defaults(targets=256)
    args = ap.parse_args()
    check = load_check(Path(args.check))
    names = args.arms.split(",")
    rng = np.random.default_rng(4)
    for R in check.load_manifest(args.manifest):
        if R.name not in names:
            continue
        model, uniform = check.model_solver(R), check.uniform_solver(R)
        _, Tc = model.to_canonical(np.stack([X.homogeneous for X in check.targets_for(R, args.targets, rng)]))
        for name, solver, S in (("model", model, model.default_samples), ("uniform", uniform, uniform.default_samples)):
            th = solver.seed_source(Tc, S, np.random.default_rng(0))
            B, _, n = th.shape
            Tk = np.repeat(Tc, S, axis=0)
            e_p, e_o = solver.polisher.errors(th.reshape(-1, n), Tk)
            order = np.argsort(solver.polisher.score(e_p, e_o).reshape(B, S), axis=1)
            first = steps_to_spec(solver.polisher, th.reshape(-1, n), Tk).reshape(B, S)
            spent, failed = np.zeros(B), 0
            for b in range(B):
                for j in order[b]:
                    if first[b, j] <= STEPS_PER_SEED:
                        spent[b] += first[b, j]
                        break
                    spent[b] += STEPS_PER_SEED
                else:
                    failed += 1
            print(f"{R.name:28s} {name:8s} {S:2d} seeds: DLS steps per target mean {spent.mean():.2f}, median "
                  f"{np.median(spent):.0f}; no seed in spec within {STEPS_PER_SEED} steps: {failed / B:.1%}")


if __name__ == "__main__":
    main()
