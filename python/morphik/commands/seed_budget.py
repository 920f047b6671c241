"""How many seeds a `solve()` needs, and how many DLS steps each: single-target time and solve rate, and
batch-512 throughput, for each seed source at several (samples, polish steps), on one manifest's arms, each
figure measured in the same run with the solvers interleaved per target (the defaults `solver.MODEL_SAMPLES`,
`UNIFORM_SAMPLES` and `POLISH_STEPS`, shared by both seed sources, come from this table):

    morphik seed-budget --manifest ../shared/robots/manifest.json --out results/seed_budget.md
    morphik seed-budget --configs uniform:16:3,uniform:16:6,model:6:3,model:2:6 --flush-mb 16

`--flush-mb` overwrites a buffer that size before every single-target call, so each starts as cold as a call
between other work does (`check.py speed` interleaves two solvers and TRAC-IK).
"""
from __future__ import annotations

import json
import os
import time
from functools import partial
from typing import Optional, Sequence

import numpy as np

from . import Parser, main_of, positive_int


def build_parser(prog: str = "morphik seed-budget") -> Parser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--manifest", default=os.path.join("..", "shared", "robots", "manifest.json"))
    ap.add_argument("--targets", type=positive_int, default=24, help="single targets per arm")
    ap.add_argument("--configs", default="uniform:16:3,model:16:3,model:8:3,model:6:3,model:4:3",
                    help="comma list of seeds:samples:polish_steps; the first is the reference")
    ap.add_argument("--flush-mb", type=float, default=0.0, help="overwrite this many MB before each single call")
    ap.add_argument("--batch", type=positive_int, default=512)
    ap.add_argument("--batch-every", type=positive_int, default=2, help="time the batch on every k-th arm")
    ap.add_argument("--out", default=None, help="write the tables as markdown here")
    return ap


def run(a) -> int:
    from ..bench.turns import taking_turns
    from ..solve.solver import Solver

    root = os.path.dirname(a.manifest)
    arms = json.load(open(a.manifest))
    configs = [(k, int(s), int(p)) for k, s, p in (c.split(":") for c in a.configs.split(","))]
    junk = np.zeros(int(a.flush_mb * 2 ** 20) // 8)
    t1 = {c: [] for c in configs}
    ok1 = {c: 0 for c in configs}
    thr = {c: [] for c in configs}
    okb = {c: [] for c in configs}
    n = 0
    for i, e in enumerate(arms):
        sv = {k: Solver(os.path.join(root, e["urdf"]), tip=e["tip"], base=e["base"], seeds=k)
              for k in ("model", "uniform")}
        chain = sv["model"].chain
        T = chain.fk(chain.random_q(a.targets, np.random.default_rng(i)))
        for c in configs:
            sv[c[0]].solve(T[:1], samples=c[1], polish_steps=c[2])  # warm-up
        for X in T:
            n += 1
            for c in configs:
                if junk.size:
                    junk += 1.0
                t0 = time.perf_counter()
                r = sv[c[0]].solve(X, samples=c[1], polish_steps=c[2])
                t1[c].append(time.perf_counter() - t0)
                ok1[c] += bool(r.converged[0])
        if i % a.batch_every == 0:
            B = chain.fk(chain.random_q(a.batch, np.random.default_rng(100 + i)))
            tb, first = taking_turns({c: partial(sv[c[0]].solve, B, samples=c[1], polish_steps=c[2])
                                      for c in configs})
            for c in configs:
                okb[c].append(float(first[c].converged.mean()))
                thr[c].append(a.batch / np.median(tb[c]))
        print(f"{e['name']}: done", flush=True)
    u1, ub = np.median(t1[configs[0]]), np.mean(thr[configs[0]])
    lines = [f"| seeds | samples | polish steps | single median ms | single mean ms | solved | median / uniform's | "
             f"batch-{a.batch} poses/s | x uniform | batch solved |", "|---|---|---|---|---|---|---|---|---|---|"]
    for c in configs:
        lines.append(f"| {c[0]} | {c[1]} | {c[2]} | {np.median(t1[c]) * 1e3:.3f} | {np.mean(t1[c]) * 1e3:.3f} | "
                     f"{ok1[c] / n:.1%} | {np.median(t1[c]) / u1:.2f} | {np.mean(thr[c]):,.0f} | "
                     f"{np.mean(thr[c]) / ub:.2f} | {np.mean(okb[c]):.2%} |")
    table = "\n".join(lines)
    print(table)
    if a.out:
        with open(a.out, "w") as f:
            f.write("# Seeds per target of `solve()`: model seeds at several counts beside uniform seeds\n\n")
            f.write(f"`morphik seed-budget --manifest {a.manifest}` ({len(arms)} arms, {a.targets} single targets "
                    f"each, batch {a.batch} on every {a.batch_every}th arm; one run, the solvers interleaved; "
                    f"solved: `converged` of the returned solution, 1 mm / 1 deg).\n\n{table}\n")
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik seed-budget") -> int:
    return main_of(build_parser, run, argv, prog)
