"""morphik, TRAC-IK and random-restart DLS side by side, one run, the same real robots and the same targets.

    morphik compare                                  # the real catalogue, 512 targets per robot
    morphik compare --robots panda,ur5 --batch 64 --targets 8    # a quick look

Targets are FK of configurations uniform within the limits. Every solution is judged with Pinocchio's FK of the
full model (tip relative to base) and the joint limits; solve rates at (1 mm, 1°), (0.1 mm, 0.1°) and 1e-5
(m, rad) over the `--batch` targets of every robot.

- morphik: `Solver.solve` (16 samples, 3 DLS steps, refinement of failing targets: the defaults).
- TRAC-IK (pytracik): Speed mode, 5 ms timeout, epsilon 1e-5, seeded at mid-limits, on the URDF's base->tip chain.
- random DLS: the same Solver pipeline (16 seeds, 3 DLS steps, the same refinement) with seeds uniform within
  the limits instead of the model's (`Solver(..., seeds="uniform")`): the same sample budget.
Timing: per target at batch 1 (`--targets` single calls per robot: mean and p95) and per target at batch
`--batch` (one call; TRAC-IK has no batch mode, so its `--batch` sequential calls). Distinct solutions: for
`--distinct-targets` targets per robot, the budget is morphik's time for `Solver.sample(n=128)`; every method
collects in-spec (1 mm / 1°, within limits) solutions until the budget is spent (TRAC-IK: restarts from uniform
random seeds; random DLS: batches of 32 random seeds), counted with the paper's distinct_0.25 rule.
`python scripts/compare.py` is the same command.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from typing import Optional, Sequence

import numpy as np

from . import Parser, main_of, nonnegative_int, positive_float, positive_int

LEVELS = [("1 mm, 1°", 1e-3, np.radians(1.0)), ("0.1 mm, 0.1°", 1e-4, np.radians(0.1)), ("1e-5", 1e-5, 1e-5)]


class Judge:
    """Pinocchio FK of the full model: errors of Pinocchio configurations, tip relative to base."""

    def __init__(self, model, chain, base, tip):
        self.model, self.data, self.chain = model, model.createData(), chain
        self.base = model.getFrameId(base) if base else None
        self.tip = model.getFrameId(tip)

    def errors(self, Q, T):
        """Position [m] and orientation [rad] errors `(K,)` of Pinocchio configurations `Q (K,nq)` against `T (K,4,4)`."""
        import pinocchio as pin

        ep, eo = np.empty(len(Q)), np.empty(len(Q))
        for k, q in enumerate(Q):
            pin.framesForwardKinematics(self.model, self.data, q)
            X = self.data.oMf[self.tip] if self.base is None else self.data.oMf[self.base].actInv(self.data.oMf[self.tip])
            ep[k] = np.linalg.norm(X.translation - T[k][:3, 3])
            eo[k] = np.linalg.norm(pin.log3(X.rotation.T @ T[k][:3, :3]))
        return ep, eo

    def in_limits(self, angles):
        """Whether each row of joint angles lies within the chain's limits (1e-6 rad slack)."""
        return self.chain.within_limits(angles, tol=1e-6)


def tracik_urdf(path, cache={}):
    """pytracik reads every joint limit as 0 when a joint has a `<safety_controller>` tag (Panda, TIAGo, ...):
    give it a copy without those tags (the hard `<limit>`s are unchanged)."""
    import re
    import tempfile

    if path not in cache:
        with open(path) as fh:
            text = fh.read()
        if "<safety_controller" not in text:
            cache[path] = path
        else:
            fh = tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False)
            fh.write(re.sub(r"<safety_controller[^>]*/>", "", text))
            fh.close()
            cache[path] = fh.name
    return cache[path]


def wrap_into_limits(chain, th):
    """TRAC-IK angles of continuous joints may leave (-pi, pi]: shift by turns into the chain's limits."""
    th = np.array(th, dtype=np.float64)
    lo, hi = chain.lower, chain.upper
    k = np.ceil((lo - th) / (2 * np.pi))
    shifted = th + 2 * np.pi * np.maximum(k, 0)
    k2 = np.ceil((shifted - hi) / (2 * np.pi))
    shifted = shifted - 2 * np.pi * np.maximum(k2, 0)
    return np.where((shifted >= lo - 1e-9) & (shifted <= hi + 1e-9), shifted, th)


def solved_levels(ep, eo, ok_limits):
    """Per accuracy level of `LEVELS`, which solutions reach it within the limits."""
    return [(ep < p) & (eo < o) & ok_limits for _, p, o in LEVELS]


def build_parser(prog: str = "morphik compare") -> argparse.ArgumentParser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--robots", default=None, help="comma list of catalogue names (default: all)")
    ap.add_argument("--per-class", type=positive_int, default=None, help="at most this many robots per DoF class")
    ap.add_argument("--targets", type=positive_int, default=16, help="single-target calls per robot (batch-1 timing)")
    ap.add_argument("--batch", type=positive_int, default=512, help="targets per robot in one batch call (solve rates)")
    ap.add_argument("--distinct-targets", type=nonnegative_int, default=2, help="targets per robot for the distinct count")
    ap.add_argument("--samples", type=positive_int, default=16)
    ap.add_argument("--track-steps", type=nonnegative_int, default=16,
                    help="tracking: targets along a path of small joint steps per robot, solved from the previous solution")
    ap.add_argument("--tracik-timeout", type=positive_float, default=0.005)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--single-threads", type=nonnegative_int, default=1, help="threads for single-target calls (0: leave as is)")
    ap.add_argument("--threads", type=nonnegative_int, default=1, help="threads for batch calls (default 1; 0 leaves the defaults)")
    ap.add_argument("--out", default=os.path.join("results", "compare.md"))
    return ap


def run(args: argparse.Namespace, argv: Optional[Sequence[str]] = None) -> int:
    import torch
    from tqdm import tqdm

    from .. import bench as ev
    from .. import robots
    from .._threads import set_threads, threads
    from ..solve.solver import Solver, distinct_solutions

    set_threads(args.threads)
    try:
        from trac_ik import TracIK
    except ImportError:
        TracIK = None
        print("pytracik is not installed: TRAC-IK rows are skipped")
    net, label = ev.load_model(args.checkpoint)
    rng = np.random.default_rng(args.seed)
    entries = [robots.get(n) for n in args.robots.split(",")] if args.robots else robots.catalogue()
    if args.per_class:
        entries = [e for d in ev.DOFS for e in [x for x in entries if x.dof == d][:args.per_class]]
    methods = ["morphik", "TRAC-IK", "random DLS"] if TracIK else ["morphik", "random DLS"]
    acc = {m: dict(solved=[[] for _ in LEVELS], t1=[], tb=[], distinct=[], n_sol=[], track_t=[], track_ok=[])
           for m in methods}
    ratios, skipped, notes = [], [], []
    t_start = time.time()
    for e in tqdm(entries, desc="robots", unit="robot"):
        model = e.pinocchio_model()
        try:
            ours = Solver(model, tip=e.tip, base=e.base, checkpoint=net)
            rand = Solver(model, tip=e.tip, base=e.base, seeds="uniform")
            tr = TracIK(e.base, e.tip, tracik_urdf(e.urdf), timeout=args.tracik_timeout, epsilon=1e-5,
                        solver_type="Speed") if TracIK else None
            if tr is not None and tr.dof != ours.chain.n:
                raise RuntimeError(f"TRAC-IK chain has {tr.dof} joints, ours {ours.chain.n}")
            if tr is not None:  # bounded joints must carry the same limits
                lo, hi = tr.joint_limits
                c = ours.chain
                bounded = ~c.pinocchio_map.continuous
                if np.abs(lo[bounded] - c.lower[bounded]).max(initial=0) > 1e-5 or np.abs(hi[bounded] - c.upper[bounded]).max(initial=0) > 1e-5:
                    notes.append(f"{e.name}: TRAC-IK limits differ from the model's")
        except Exception as exc:  # noqa: BLE001
            skipped.append(f"{e.name}: {type(exc).__name__}: {exc}"[:160])
            continue
        chain = ours.chain
        judge = Judge(model, chain, e.base, e.tip)
        mid = 0.5 * (chain.lower + chain.upper)
        T = chain.fk(chain.random_q(args.batch, rng))
        T1 = T[: args.targets]

        def run_tracik(Ts, seeds=None):
            out, times = [], []
            for k, X in enumerate(Ts):
                t0 = time.perf_counter()
                q = tr.ik(X[:3, 3], X[:3, :3], seed_jnt_values=mid if seeds is None else seeds[k])
                times.append(time.perf_counter() - t0)
                out.append(None if q is None else wrap_into_limits(chain, q))
            return out, np.array(times)

        # batch-1 timing
        with torch.inference_mode(), threads(args.single_threads):
            ours.solve(T1[:1]), rand.solve(T1[:1])  # warm-up
            for name, s in (("morphik", ours), ("random DLS", rand)):
                for X in T1:
                    t0 = time.perf_counter()
                    s.solve(X, samples=args.samples)
                    acc[name]["t1"].append(time.perf_counter() - t0)
        if tr is not None:
            acc["TRAC-IK"]["t1"] += list(run_tracik(T1)[1])
        # tracking: a path of small joint steps (0.02 rad rms per joint), each target solved from the last solution
        if args.track_steps:
            q = chain.random_q(1, rng)[0]
            path = [q]
            for _ in range(args.track_steps):
                q = np.clip(q + rng.normal(0, 0.02, chain.n), chain.lower, chain.upper)
                path.append(q)
            Tp = chain.fk(np.array(path))
            with torch.inference_mode(), threads(args.single_threads):
                prev = chain.to_pinocchio_q(path[0])[0]
                for X in Tp[1:]:
                    t0 = time.perf_counter()
                    res = ours.solve(X, samples=args.samples, q_init=prev)
                    acc["morphik"]["track_t"].append(time.perf_counter() - t0)
                    ep, eo = judge.errors(res.q, X[None])
                    ok = bool(ep[0] < 1e-3 and eo[0] < np.radians(1))
                    acc["morphik"]["track_ok"].append(ok)
                    prev = res.q[0]
            if tr is not None:
                prev = path[0]
                for X in Tp[1:]:
                    t0 = time.perf_counter()
                    q = tr.ik(X[:3, 3], X[:3, :3], seed_jnt_values=prev)
                    acc["TRAC-IK"]["track_t"].append(time.perf_counter() - t0)
                    ok = q is not None
                    if ok:
                        q = wrap_into_limits(chain, q)
                        ep, eo = judge.errors(chain.to_pinocchio_q(q), X[None])
                        ok = bool(ep[0] < 1e-3 and eo[0] < np.radians(1))
                        prev = q
                    acc["TRAC-IK"]["track_ok"].append(ok)
        # batch call: solve rates and per-target time
        per_robot_t = {}
        with torch.inference_mode():
            for name, s in (("morphik", ours), ("random DLS", rand)):
                t0 = time.perf_counter()
                res = s.solve(T, samples=args.samples)
                per_robot_t[name] = (time.perf_counter() - t0) / len(T)
                ep, eo = judge.errors(res.q, T)
                for k, m in enumerate(solved_levels(ep, eo, judge.in_limits(res.joint_angles))):
                    acc[name]["solved"][k].append(m)
        if tr is not None:
            sol, times = run_tracik(T)
            per_robot_t["TRAC-IK"] = times.mean()
            ok = np.array([q is not None for q in sol])
            th = np.array([q if q is not None else mid for q in sol])
            ep, eo = judge.errors(chain.to_pinocchio_q(th), T)
            ep[~ok], eo[~ok] = np.inf, np.inf
            for k, m in enumerate(solved_levels(ep, eo, judge.in_limits(th))):
                acc["TRAC-IK"]["solved"][k].append(m)
        for name, t in per_robot_t.items():
            acc[name]["tb"].append(t)
        if tr is not None:
            ratios.append(np.median(acc["morphik"]["t1"][-len(T1):]) / np.median(acc["TRAC-IK"]["t1"][-len(T1):]))
        # distinct solutions within morphik's sample(128) time
        for X in T[: args.distinct_targets]:
            with torch.inference_mode(), threads(args.single_threads):
                t0 = time.perf_counter()
                ss = ours.sample(X, n=128)
                budget = time.perf_counter() - t0
            ok = ss.converged & judge.in_limits(ss.joint_angles)
            ep, eo = judge.errors(ss.q[ok], np.repeat(X[None], ok.sum(), 0))
            good = ss.joint_angles[ok][(ep < 1e-3) & (eo < np.radians(1))]
            acc["morphik"]["distinct"].append(len(distinct_solutions(good)))
            acc["morphik"]["n_sol"].append(len(good))
            # random DLS: batches of 32 random seeds until the budget is spent
            sols, t0 = [], time.perf_counter()
            with torch.inference_mode(), threads(args.single_threads):
                while time.perf_counter() - t0 < budget:
                    rs = rand.sample(X, n=32)
                    if time.perf_counter() - t0 > budget:
                        break
                    m = rs.converged & judge.in_limits(rs.joint_angles)
                    sols.append(rs.joint_angles[m])
            good = np.concatenate(sols) if sols else np.zeros((0, chain.n))
            acc["random DLS"]["distinct"].append(len(distinct_solutions(good)))
            acc["random DLS"]["n_sol"].append(len(good))
            if tr is not None:
                sols, t0 = [], time.perf_counter()
                while time.perf_counter() - t0 < budget:
                    q = tr.ik(X[:3, 3], X[:3, :3], seed_jnt_values=chain.random_q(1, rng)[0])
                    if time.perf_counter() - t0 > budget:
                        break
                    if q is not None:
                        sols.append(wrap_into_limits(chain, q))
                good = np.array(sols).reshape(-1, chain.n)
                if len(good):
                    ep, eo = judge.errors(chain.to_pinocchio_q(good), np.repeat(X[None], len(good), 0))
                    good = good[(ep < 1e-3) & (eo < np.radians(1)) & judge.in_limits(good)]
                acc["TRAC-IK"]["distinct"].append(len(distinct_solutions(good)))
                acc["TRAC-IK"]["n_sol"].append(len(good))

    n_rob = len(entries) - len(skipped)
    head = ["method"] + [f"solved {lab}" for lab, _, _ in LEVELS] + [
        "batch 1: mean ms / target", "batch 1: p95 ms", f"batch {args.batch}: mean ms / target",
        f"batch {args.batch}: p95 ms / target (over robots)", "distinct_0.25 / target (same time)", "in-spec solutions / target (same time)"]
    rows = []
    for m in methods:
        a = acc[m]
        rates = [f"{100 * np.mean(np.concatenate(a['solved'][k])):.2f}%" if a["solved"][k] else "-" for k in range(len(LEVELS))]
        t1, tb = np.array(a["t1"]) * 1e3, np.array(a["tb"]) * 1e3
        rows.append([m] + rates + [f"{t1.mean():.2f}", f"{np.percentile(t1, 95):.2f}", f"{tb.mean():.3f}",
                                   f"{np.percentile(tb, 95):.3f}", f"{np.mean(a['distinct']):.1f}", f"{np.mean(a['n_sol']):.1f}"])
    ratio = float(np.median(ratios)) if ratios else float("nan")
    mean_ratio = (np.mean(acc["morphik"]["t1"]) / np.mean(acc["TRAC-IK"]["t1"])) if TracIK else float("nan")
    cpu = f"{platform.processor() or platform.machine()} CPU, {torch.get_num_threads()} threads"
    cmd = ev.display_command("scripts/compare.py", sys.argv[1:] if argv is None else argv)
    text = (f"# morphik vs TRAC-IK vs random-restart DLS\n\nmodel: {label}; {cpu}; command: `{cmd}`\n\n"
            f"{n_rob} real robots ({', '.join(str(sum(e.dof == d for e in entries)) + ' x ' + str(d) + '-DoF' for d in ev.DOFS)}), "
            f"{args.batch} random reachable targets each (solve rates), {args.targets} single-target calls each (batch 1), "
            f"{args.distinct_targets} targets each for the distinct count (budget: morphik's `sample(n=128)` time). "
            f"Single-target calls and the distinct runs on {args.single_threads or torch.get_num_threads()} thread(s), batch calls on {torch.get_num_threads()}. "
            f"Judged with Pinocchio FK of the full model and the joint limits.\n\n"
            + ev.markdown_table(head, rows) +
            f"\nSingle-target time ratio morphik / TRAC-IK: median over robots of the per-robot median {ratio:.2f}; "
            f"ratio of means {mean_ratio:.2f} (aim <= 1). {time.time() - t_start:.0f} s.\n")
    if args.track_steps:
        trows = [[m, f"{100 * np.mean(acc[m]['track_ok']):.1f}%", f"{1e3 * np.median(acc[m]['track_t']):.3f}",
                  f"{1e3 * np.percentile(acc[m]['track_t'], 95):.3f}"] for m in methods if acc[m]["track_t"]]
        text += ("\n## Tracking\n\nEach robot: a path of " f"{args.track_steps}" " small joint steps (0.02 rad rms per "
                 "joint); morphik solves each target with `q_init` = its previous solution, TRAC-IK with `qinit` "
                 "= its previous solution.\n\n" + ev.markdown_table(["method", "solved 1 mm / 1°", "median ms", "p95 ms"], trows))
    if skipped:
        text += "\nSkipped: " + "; ".join(skipped) + "\n"
    if notes:
        text += "\nNotes: " + "; ".join(notes) + "\n"
    text += ("\nTRAC-IK gets each URDF without `<safety_controller>` tags: with them pytracik reads every joint "
             "limit as 0 (Panda, TIAGo), and fails from mid-limit seeds.\n")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        fh.write(text)
    print("\n" + text + f"(written to {os.path.relpath(args.out)})")
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik compare") -> int:
    return main_of(build_parser, lambda a: run(a, argv), argv, prog)
