"""C++ core speed for a 7-DoF arm (Franka Panda): µs per configuration for FK, FK+Jacobian and one DLS step at
batch 1, 16 and 1024, beside Pinocchio's FK+Jacobian called from Python in the same run
(`computeJointJacobians` + `updateFramePlacements` + `getFrameJacobian` per configuration).

    morphik bench [--robot panda] [--threads N] [--min-time 0.2]      (or python scripts/bench_core.py ...)
"""
from __future__ import annotations

import argparse
import os
import platform
import time
from typing import Callable, Optional, Sequence

import numpy as np

from . import Parser, main_of, positive_float, positive_int


def per_config_us(fn: Callable[[], object], batch: int, min_time: float) -> float:
    """Median over repeats of fn()'s time / batch, in µs (repeats until min_time seconds are spent)."""
    fn()
    times, t_end = [], time.perf_counter() + min_time
    while time.perf_counter() < t_end or len(times) < 5:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(times)) / batch


def build_parser(prog: str = "morphik bench") -> argparse.ArgumentParser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--batches", default="1,16,1024")
    ap.add_argument("--threads", type=positive_int, default=None, help="C++ threads (default: the core's default)")
    ap.add_argument("--min-time", type=positive_float, default=0.2, help="seconds per measurement")
    ap.add_argument("--out", default=os.path.join("results", "bench_core.md"),
                    help="also write the markdown table here ('' to skip)")
    return ap


def run(args: argparse.Namespace) -> int:
    import pinocchio as pin

    import morphik._core as _core
    from .. import robots
    from ..robot.chain import DEFAULT_DAMPING
    from . import UsageError

    try:
        batches = [int(b) for b in args.batches.split(",")]
    except ValueError:
        raise UsageError(f"--batches needs a comma list of integers, got {args.batches!r}") from None
    if args.threads:
        _core.set_num_threads(args.threads)
    e = robots.get(args.robot)
    c = e.chain()
    model = e.pinocchio_model()
    data = model.createData()
    tip = model.getFrameId(e.tip)
    rng = np.random.default_rng(0)
    rows = []
    for B in batches:
        q = np.ascontiguousarray(c.random_q(B, rng))
        T = c.fk(c.random_q(B, rng))
        fk = per_config_us(lambda: _core.fk(c.w, c.p, c.M, q), B, args.min_time)
        fkj = per_config_us(lambda: _core.fk_jacobian(c.w, c.p, c.M, q), B, args.min_time)
        dls = per_config_us(lambda: _core.dls(c.w, c.p, c.M, c.lower, c.upper, q, T, 1, DEFAULT_DAMPING, 1.0, 1.0, True),
                            B, args.min_time)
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


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik bench") -> int:
    return main_of(build_parser, run, argv, prog)
