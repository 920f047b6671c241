"""The sampler table: seed sources side by side through the same `Solver` pipeline, on real arms.

For each sampler (uniform seeds; the flow model at 1, 2, 4 and 10 Euler steps; the one-step student) and
each robot of a manifest (default: the shared dev set, else the catalogue's example-robot-data arms):

- raw best-of-16: `solve(T, samples=16, polish_steps=0)` (the solver's selection rule), position error in %
  of reach and orientation error in degrees;
- solved: `solve(T)` with default options, one target per call, within 1 mm / 1 deg;
- batch 1: the median wall time of those calls; batch 512: poses/s of one `solve` of 512 targets;
- sample: `sample(T, n=128)` with its default polish: in-spec count and distinct solutions (>= 0.25 rad
  apart in some joint), and its wall time.

Timings are only comparable within one run: pause any training run while this runs.
"""
from __future__ import annotations

import time
from typing import Optional

import numpy as np

__all__ = ["measure", "format_table", "noise_sweep", "polish_sweep", "distinct_bound", "symmetry_sweep"]


def _robots(manifest: Optional[str]):
    """(name, pinocchio model, tip, base) for each robot of a manifest or the catalogue default set."""
    if manifest:
        import pinocchio as pin

        from ..robots.real import read_manifest

        for e in read_manifest(manifest):
            yield e["name"], pin.buildModelFromUrdf(e["urdf"]), e["tip"], e["base"]
    else:
        from .. import robots

        for name in ("ur5", "kinova_jaco2_j2s6s200", "panda", "xarm7", "talos_torso_left_arm"):
            e = robots.get(name)
            yield name, e.pinocchio_model(), e.tip, e.base


def measure(samplers: dict, manifest: Optional[str], targets: int, batch: int, seed: int = 0,
            sample_targets: int = 4) -> dict:
    """Per sampler: a dict of the table's figures, averaged over robots (see the module docstring)."""
    from ..solve.solver import Solver, SolverOptions

    out = {k: {"raw_pos": [], "raw_ori": [], "solved": [], "t1": [], "pps": [], "in_spec": [], "distinct": [],
               "t_sample": [], "distinct7": []} for k in samplers}
    for name, model, tip, base in _robots(manifest):
        rng = np.random.default_rng(seed)
        solvers = {}
        for key, (ckpt, steps, seeds) in samplers.items():
            solvers[key] = Solver(model, tip=tip, base=base, checkpoint=ckpt, seeds=seeds,
                                  options=SolverOptions(flow_steps=steps))
        ch = next(iter(solvers.values())).chain
        T = ch.fk(ch.random_q(targets, rng))
        Tb = ch.fk(ch.random_q(batch, rng))
        reach = ch.reach
        for key, s in solvers.items():
            r = out[key]
            raw = s.solve(T, samples=16, polish_steps=0, seed=seed)
            r["raw_pos"].append(float(np.mean(raw.position_error / reach * 100)))
            r["raw_ori"].append(float(np.degrees(np.mean(raw.orientation_error))))
            s.solve(T[:1])
        t1 = {key: [] for key in solvers}  # single-target calls, samplers interleaved per target
        ok = {key: [] for key in solvers}
        for i in range(targets):
            for key, s in solvers.items():
                t0 = time.perf_counter()
                res = s.solve(T[i])
                t1[key].append(time.perf_counter() - t0)
                ok[key].append(bool(res.converged[0]))
        for key, s in solvers.items():
            r = out[key]
            r["t1"].append(float(np.median(t1[key]) * 1e3))
            r["solved"].append(float(np.mean(ok[key])))
            s.solve(Tb)
            ts = []
            for _ in range(3):
                t0 = time.perf_counter()
                s.solve(Tb)
                ts.append(time.perf_counter() - t0)
            r["pps"].append(batch / float(np.median(ts)))
            ins, dis, tms = [], [], []
            for i in range(min(sample_targets, targets)):
                t0 = time.perf_counter()
                ss = s.sample(T[i], n=128)
                tms.append(time.perf_counter() - t0)
                ins.append(int(ss.converged.sum()))
                dis.append(len(ss.distinct(0.25)))
            r["in_spec"].append(float(np.mean(ins)))
            r["distinct"].append(float(np.mean(dis)))
            r["t_sample"].append(float(np.median(tms) * 1e3))
            if ch.n == 7:
                r["distinct7"].append(float(np.mean(dis)))
    return {k: {m: (float(np.mean(v)) if v else float("nan")) for m, v in r.items()} for k, r in out.items()}


def format_table(res: dict) -> str:
    """Markdown table of `measure`'s figures."""
    from .report import markdown_table

    head = ["sampler", "raw best-of-16 pos % reach", "raw ori °", "solved 1 mm/1°", "batch-1 ms", "batch-512 poses/s",
            "sample(128): in spec", "distinct", "distinct 7-DoF", "ms"]
    return markdown_table(head, [[k, f"{r['raw_pos']:.2f}", f"{r['raw_ori']:.1f}", f"{r['solved']:.1%}", f"{r['t1']:.2f}",
                                  f"{r['pps']:.0f}", f"{r['in_spec']:.1f}", f"{r['distinct']:.1f}", f"{r['distinct7']:.1f}",
                                  f"{r['t_sample']:.2f}"] for k, r in res.items()])


def polish_sweep(manifest: Optional[str], steps=(3, 5, 10, 20), targets: int = 6) -> str:
    """`sample(T, n=128, polish_steps=P)` for model and uniform seeds: in spec, distinct, ms (results/polish_budget.md)."""
    from ..solve.solver import Solver

    rows: dict = {}
    for name, model, tip, base in _robots(manifest):
        S = {k: Solver(model, tip=tip, base=base, seeds=k) for k in ("model", "uniform")}
        ch = S["model"].chain
        T = ch.fk(ch.random_q(targets, np.random.default_rng(0)))
        for P in steps:
            for k, s in S.items():
                s.sample(T[0], n=128, polish_steps=P)
                ins, dis, ts = [], [], []
                for i in range(targets):
                    t0 = time.perf_counter()
                    ss = s.sample(T[i], n=128, polish_steps=P, seed=i)
                    ts.append(time.perf_counter() - t0)
                    ins.append(int(ss.converged.sum()))
                    dis.append(len(ss.distinct()))
                r = rows.setdefault((P, k), {"in": [], "dis": [], "ms": [], "dis7": []})
                r["in"].append(np.mean(ins))
                r["dis"].append(np.mean(dis))
                r["ms"].append(np.median(ts) * 1e3)
                if ch.n == 7:
                    r["dis7"].append(np.mean(dis))
    from .report import markdown_table

    return markdown_table(["polish_steps", "seeds", "in spec / 128", "distinct", "distinct 7-DoF", "median ms per call"],
                          [[P, k, f"{np.mean(r['in']):.1f}", f"{np.mean(r['dis']):.1f}", f"{_mean(r['dis7']):.1f}",
                            f"{np.mean(r['ms']):.2f}"] for (P, k), r in sorted(rows.items())])


def noise_sweep(manifest: Optional[str], scales=(1.0, 1.25, 1.5), targets: int = 6) -> str:
    """The one-step prior's noise scale: sample(128) in spec / distinct and raw best-of-16 (results/noise_scale.md)."""
    from ..solve.solver import Solver, SolverOptions

    res: dict = {}
    for name, model, tip, base in _robots(manifest):
        for sc in scales:
            s = Solver(model, tip=tip, base=base, options=SolverOptions(noise_scale=sc, sample_noise_scale=sc))
            ch = s.chain
            T = ch.fk(ch.random_q(targets, np.random.default_rng(0)))
            xs = [s.sample(T[i], n=128, seed=i) for i in range(targets)]
            raw = s.solve(T, polish_steps=0, seed=0)
            r = res.setdefault(sc, {"in": [], "dis": [], "dis7": [], "raw": []})
            r["in"].append(np.mean([x.converged.sum() for x in xs]))
            d = np.mean([len(x.distinct()) for x in xs])
            r["dis"].append(d)
            if ch.n == 7:
                r["dis7"].append(d)
            r["raw"].append(np.mean(raw.position_error) / ch.reach * 100)
    from .report import markdown_table

    return markdown_table(["noise_scale", "in spec / 128", "distinct", "distinct 7-DoF", "raw best-of-16 pos % reach"],
                          [[sc, f"{np.mean(r['in']):.1f}", f"{np.mean(r['dis']):.1f}", f"{_mean(r['dis7']):.1f}",
                            f"{np.mean(r['raw']):.2f}"] for sc, r in res.items()])


def symmetry_sweep(manifest: Optional[str], targets: int = 6, dofs=(6, 7)) -> str:
    """`sample(T, n=128)` with and without `SolverOptions.sample_symmetries`, model and uniform seeds, the same
    draws: in spec, distinct per DoF and ms per call (results/symmetry.md)."""
    from ..solve.solver import Solver, SolverOptions

    rows: dict = {}
    for name, model, tip, base in _robots(manifest):
        ch = Solver(model, tip=tip, base=base, seeds="uniform").chain
        if ch.n not in dofs:
            continue
        T = ch.fk(ch.random_q(targets, np.random.default_rng(0)))
        for sym in (False, True):
            S = {k: Solver(model, tip=tip, base=base, seeds=k, options=SolverOptions(sample_symmetries=sym))
                 for k in ("model", "uniform")}
            for k, s in S.items():
                s.sample(T[0], n=128)
                ins, dis, ts = [], [], []
                for i in range(targets):
                    t0 = time.perf_counter()
                    ss = s.sample(T[i], n=128, seed=i)
                    ts.append(time.perf_counter() - t0)
                    ins.append(int(ss.converged.sum()))
                    dis.append(len(ss.distinct()))
                r = rows.setdefault((k, sym), {"in": [], "ms": [], 6: [], 7: []})
                r["in"].append(np.mean(ins))
                r["ms"].append(np.median(ts) * 1e3)
                r[ch.n].append(np.mean(dis))
    from .report import markdown_table

    return markdown_table(["seeds", "sample_symmetries", "in spec / 128", "distinct 6-DoF", "distinct 7-DoF",
                           "median ms per call"],
                          [[k, sym, f"{np.mean(r['in']):.1f}", f"{_mean(r[6]):.1f}", f"{_mean(r[7]):.1f}",
                            f"{np.mean(r['ms']):.2f}"] for (k, sym), r in sorted(rows.items())])


def distinct_bound(manifest: Optional[str], n: int = 4096, steps: int = 60, targets: int = 4,
                   dofs=(6, 7)) -> str:
    """How many distinct solutions a pose has at all: `n` uniform seeds polished `steps` DLS steps (far past
    what any sampler spends), counted with the acceptance rule (>= 0.25 rad apart in some joint, continuous
    joints modulo 2 pi), beside one default `sample(T, n=128)` with model seeds (results/distinct_bound.md).
    No sampler can find more distinct solutions per call than the pose has."""
    from ..solve.solver import Solver

    rows = []
    for name, model, tip, base in _robots(manifest):
        uni = Solver(model, tip=tip, base=base, seeds="uniform")
        if uni.chain.n not in dofs:
            continue
        mod = Solver(model, tip=tip, base=base)
        ch = uni.chain
        T = ch.fk(ch.random_q(targets, np.random.default_rng(0)))
        bound = [uni.sample(T[i], n=n, polish_steps=steps, seed=i) for i in range(targets)]
        ours = [mod.sample(T[i], n=128, seed=i) for i in range(targets)]
        rows.append([name, ch.n, f"{np.mean([b.converged.sum() for b in bound]):.0f} / {n}",
                     f"{np.mean([len(b.distinct()) for b in bound]):.1f}",
                     f"{max(len(b.distinct()) for b in bound)}",
                     f"{np.mean([len(x.distinct()) for x in ours]):.1f}"])
    from .report import markdown_table

    return markdown_table(["robot", "DoF", f"in spec (uniform, {steps} steps)", "distinct per pose (mean)",
                           "distinct (max)", "model sample(128) distinct"], rows)


def _mean(values: list) -> float:
    """The mean, NaN for no values (a manifest without 7-DoF arms)."""
    return float(np.mean(values)) if values else float("nan")
