"""The C++ benchmark on the dev set, side by side with the Python path and TRAC-IK (results/cpp.md).

Per robot of the manifest (default: the development manifest, `morphik.robots.real.manifest_path()`), the same FK
targets (configurations uniform within the limits) are solved one per call by:
- C++ `morphik::Solver` with model seeds and with uniform seeds (`cpp/tests/bench.cpp`, built with
  `-DMORPHIK_BUILD_BENCHMARK=ON`; pass its path with `--bench`);
- the Python `morphik.Solver.solve` (model seeds);
- TRAC-IK through pytracik (Speed, 5 ms, epsilon 1e-5, seeded at mid-limits), when installed;
and C++ tracks a path of Gaussian steps of 0.02 rad per joint from the last answer. Every answer is judged by
Pinocchio's FK at 1 mm / 1 degree within the limits. Times are medians per call, one thread.

    morphik bench-cpp --bench build/cpp/cpp/tests/morphik_bench --targets 32   (or python scripts/bench_cpp.py)
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

from typing import Optional, Sequence

import numpy as np

from . import Parser, main_of


def build_parser(prog: str = "morphik bench-cpp") -> argparse.ArgumentParser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--bench", required=True, help="the morphik_bench executable")
    ap.add_argument("--manifest", default=None, help="robot manifest (default: the development manifest)")
    ap.add_argument("--targets", type=int, default=32)
    ap.add_argument("--track-steps", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="also write the table as a markdown file here (default: print only; "
                    "results/cpp.md keeps one section per release, so it is edited by hand)")
    return ap


def run(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    import morphik._core as _core
    from .. import robots
    from ..solve.solver import Solver
    from .compare import Judge, tracik_urdf, wrap_into_limits

    _core.set_num_threads(1)
    try:
        from trac_ik import TracIK
    except ImportError:
        TracIK = None
    path = args.manifest or robots.manifest_path()
    if path is None:
        print("no robot manifest: pass --manifest", file=sys.stderr)
        return 2
    entries = robots.read_manifest(path)
    rng = np.random.default_rng(args.seed)
    rows, lines = [], []
    for e in entries:
        solver = Solver(e["urdf"], e["tip"], base=e["base"])
        chain, model = solver.chain, solver.pin_model
        judge = Judge(model, chain, e["base"], e["tip"])
        q = chain.to_pinocchio_q(chain.random_q(args.targets, rng))
        T = solver.forward(q)
        lines.append(f"robot {e['name']} {e['urdf']} {e['base'] or '-'} {e['tip']} {len(q)}")
        lines += [" ".join(repr(float(x)) for x in row) for row in q]

        def judged(Q):
            ep, eo = judge.errors(Q, T)
            return int(np.sum((ep < 1e-3) & (eo < np.radians(1.0)) & judge.in_limits(chain.from_pinocchio_q(Q))))

        solver.solve(T[0])
        times, Q = [], []
        for X in T:
            t0 = time.perf_counter()
            Q.append(solver.solve(X).q[0])
            times.append(time.perf_counter() - t0)
        row = dict(name=e["name"], n=chain.n, py_ms=1e3 * float(np.median(times)), py_ok=judged(np.array(Q)))
        if TracIK is not None:
            tr = TracIK(e["base"], e["tip"], tracik_urdf(e["urdf"]), timeout=0.005, epsilon=1e-5, solver_type="Speed")
            mid = 0.5 * (chain.lower + chain.upper)
            times, Q = [], []
            for X in T:
                t0 = time.perf_counter()
                sol = tr.ik(X[:3, 3], X[:3, :3], seed_jnt_values=mid)
                times.append(time.perf_counter() - t0)
                Q.append(chain.to_pinocchio_q(wrap_into_limits(chain, sol))[0] if sol is not None else np.full(model.nq, np.nan))
            Qa = np.array(Q)
            ok = ~np.isnan(Qa).any(axis=1)
            row.update(tr_ms=1e3 * float(np.median(times)),
                       tr_ok=judged(np.where(ok[:, None], Qa, chain.to_pinocchio_q(mid)[0])) if ok.any() else 0)
        rows.append(row)
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as fh:
        fh.write("\n".join(lines) + "\n")
    out = subprocess.run([args.bench, fh.name, str(args.track_steps)], capture_output=True, text=True, check=True)
    os.remove(fh.name)
    cpp = {}
    for ln in out.stdout.splitlines():
        p = ln.split()
        if p and p[0] == "result":
            cpp[p[1]] = dict(model_us=float(p[3]), model_ok=int(p[4]), uni_us=float(p[5]), uni_ok=int(p[6]),
                             count=int(p[7]), track_us=float(p[8]), track_ok=int(p[9]), track_n=int(p[10]))
    head = ("| robot | DoF | C++ model seeds [ms] | C++ uniform seeds [ms] | Python path [ms] | TRAC-IK [ms] | "
            "C++ tracking [us] | solved: C++ model / uniform / Python / TRAC-IK | tracked |")
    table = [head, "|" + "---|" * 9]
    tot = dict(m=0, u=0, p=0, t=0, k=0, tr=0, trn=0)
    med = dict(m=[], u=[], p=[], t=[], k=[])
    for r in rows:
        c = cpp[r["name"]]
        n = c["count"]
        tr_ms = f"{r['tr_ms']:.3f}" if "tr_ms" in r else "-"
        tr_ok = f"{r['tr_ok']}" if "tr_ok" in r else "-"
        table.append(f"| {r['name']} | {r['n']} | {c['model_us'] / 1e3:.3f} | {c['uni_us'] / 1e3:.3f} | {r['py_ms']:.3f} | "
                     f"{tr_ms} | {c['track_us']:.1f} | {c['model_ok']} / {c['uni_ok']} / {r['py_ok']} / {tr_ok} of {n} | "
                     f"{c['track_ok']} / {c['track_n']} |")
        tot["m"] += c["model_ok"]
        tot["u"] += c["uni_ok"]
        tot["p"] += r["py_ok"]
        tot["t"] += r.get("tr_ok", 0)
        tot["k"] += n
        tot["tr"] += c["track_ok"]
        tot["trn"] += c["track_n"]
        med["m"].append(c["model_us"] / 1e3)
        med["u"].append(c["uni_us"] / 1e3)
        med["p"].append(r["py_ms"])
        med["k"].append(c["track_us"])
        if "tr_ms" in r:
            med["t"].append(r["tr_ms"])
    pct = lambda a: f"{100.0 * a / max(1, tot['k']):.1f}%"  # noqa: E731
    table.append(f"| **median of robots / total** | | **{np.median(med['m']):.3f}** | {np.median(med['u']):.3f} | "
                 f"{np.median(med['p']):.3f} | {np.median(med['t']):.3f} | **{np.median(med['k']):.1f}** | "
                 f"{pct(tot['m'])} / {pct(tot['u'])} / {pct(tot['p'])} / {pct(tot['t'])} | "
                 f"{100.0 * tot['tr'] / max(1, tot['trn']):.1f}% |" if med["t"] else "")
    text = "\n".join(table)
    print(text)
    if args.out:
        cmd = f"morphik bench-cpp --bench <morphik_bench> --targets {args.targets} --track-steps {args.track_steps}"
        doc = (f"# C++ benchmark: single target and tracking on the dev set\n\n`{cmd}` on this 2-core CPU (one thread, "
               f"the background training run paused), {args.targets} FK targets per robot (uniform within the "
               f"limits), judged by Pinocchio at 1 mm / 1 degree within the limits; tracking: {args.track_steps} "
               f"Gaussian steps of 0.02 rad per joint, q_init the last answer. Medians per call.\n\n{text}\n")
        with open(args.out, "w") as f:
            f.write(doc)
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik bench-cpp") -> int:
    return main_of(build_parser, run, argv, prog)
