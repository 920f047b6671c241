"""C++ core speed for a 7-DoF arm (Franka Panda): µs per configuration for FK, FK+Jacobian and one DLS step at
batch 1, 16 and 1024, beside Pinocchio's FK+Jacobian called from Python in the same run
(`computeJointJacobians` + `updateFramePlacements` + `getFrameJacobian` per configuration).

    python scripts/bench_core.py [--robot panda] [--threads N] [--min-time 0.2]
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "python"))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from morphik import _core, robots  # noqa: E402


def per_config_us(fn, batch: int, min_time: float) -> float:
    """Median over repeats of fn()'s time / batch, in µs (repeats until min_time seconds are spent)."""
    fn()
    times, t_end = [], time.perf_counter() + min_time
    while time.perf_counter() < t_end or len(times) < 5:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(times)) / batch


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--batches", default="1,16,1024")
    ap.add_argument("--threads", type=int, default=None, help="C++ threads (default: the core's default)")
    ap.add_argument("--min-time", type=float, default=0.2, help="seconds per measurement")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "results", "bench_core.md"),
                    help="also write the markdown table here")
    args = ap.parse_args(argv)
    if args.threads:
        _core.set_num_threads(args.threads)
    e = robots.get(args.robot)
    c = e.chain()
    model = e.pinocchio_model()
    data = model.createData()
    tip = model.getFrameId(e.tip)
    rng = np.random.default_rng(0)
    batches = [int(b) for b in args.batches.split(",")]
    rows = []
    for B in batches:
        q = np.ascontiguousarray(c.random_q(B, rng))
        T = c.fk(c.random_q(B, rng))
        fk = per_config_us(lambda: _core.fk(c.w, c.p, c.M, q), B, args.min_time)
        fkj = per_config_us(lambda: _core.fk_jacobian(c.w, c.p, c.M, q), B, args.min_time)
        dls = per_config_us(lambda: _core.dls(c.w, c.p, c.M, c.lower, c.upper, q, T, 1, 0.05, 1.0, 1.0, True), B, args.min_time)
        Q = c.to_pinocchio_q(q)

        def pin_fkj():
            for qq in Q:
                pin.computeJointJacobians(model, data, qq)
                pin.updateFramePlacements(model, data)
                pin.getFrameJacobian(model, data, tip, pin.LOCAL_WORLD_ALIGNED)

        pj = per_config_us(pin_fkj, B, args.min_time)
        rows.append((B, fk, fkj, dls, pj))
    head = "| batch | FK µs/config | FK+Jacobian µs/config | 1 DLS step µs/config | Pinocchio FK+Jacobian (Python loop) µs/config | speed-up FK+J |"
    lines = [head, "|---|---|---|---|---|---|"]
    for B, fk, fkj, dls, pj in rows:
        lines.append(f"| {B} | {fk:.3f} | {fkj:.3f} | {dls:.3f} | {pj:.2f} | {pj / fkj:.0f}x |")
    text = (f"# C++ core speed, {args.robot} ({c.n}-DoF), {platform.processor() or platform.machine()}, "
            f"{_core.get_num_threads()} C++ threads\n\n" + "\n".join(lines) + "\n")
    print(text)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
