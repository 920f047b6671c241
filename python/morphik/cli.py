"""The `morphik` command.

    morphik demo [--robots panda,ur5,...] [--targets 64] [--out morphik-demo.png]
    morphik solve ROBOT [--tip FRAME] [--base FRAME] --xyz X Y Z --quat X Y Z W [--samples N]
    morphik view ROBOT [--tip FRAME] [--base FRAME] [--screenshot FILE.png [--target X Y Z QX QY QZ QW]]
    morphik train|evaluate|compare|bench|bench-train|finetune|dataset-table|distill|sampler-table|real-vs-generated|robots-manifest ...
                                   (`morphik.commands.COMMANDS`; `python scripts/<name>.py` runs the same code)

Bad arguments and errors morphik raises on purpose (`MorphikError`) print one line and exit with status 2.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from typing import Optional, Sequence

import numpy as np

from .commands import (COMMANDS, Parser, UsageError, nonnegative_int, positive_float, positive_int, report_error,
                       run_command)
from .errors import InvalidTarget, MorphikError
from .solve.select import wrapped_distance

DEMO_ROBOTS = ("panda", "ur5", "kinova_jaco2_j2s6s200", "talos_torso_left_arm")
"""Franka Panda (7), UR5 (6), Kinova Jaco2 with continuous joints (6), TALOS torso + left arm (9)."""


def _model(checkpoint: Optional[str]):
    """The shipped model (or `checkpoint`); an untrained tiny model with a warning when none is shipped."""
    from .learn.checkpoint import load_model

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        net, label = load_model(checkpoint)
    for w in caught:
        print(f"morphik: warning: {w.message}", file=sys.stderr)
    return net, label


def pose_from_xyz_quat(xyz: Sequence[float], quat_xyzw: Sequence[float]) -> np.ndarray:
    """A (4,4) pose from a position and a quaternion (x, y, z, w; normalised here)."""
    q = np.asarray(quat_xyzw, dtype=np.float64)
    t = np.asarray(xyz, dtype=np.float64)
    if q.shape != (4,) or t.shape != (3,) or not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
        raise InvalidTarget("--xyz needs 3 finite numbers and --quat 4 (x y z w)")
    nq = np.linalg.norm(q)
    if nq < 1e-9:
        raise InvalidTarget("--quat has zero norm")
    from .robot.poses import quaternion_matrix

    R = quaternion_matrix(q, scalar_first=False)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


# solve -----------------------------------------------------------------------------------------
def cmd_solve(args) -> int:
    import torch

    from .solve.solver import Solver

    T = pose_from_xyz_quat(args.xyz, args.quat)
    from ._threads import threads
    from .solve.solver import SolverOptions

    from .robots.real import resolve

    robot = args.robot or args.urdf
    if not robot:
        raise UsageError("solve needs ROBOT: a URDF path or a catalogue name (e.g. panda)")
    urdf, tip, base = resolve(robot, args.tip, args.base)
    net, label = _model(args.checkpoint)
    # the path itself: Solver reads it with its mimic-joint checks (a missing file is URDFNotFound)
    solver = Solver(urdf, tip=tip, base=base, checkpoint=net, options=SolverOptions(seed=args.seed))
    names = solver.chain.joint_names or [f"j{i}" for i in range(solver.chain.n)]
    with torch.inference_mode(), threads(1):
        t0 = time.perf_counter()
        best = solver.solve(T, samples=args.samples)
        t_best = time.perf_counter() - t0
        ss = solver.sample(T, n=args.explore)
    shapes = ss.distinct(args.threshold)
    keep = others_than(ss.joint_angles[shapes], best.joint_angles[0], args.threshold, shapes)
    keep = keep[np.argsort(ss.position_error[keep] + ss.orientation_error[keep])][: args.max_solutions]
    sols = [dict(joint_angles=best.joint_angles[0].tolist(), q=best.q[0].tolist(),
                 position_error_m=float(best.position_error[0]), orientation_error_rad=float(best.orientation_error[0]),
                 converged=bool(best.converged[0]))]
    for i in keep:
        sols.append(dict(joint_angles=ss.joint_angles[i].tolist(), q=ss.q[i].tolist(),
                         position_error_m=float(ss.position_error[i]),
                         orientation_error_rad=float(ss.orientation_error[i]), converged=True))
    if args.json:
        print(json.dumps(dict(joints=names, model=label, solutions=sols), indent=1))
        return 0 if best.converged[0] else 1
    print(f"{solver.chain.n}-DoF chain {base or solver.pin_model.frames[0].name} -> {tip}: {', '.join(names)}  (model: {label})")
    status = "converged" if best.converged[0] else "NOT converged (best effort)"
    print(f"best of {args.samples or solver.default_samples} ({t_best * 1e3:.1f} ms): {status}, position error "
          f"{best.position_error[0] * 1e3:.4f} mm, orientation error {np.degrees(best.orientation_error[0]):.4f} deg")
    fmt = lambda v: "[" + ", ".join(f"{x:+.5f}" for x in v) + "]"  # noqa: E731
    print(f"  joint angles [rad] {fmt(best.joint_angles[0])}")
    print(f"  pinocchio q        {fmt(best.q[0])}")
    print(f"{len(shapes)} distinct arm shapes (>= {args.threshold} rad apart in a joint, modulo whole turns) of "
          f"{int(ss.converged.sum())} in spec among {len(ss.converged)} samples" +
          (f"; the {len(keep)} most accurate other than the best:" if len(keep) else ""))
    for k, i in enumerate(keep):
        print(f"  {k + 1:3d}: {fmt(ss.joint_angles[i])}  {ss.position_error[i] * 1e3:.4f} mm "
              f"{np.degrees(ss.orientation_error[i]):.4f} deg")
    return 0 if best.converged[0] else 1


def others_than(angles: np.ndarray, best: np.ndarray, threshold: float, idx: np.ndarray) -> np.ndarray:
    """The entries of `idx` whose `angles (K,n)` differ from `best (n,)` by >= `threshold` rad in some joint,
    every joint compared modulo 2 pi (the distinct rule): a list of alternatives holds no copy of the best."""
    d = wrapped_distance(angles, best[None, :], np.ones(best.shape[0], dtype=bool))
    return np.asarray(idx)[d.max(axis=1) >= threshold] if len(idx) else np.asarray(idx, dtype=np.int64)


# demo ------------------------------------------------------------------------------------------
def _figure1(solver, sample_set, target: np.ndarray, path: str, title: str, max_draw: int = 64) -> int:
    """Overlay the link points of the distinct solutions of one pose in 3D (like the paper's Figure 1)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    idx = sample_set.distinct()[:max_draw]
    pts = solver.chain.link_points(sample_set.joint_angles[idx]) if len(idx) else np.zeros((0, solver.chain.n + 1, 3))
    fig = plt.figure(figsize=(7, 7))
    ax = fig.add_subplot(projection="3d")
    cmap = plt.get_cmap("viridis")
    for k, P in enumerate(pts):
        c = cmap(k / max(1, len(pts) - 1))
        ax.plot(P[:, 0], P[:, 1], P[:, 2], "-o", color=c, alpha=0.55, lw=1.6, ms=2.5)
    ax.scatter([0], [0], [0], color="k", s=60, marker="s", label="base")
    ax.scatter(*target[:3, 3], color="r", s=90, marker="*", label="target")
    L = 0.1 * solver.chain.reach
    for j, col in enumerate("rgb"):
        a = target[:3, 3] + L * target[:3, j]
        ax.plot(*np.stack([target[:3, 3], a]).T, color=col, lw=2)
    allp = np.concatenate([pts.reshape(-1, 3), target[None, :3, 3], np.zeros((1, 3))])
    c, r = allp.mean(0), max(np.ptp(allp, axis=0).max() / 2, 1e-3)
    ax.set_xlim(c[0] - r, c[0] + r), ax.set_ylim(c[1] - r, c[1] + r), ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.set_title(title)
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return len(idx)


def cmd_demo(args) -> int:
    import torch
    from tqdm import tqdm

    from . import robots
    from ._threads import set_threads, threads
    from .robot.pinocchio import pose_errors
    from .solve.solver import Solver

    net, label = _model(args.checkpoint)
    names = args.robots.split(",") if args.robots else list(DEMO_ROBOTS)
    rng = np.random.default_rng(args.seed)
    set_threads(args.threads)  # for the whole command
    print(f"morphik demo: {len(names)} robots from example-robot-data, {args.targets} random reachable targets each, "
          f"best of {args.samples or 'the default'} seeds + 3 DLS steps; model: {label}")
    rows, fig = [], None
    for name in tqdm(names, desc="robots", unit="robot", leave=False):
        e = robots.get(name)
        solver = Solver(e.pinocchio_model(), tip=e.tip, base=e.base, checkpoint=net)
        chain = solver.chain
        T = chain.fk(chain.random_q(args.targets, rng))
        with torch.inference_mode():
            solver.solve(T[:1], samples=args.samples)  # warm-up
            t0 = time.perf_counter()
            res = solver.solve(T, samples=args.samples)
            t_batch = (time.perf_counter() - t0) / len(T)
            t1 = []
            with threads(1):
                for X in T[: args.single]:
                    t0 = time.perf_counter()
                    solver.solve(X, samples=args.samples)
                    t1.append(time.perf_counter() - t0)
                sets = [solver.sample(X, n=128) for X in T[: args.distinct_targets]]
        ep, eo = pose_errors(solver.pin_model, e.tip, e.base, res.q, T)  # Pinocchio's own FK of the full model
        ok = (ep < 1e-3) & (eo < np.radians(1)) & chain.within_limits(res.joint_angles, 1e-6)
        distinct = [len(s.distinct()) for s in sets]
        rows.append((name, chain.n, 100 * ok.mean(), 1e3 * np.median(ep), np.degrees(np.median(eo)),
                     1e3 * np.median(t1), 1e3 * t_batch, np.mean(distinct), np.mean([s.converged.sum() for s in sets])))
        if sets and args.figure_robot in (None, name):
            k = int(np.argmax(distinct))  # the pose with the most distinct solutions
            if fig is None or distinct[k] > fig[0]:
                fig = (distinct[k], name, solver, sets[k], T[k])
    head = (f"{'robot':26s} {'DoF':>3s} {'solved':>7s} {'med pos':>9s} {'med ori':>9s} {'1 target':>9s} "
            f"{'batch':>9s} {'distinct':>8s} {'in spec':>8s}")
    print(head)
    print(f"{'':26s} {'':>3s} {'1mm/1°':>7s} {'[mm]':>9s} {'[deg]':>9s} {'[ms]':>9s} {'[ms/tgt]':>9s} {'shapes':>8s} {'/128':>8s}")
    for r in rows:
        print(f"{r[0]:26s} {r[1]:3d} {r[2]:6.1f}% {r[3]:9.2e} {r[4]:9.2e} {r[5]:9.2f} {r[6]:9.3f} {r[7]:8.1f} {r[8]:8.1f}")
    print(f"distinct: arm shapes >= 0.25 rad apart in some joint, whole turns compared modulo 2 pi, among the "
          f"in-spec samples; in spec /128: samples of one sample(n=128) call within 1 mm and 1 deg (means over "
          f"{args.distinct_targets} targets per robot)")
    if fig is not None:
        n, name, solver, ss, X = fig
        drawn = _figure1(solver, ss, X, args.out, f"{name}: {n} distinct arm shapes for one pose (morphik)",
                         max_draw=max(64, n))
        print(f"wrote {args.out}: {drawn} distinct arm shapes of one pose of {name}")
    return 0


# view ------------------------------------------------------------------------------------------
def cmd_view(args) -> int:
    from . import viewer  # numpy only; viser and playwright load when the viewer starts
    from .robots.real import resolve

    urdf, tip, base = resolve(args.robot, args.tip, args.base)  # an unknown robot is reported with or without viser
    viewer.require(screenshot=bool(args.screenshot))
    target = pose_from_xyz_quat(args.target[:3], args.target[3:]) if args.target else None
    from .solve.solver import Solver

    net, label = _model(args.checkpoint)
    solver = Solver(urdf, tip=tip, base=base, checkpoint=net)
    kw = dict(ghosts=args.ghosts, samples=args.samples, seed=args.seed, port=args.port, meshes=not args.capsules)
    if args.screenshot:
        out = viewer.screenshot(solver, args.screenshot, target, width=args.size[0], height=args.size[1], **kw)
        print(f"wrote {args.screenshot}: {args.robot}, best solution {'converged' if out['converged'] else 'NOT converged'}"
              f" ({out['position_error'] * 1e3:.4f} mm, {np.degrees(out['orientation_error']):.4f} deg), "
              f"{out['ghosts_drawn']} ghosts of {out['n_distinct']} distinct solutions (model: {label})")
        return 0
    viewer.view(solver, target, closest=args.closest, host=args.host, **kw)
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="morphik", description="Neural IK for 6- to 9-DoF revolute arms.")
    sub = ap.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="solve random targets on several example-robot-data robots; write a Figure-1 PNG")
    d.add_argument("--robots", default=None, help=f"comma list of catalogue names (default {','.join(DEMO_ROBOTS)})")
    d.add_argument("--targets", type=positive_int, default=64, help="random reachable targets per robot (one batch call)")
    d.add_argument("--single", type=nonnegative_int, default=8, help="single-target calls per robot for the timing")
    d.add_argument("--distinct-targets", type=nonnegative_int, default=4, help="targets per robot for the distinct count (128 samples)")
    d.add_argument("--samples", type=positive_int, default=None, help="seeds per target (default: the solver's, 2 model seeds)")
    d.add_argument("--figure-robot", default=None, help="robot of the PNG (default: the pose with the most distinct solutions)")
    d.add_argument("--out", default="morphik-demo.png", help="PNG path")
    d.add_argument("--checkpoint", default=None)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--threads", type=nonnegative_int, default=1, help="torch and C++ threads (0: their defaults)")
    s = sub.add_parser("solve", help="solve one target pose for a URDF chain and print the solutions")
    s.add_argument("robot", metavar="ROBOT", nargs="?", default=None,
                   help="a URDF path or a catalogue name (e.g. panda), as for `morphik view`")
    s.add_argument("--urdf", default=None, help="the same as ROBOT (the name before 0.4)")
    s.add_argument("--tip", default=None, help="tool frame (needed for a URDF; catalogue names have their own)")
    s.add_argument("--base", default=None, help="base frame (default: the catalogue entry's, or the model's root)")
    s.add_argument("--xyz", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"), help="target position in the base frame")
    s.add_argument("--quat", type=float, nargs=4, required=True, metavar=("X", "Y", "Z", "W"), help="target orientation")
    s.add_argument("--samples", type=positive_int, default=None,
                   help="model samples for the best solution (default: the solver's, 6)")
    s.add_argument("--explore", type=positive_int, default=128, help="samples for the distinct solutions")
    s.add_argument("--max-solutions", type=nonnegative_int, default=10, help="distinct solutions to print")
    s.add_argument("--threshold", type=positive_float, default=0.25, help="distinct: rad apart in at least one joint")
    s.add_argument("--checkpoint", default=None)
    s.add_argument("--seed", type=int, default=None, help="seed of the sampling noise (default: fresh)")
    s.add_argument("--json", action="store_true", help="print JSON")
    v = sub.add_parser("view", help="a 3D viewer in the browser: drag the target, see the solutions (extra: viewer)")
    v.add_argument("robot", metavar="ROBOT", help="a URDF path or a catalogue name (e.g. panda)")
    v.add_argument("--tip", default=None, help="tool frame (default for catalogue names: the entry's)")
    v.add_argument("--base", default=None, help="base frame (default: the entry's, or the model root)")
    v.add_argument("--screenshot", default=None, metavar="FILE.png", help="render one frame in headless Chromium and exit")
    v.add_argument("--target", type=float, nargs=7, default=None, metavar=("X", "Y", "Z", "QX", "QY", "QZ", "QW"),
                   help="first target in the base frame (default: the tip at mid-range joints)")
    v.add_argument("--seed", type=int, default=0, help="sampling seed (a fixed seed gives the same image)")
    v.add_argument("--ghosts", type=int, default=8, help="distinct solutions drawn as ghosts (N)")
    v.add_argument("--samples", type=int, default=128, help="samples per solve")
    v.add_argument("--closest", action="store_true", help='start with "closest to current" on')
    v.add_argument("--capsules", action="store_true", help="draw capsules even where the URDF has meshes")
    v.add_argument("--host", default="127.0.0.1")
    v.add_argument("--port", type=int, default=8080, help="the next free port is used when this one is taken")
    v.add_argument("--size", type=int, nargs=2, default=(1280, 800), metavar=("W", "H"), help="screenshot size")
    v.add_argument("--checkpoint", default=None)
    for name, (_, text) in COMMANDS.items():
        sub.add_parser(name, help=text, add_help=False)
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in COMMANDS:
        return run_command(argv[0], argv[1:])
    try:
        args = build_parser().parse_args(argv)
    except UsageError as e:
        return report_error(e)
    except SystemExit as e:  # --help
        return int(e.code or 0) if not isinstance(e.code, str) else 2
    try:
        return {"demo": cmd_demo, "solve": cmd_solve, "view": cmd_view}[args.command](args)
    except MorphikError as e:
        print(f"morphik: error: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("morphik: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
