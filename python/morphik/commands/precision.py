"""How exact are the returned solutions? The error distribution of `Solver.solve` on reachable targets, and the
cost of batches of unreachable targets beside reachable ones.

For each arm: 1000 FK targets of uniform in-limit configurations, one `solve` call, every error recomputed by
Pinocchio's FK of the returned q; the share within 1e-9 m and 1e-9 rad, the share converged, the largest error
of a converged solution. Then 512 reachable targets against 512 beyond reach and 512 within reach at an
orientation the arm cannot take there (a reachable position, the tool turned by a random rotation), timed
(medians of 3 rounds in which the batches take turns):

    morphik precision                       # the dev set (../shared/robots) and example-robot-data arms
    morphik precision --robots panda,ur5 --targets 200
"""
from __future__ import annotations

import json
import os
from functools import partial
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

from . import Parser, main_of, positive_int

if TYPE_CHECKING:
    from ..solve.solver import IKResult, Solver, SolverOptions

ERD_ARMS = ("panda", "ur5", "kuka_kr6r900sixx", "kinova_jaco2_j2s6s200", "tiago_arm", "baxter_left_arm", "xarm7",
            "talos_torso_left_arm", "unitree_z1", "pr2_left_arm")


def unreachable(solver: "Solver", T: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Targets beyond reach (positions pushed to 1.5-3x the reach) and targets at a reachable position with the tool
    turned by a random rotation that the arm cannot take there: turned targets that an exhaustive uniform search
    (256 seeds, 60 DLS steps each, with restarts) does not solve, as many as `T` (fewer where the arm takes
    almost every orientation)."""
    import pinocchio as pin

    from ..solve.solver import Solver, SolverOptions

    far = T.copy()
    d = rng.normal(size=(len(T), 3))
    far[:, :3, 3] = d / np.linalg.norm(d, axis=1, keepdims=True) * solver.chain.reach * rng.uniform(1.5, 3, (len(T), 1))
    search = Solver(solver.pin_model, tip=solver.tip, base=solver.base, seeds="uniform",
                    options=SolverOptions(restart_share=1.0))
    kept = []
    for _ in range(4):
        turned = np.repeat(T, 2, axis=0)
        for k in range(len(turned)):
            turned[k, :3, :3] = pin.exp3(rng.normal(size=3) * 2.0) @ turned[k, :3, :3]
        r = search.solve(turned, samples=256, polish_steps=60, seed=0)
        kept.extend(turned[~r.converged])
        if len(kept) >= len(T):
            break
    return far, np.array(kept[:len(T)])


def timed(solver: "Solver", batches: dict, rounds: int = 3) -> dict:
    """Median seconds of one `solve` of each batch of targets in `batches` (name -> (B,4,4)), over `rounds`
    rounds in which the batches take turns (after a warm-up): their ratios then share the machine's state."""
    from ..bench.turns import taking_turns

    times, _ = taking_turns({name: partial(solver.solve, B, seed=1) for name, B in batches.items()}, rounds)
    return {name: float(np.median(v)) for name, v in times.items()}


def build_parser(prog: str = "morphik precision") -> Parser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--robots", default=None, help="catalogue names (default: the dev set and ten example-robot-data arms)")
    ap.add_argument("--manifest", default=os.path.join("..", "shared", "robots", "manifest.json"))
    ap.add_argument("--targets", type=positive_int, default=1000, help="reachable targets per arm")
    ap.add_argument("--batch", type=positive_int, default=512, help="targets per timed batch")
    ap.add_argument("--seeds", default="model", choices=("model", "uniform"))
    return ap


def run(a) -> int:
    from .. import robots
    from ..robot.pinocchio import pose_errors
    from ..solve.solver import Solver

    arms = []
    if a.robots:
        arms = [(n, robots.get(n).urdf, robots.get(n).tip, robots.get(n).base) for n in a.robots.split(",")]
    else:
        if os.path.isfile(a.manifest):
            root = os.path.dirname(a.manifest)
            arms += [(e["name"], os.path.join(root, e["urdf"]), e["tip"], e["base"]) for e in json.load(open(a.manifest))]
        arms += [(n, robots.get(n).urdf, robots.get(n).tip, robots.get(n).base) for n in ERD_ARMS]
    print(f"{'robot':24s} {'DoF':>3s} {'exact':>7s} {'conv':>7s} {'max conv ep':>11s} {'max conv eo':>11s} "
          f"{'reach ms':>8s} {'far ms':>8s} {'turn ms':>8s} {'far/r':>6s} {'turn/r':>6s} {'turns':>5s}")
    rows = []
    for name, urdf, tip, base in arms:
        solver = Solver(urdf, tip=tip, base=base, seeds=a.seeds)
        rng = np.random.default_rng(0)
        T = solver.chain.fk(solver.chain.random_q(a.targets, rng))
        r = solver.solve(T, seed=0)
        ep, eo = pose_errors(solver.pin_model, solver.tip, solver.base, r.q, T)
        exact = np.mean((ep < 1e-9) & (eo < 1e-9))
        c = r.converged
        far, turned = unreachable(solver, T[:a.batch], rng)
        batches = {"reach": T[:a.batch], "far": far}
        if len(turned):
            batches["turned"] = turned
        if 0 < len(turned) < len(far):
            batches["reach_as_turned"] = T[:len(turned)]  # a reachable batch as large
        t = timed(solver, batches)
        t_r, t_f = t["reach"], t["far"]
        t_t = t.get("turned", float("nan"))
        t_r2 = t.get("reach_as_turned", t_r)
        rows.append(dict(robot=name, dof=solver.chain.n, exact=exact, converged=float(c.mean()),
                         max_ep=float(ep[c].max()) if c.any() else float("nan"),
                         max_eo=float(eo[c].max()) if c.any() else float("nan"), reach_ms=1e3 * t_r,
                         far_ms=1e3 * t_f, turn_ms=1e3 * t_t, turned=len(turned), far_ratio=t_f / t_r,
                         turn_ratio=t_t / t_r2))
        x = rows[-1]
        print(f"{name:24s} {x['dof']:3d} {100 * exact:6.2f}% {100 * x['converged']:6.2f}% {x['max_ep']:11.2e} "
              f"{x['max_eo']:11.2e} {x['reach_ms']:8.1f} {x['far_ms']:8.1f} {x['turn_ms']:8.1f} "
              f"{x['far_ratio']:6.2f} {x['turn_ratio']:6.2f} {len(turned):5d}", flush=True)
    ex = np.mean([x["exact"] for x in rows])
    print(f"all: {100 * ex:.2f}% of targets within 1e-9 m and 1e-9 rad (by Pinocchio); worst arm "
          f"{100 * min(x['exact'] for x in rows):.2f}%; unreachable/reachable time, worst: "
          f"{max(x['far_ratio'] for x in rows):.2f} (beyond reach), "
          f"{np.nanmax([x['turn_ratio'] for x in rows]):.2f} (turned: the turned targets an exhaustive search does not "
          f"solve, against a reachable batch as large)")
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik precision") -> int:
    return main_of(build_parser, run, argv, prog)
