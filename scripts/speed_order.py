"""Why `check.py speed` and `morphik bench-cpp` disagree on model against uniform seeds: one target's solve
timed warm, after an 8 MB cache flush, and right after a TRAC-IK call, with each seed source first and second.

    python scripts/speed_order.py [--manifest ../shared/robots/manifest.json] [--targets 16]

Uses the acceptance check's own helpers (`../shared/acceptance/check.py`: its solvers, targets and TRAC-IK
wrapper), so the calls are the check's calls; only their order and what runs between them change. Medians per
call over every dev-set target. Pause any training run first (SIGSTOP).
"""
from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def load_check(path: Path):
    """The acceptance check as a module, loaded from its file (no import path edited)."""
    spec = importlib.util.spec_from_file_location("check", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def check_arguments(doc: str) -> argparse.ArgumentParser:
    """A parser with the arguments of a tool that times the acceptance check's calls: the manifest, the check's
    file and the targets per robot (scripts/single_target.py shares them)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--manifest", default=str(HERE.parent.parent / "shared" / "robots" / "manifest.json"))
    ap.add_argument("--check", default=str(HERE.parent.parent / "shared" / "acceptance" / "check.py"))
    ap.add_argument("--targets", type=int, default=16)
    return ap


def main() -> None:
    args = check_arguments(__doc__).parse_args()
    check = load_check(Path(args.check))
    from trac_ik import TracIK
    rng = np.random.default_rng(4)
    flush_buffer = np.ones(1 << 20)  # 8 MB: more than this CPU's L2 and its share of L3
    times: dict[str, list] = {}

    def timed(key, solver, T):
        t0 = time.perf_counter()
        solver.solve(T)
        times.setdefault(key, []).append(time.perf_counter() - t0)

    for R in check.load_manifest(args.manifest):
        solvers = {"model": check.model_solver(R), "uniform": check.uniform_solver(R)}
        tracik = check.tracik_for(R, TracIK)
        targets = check.targets_for(R, args.targets, rng)
        for s in solvers.values():
            s.solve(targets[:1])
        for T in targets:
            for name, s in solvers.items():
                timed(f"{name}: warm (its own call just before)", s, T)
                timed(f"{name}: warm (its own call just before)", s, T)
                flush_buffer += 1.0
                timed(f"{name}: after an 8 MB cache flush", s, T)
            for first, second in (("model", "uniform"), ("uniform", "model")):
                tracik.ik(T.translation, T.rotation, seed_jnt_values=(R.lo + R.hi) / 2)
                timed(f"{first}: first after TRAC-IK (check.py's order for model)", solvers[first], T)
                timed(f"{second}: second after TRAC-IK (check.py's order for uniform)", solvers[second], T)
    print("| call | model [ms] | uniform [ms] | model / uniform |\n|---|---|---|---|")
    for what in ("warm (its own call just before)", "after an 8 MB cache flush"):
        m, u = (1e3 * np.median(times[f"{k}: {what}"]) for k in ("model", "uniform"))
        print(f"| {what} | {m:.3f} | {u:.3f} | {m / u:.2f} |")
    m = 1e3 * np.median(times["model: first after TRAC-IK (check.py's order for model)"])
    u = 1e3 * np.median(times["uniform: second after TRAC-IK (check.py's order for uniform)"])
    print(f"| check.py's order: model first after TRAC-IK, uniform second | {m:.3f} | {u:.3f} | {m / u:.2f} |")
    m = 1e3 * np.median(times["model: second after TRAC-IK (check.py's order for uniform)"])
    u = 1e3 * np.median(times["uniform: first after TRAC-IK (check.py's order for model)"])
    print(f"| swapped: uniform first after TRAC-IK, model second | {m:.3f} | {u:.3f} | {m / u:.2f} |")


if __name__ == "__main__":
    main()
