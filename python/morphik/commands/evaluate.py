"""The paper's tables for a checkpoint, as markdown under results/ with the paper's numbers beside ours.

    morphik evaluate                          # Tables III, II, V and Figure 5 (default sizes, ~10 min / 2 cores)
    morphik evaluate --raw                    # only Table III's raw columns
    morphik evaluate --tables 3 --robots-per-class 50 --targets 4   # a quick look
    morphik evaluate --targets 64 --real-targets 512 --t2-robots-per-class 200 --t2-poses 256  # paper scale

Table III: best of 16 samples (lowest raw pos/reach + rot [rad]) then 0/1/3/5 DLS steps, position in % of reach
and orientation in degrees (mean / median / p99), random-init rows (16 uniform in-limit configurations, same
selection, same DLS); the acceptance ratio random+3 DLS / ours+3 DLS (bar 3x) is printed last.
Table II: poses x 128 samples, 3 DLS steps; in spec at 1% of reach / 2°, distinct_0.25, std.
Table V: Solver stage times on this machine for batches of 1/8/64/512 poses. Figure 5: per real robot bars.
Paper numbers are in parentheses in every cell. `python scripts/evaluate.py` is the same command.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from typing import Optional, Sequence

from . import Parser, main_of, nonnegative_int, positive_int

TABLES = ("3", "2", "5", "fig5")


def device_name(device: str) -> str:
    """The GPU's name, or the CPU and its torch thread count."""
    import torch

    if device.startswith("cuda") and torch.cuda.is_available():
        return torch.cuda.get_device_name(0)
    return f"{platform.processor() or platform.machine()} CPU, {torch.get_num_threads()} threads"


def write(out: str, name: str, header: str, body: str) -> None:
    """Write `out/name` (header, blank line, body) and print it."""
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, name)
    with open(path, "w") as fh:
        fh.write(header + "\n\n" + body)
    print(f"\n{header}\n\n{body}\n(written to {os.path.relpath(path)})")


def build_parser(prog: str = "morphik evaluate") -> argparse.ArgumentParser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--checkpoint", default=None, help="checkpoint path (default: the shipped model; an untrained tiny model if absent)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--tables", default="3,2,5,fig5", help="comma list of 3, 2, 5, fig5")
    ap.add_argument("--raw", action="store_true", help="only Table III's raw columns (no DLS), results/table3_raw.md")
    ap.add_argument("--robots-per-class", type=positive_int, default=200, help="held-out robots per DoF class (Table III)")
    ap.add_argument("--targets", type=positive_int, default=16, help="targets per held-out robot (Table III)")
    ap.add_argument("--real-targets", type=positive_int, default=64, help="targets per real robot (Table III and Figure 5; paper 512)")
    ap.add_argument("--real", default=None, help="comma list of real robot names (default: the whole catalogue)")
    ap.add_argument("--t2-robots-per-class", type=positive_int, default=25, help="held-out robots per class for Table II (paper 200)")
    ap.add_argument("--t2-real-robots-per-class", type=positive_int, default=None, help="real robots per class for Table II (default all)")
    ap.add_argument("--t2-poses", type=positive_int, default=8, help="poses per robot for Table II (paper 256)")
    ap.add_argument("--t2-samples", type=positive_int, default=128)
    ap.add_argument("--t5-robot", default="panda")
    ap.add_argument("--t5-batches", default="1,8,64,512")
    ap.add_argument("--samples", type=positive_int, default=16, help="best-of-k for Table III")
    ap.add_argument("--select", choices=["pose", "position"], default="pose",
                    help="best-of-k by position/reach + orientation [rad] (default) or by position alone (as check.py)")
    ap.add_argument("--flow-steps", type=positive_int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=nonnegative_int, default=1,
                    help="torch and C++ threads (default 1: torch's thread pool collapses when another process, "
                         "e.g. a training run, holds a core; 0 leaves the defaults)")
    ap.add_argument("--out", default="results", help="folder of the markdown files")
    return ap


def run(args: argparse.Namespace, argv: Optional[Sequence[str]] = None) -> int:
    import numpy as np
    import torch

    from .. import bench as ev
    from .._threads import set_threads
    from . import UsageError

    tables = {t.strip() for t in args.tables.split(",")}
    if not tables <= set(TABLES):
        raise UsageError(f"--tables: unknown {sorted(tables - set(TABLES))}; choose from {', '.join(TABLES)}")
    try:
        batches = [int(b) for b in args.t5_batches.split(",")]
    except ValueError:
        raise UsageError(f"--t5-batches needs a comma list of integers, got {args.t5_batches!r}") from None
    set_threads(args.threads)
    if args.raw:
        tables = {"3"}
    net, label = ev.load_model(args.checkpoint, device=args.device)
    rng = np.random.default_rng(args.seed)
    t_start = time.time()
    argv = sys.argv[1:] if argv is None else argv
    info = (f"model: {label}; device: {device_name(args.device)}; seed {args.seed}; "
            f"command: `{ev.display_command('scripts/evaluate.py', argv)}`")
    print(info)

    held = ev.heldout_set(args.robots_per_class) if ("3" in tables or "2" in tables) else None
    real = ev.real_set(names=args.real.split(",") if args.real else None, progress=True) \
        if (tables & {"3", "2", "fig5"}) else None

    t3_real = None
    if "3" in tables or "fig5" in tables:
        cols = (0,) if args.raw else ev.DLS_COLUMNS
        res = []
        if "3" in tables:
            t0 = time.time()
            res.append(ev.table3(net, held, args.targets, rng, cols, args.samples, args.flow_steps, select=args.select))
            print(f"held-out: {len(held)} robots x {args.targets} targets in {time.time() - t0:.0f} s")
        t0 = time.time()
        t3_real = ev.table3(net, real, args.real_targets, rng, cols, args.samples, args.flow_steps, select=args.select)
        print(f"real: {len(real)} robots x {args.real_targets} targets in {time.time() - t0:.0f} s")
        res.append(t3_real)
        if "3" in tables:
            acc = ev.acceptance_lines(res)
            header = ("# Table III " + ("(raw columns) " if args.raw else "") +
                      f"— best of {args.samples}, ours (paper)\n\n{info}\n\n"
                      f"Held-out: {args.robots_per_class} robots per class x {args.targets} targets; real: "
                      f"{len(real)} robots x {args.real_targets} targets. Position in % of reach, orientation in °. "
                      f"Best of {args.samples} selected by {'position/reach + orientation [rad]' if args.select == 'pose' else 'position'}. "
                      "Random init: 16 uniform in-limit configurations, best of 16, same DLS.\n\n"
                      "Acceptance (random-init mean / ours mean):\n\n" + "\n".join(f"- {a}" for a in acc))
            write(args.out, "table3_raw.md" if args.raw else "table3.md", header, ev.table3_markdown(res, args.raw))
            print("\nACCEPTANCE\n" + "\n".join(acc))

    if "fig5" in tables and t3_real is not None and 1 in t3_real.columns:
        os.makedirs(args.out, exist_ok=True)
        path = ev.figure5(t3_real, os.path.join(args.out, "figure5.png"))
        print(f"Figure 5 written to {os.path.relpath(path)}")

    if "2" in tables:
        t0 = time.time()
        r2 = [ev.table2(net, held.per_class(args.t2_robots_per_class), args.t2_poses, rng, args.t2_samples),
              ev.table2(net, real.per_class(args.t2_real_robots_per_class), args.t2_poses, rng, args.t2_samples)]
        header = (f"# Table II — null space spread, {args.t2_samples} samples per pose, 3 DLS steps, ours (paper)\n\n{info}\n\n"
                  f"In spec: within 1% of reach and 2°; distinct_0.25: greedy count of in-spec samples differing by "
                  f">= 0.25 rad in a joint from every kept one; std: per-joint std of in-spec samples, mean over joints "
                  f"and poses. {args.t2_poses} poses per robot (paper 256). {time.time() - t0:.0f} s.")
        write(args.out, "table2.md", header, ev.table2_markdown(r2))

    if "5" in tables:
        from .. import robots
        from ..solve.solver import Solver, SolverOptions

        e = robots.get(args.t5_robot)
        solver = Solver(e.pinocchio_model(), tip=e.tip, base=e.base, checkpoint=net, device=args.device,
                        options=SolverOptions(flow_steps=args.flow_steps, **ev.PIPELINE_OPTIONS))
        rows = ev.timing(solver, batches, samples=args.samples, rng=rng)
        header = (f"# Table V — inference time by batch ({args.t5_robot}, {args.samples} samples per pose, "
                  f"{args.flow_steps} flow steps, 3 DLS steps)\n\n{info}\n\n"
                  "Stages of `Solver.solve` as the paper's pipeline (model -> DLS -> select; no refinement, restarts "
                  "or final steps); select = the rest of solve() (target mapping, scoring, argmin, Pinocchio q); "
                  "total = a whole solve() call. Medians of repeated runs; batches below 64 poses "
                  f"on one thread, larger ones on {torch.get_num_threads()}.")
        write(args.out, "table5.md", header, ev.timing_markdown(rows, device_name(args.device)))

    print(f"\ndone in {time.time() - t_start:.0f} s")
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik evaluate") -> int:
    return main_of(build_parser, lambda a: run(a, argv), argv, prog)
