"""The paper's Table I (dataset metrics) for the zoo's training robots and the real-robot catalogue,
with the paper's values beside ours and the capsule model's rejection rate of uniform configurations.

    morphik dataset-table                    # the first 20,000 training robots per class (~1 min on 2 cores)
    morphik dataset-table --sample 0         # all 99,800 training robots per class (~5 CPU-minutes)
    morphik dataset-table --no-real          # synthetic classes only

Definitions (longest link, reach, manipulability, Pieper triples) are those of `morphik.robots.metrics`.
`python scripts/dataset_table.py` is the same command.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from typing import Optional, Sequence

import numpy as np

from ..robots import metrics, zoo
from ..bench.report import paper_tables_path
from . import Parser, main_of, nonnegative_int, positive_int

GAP = 0.20
COLUMNS = ["joint range (rad)", "longest link", "manipulability ×1e-3", "condition number", "3 parallel", "3 meeting"]


def load_paper(path: str) -> dict:
    """The paper's Table I keyed like ours ("synthetic_6dof", "real_7dof", ...), or {} when not found."""
    try:
        with open(path) as f:
            return json.load(f)["table1_dataset"]
    except (OSError, KeyError, ValueError):
        return {}


def ours_cells(m: metrics.DatasetMetrics) -> dict:
    s = metrics.Summary
    man = s(m.manipulability.median * 1e3, m.manipulability.p5 * 1e3, m.manipulability.p95 * 1e3)
    return {"robots": m.robots, "joint range (rad)": m.joint_range, "longest link": m.longest_link,
            "manipulability ×1e-3": man, "condition number": m.condition_number,
            "3 parallel": m.three_parallel_pct, "3 meeting": m.three_meeting_pct}


def paper_cells(p: dict) -> dict:
    def s(key):
        return metrics.Summary(p[key]["median"], p[key]["p5"], p[key]["p95"])

    return {"robots": p["robots"], "joint range (rad)": s("joint_range_rad"), "longest link": s("longest_link_m"),
            "manipulability ×1e-3": s("manipulability_x1e3"), "condition number": s("condition_number"),
            "3 parallel": p["three_parallel_pct"], "3 meeting": p["three_meeting_pct"]}


def fmt(v) -> str:
    if isinstance(v, metrics.Summary):
        return v.format()
    if isinstance(v, float):
        return f"{v:.0f}%"
    return str(v)


def gaps(label: str, ours: dict, paper: dict) -> list[str]:
    """Columns where our median (or share) is more than GAP away from the paper's, relative to the paper's."""
    out = []
    for col in COLUMNS:
        a, b = ours[col], paper[col]
        a, b = (a.median, b.median) if isinstance(a, metrics.Summary) else (a, b)
        if b and abs(a - b) / abs(b) > GAP:
            out.append(f"{label} {col}: ours {a:.3g} vs paper {b:.3g} ({(a - b) / b * 100:+.0f}%)")
    return out


CHUNK = 2000


def _synthetic_chunk(task: tuple) -> tuple[list, int, int]:
    """Per-robot metrics and collision counts of zoo robots `start .. start+count-1` of class `dof`."""
    dof, start, count, seed, n_configs, collision_samples = task
    chains = zoo.generate(dof, count, seed=seed, start=start)
    rng = np.random.default_rng([seed, dof, start])
    rows = [metrics.robot_metrics(c, rng, n_configs) for c in chains]
    hits = 0
    for c in chains:
        hits += int(np.count_nonzero(c.self_collision(c.random_q(collision_samples, rng))[0])) if collision_samples else 0
    return rows, hits, count * collision_samples


def synthetic_metrics(dof: int, sample: int, seed: int, n_configs: int, collision_samples: int, pool) -> metrics.DatasetMetrics:
    """Table I's row for the first `sample` training robots of class `dof` (all 99,800 with sample 0):
    the zoo's indices from HELDOUT_PER_CLASS on, exactly the robots of `zoo.load_zoo("train")`."""
    n_train = zoo.DEFAULT_PER_CLASS - zoo.HELDOUT_PER_CLASS
    count = n_train if sample <= 0 else min(sample, n_train)
    first = zoo.HELDOUT_PER_CLASS
    tasks = [(dof, s, min(CHUNK, first + count - s), seed, n_configs, collision_samples)
             for s in range(first, first + count, CHUNK)]
    rows, hits, total = [], 0, 0
    for r, h, t in (pool.imap(_synthetic_chunk, tasks) if pool else map(_synthetic_chunk, tasks)):
        rows += r
        hits += h
        total += t
    return metrics.summarize(rows, 100.0 * hits / total if total else None)


def real_classes() -> dict:
    """{dof: [Chain]} of the real-robot catalogue, or {} (with a notice) when it is not available."""
    try:
        from .. import robots
        entries = robots.catalogue()
    except Exception as exc:  # noqa: BLE001 -- the catalogue is optional here
        print(f"(real robots skipped: {type(exc).__name__}: {exc})", file=sys.stderr)
        return {}
    out: dict = {}
    for e in entries:
        try:
            c = e.chain() if callable(e.chain) else e.chain
        except Exception as exc:  # noqa: BLE001
            print(f"(real robot {e.name} skipped: {type(exc).__name__}: {exc})", file=sys.stderr)
            continue
        out.setdefault(int(e.dof), []).append(c)
    return out


def build_parser(prog: str = "morphik dataset-table") -> argparse.ArgumentParser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--sample", type=nonnegative_int, default=20_000,
                    help="synthetic training robots per class, the first ones (0: all 99,800)")
    ap.add_argument("--configs", type=positive_int, default=metrics.N_CONFIGS, help="random configurations per robot")
    ap.add_argument("--collision-samples", type=nonnegative_int, default=64, help="configurations per robot for the rejection rate")
    ap.add_argument("--seed", type=int, default=0, help="zoo seed")
    ap.add_argument("--no-real", action="store_true", help="skip the real-robot catalogue")
    ap.add_argument("--paper", default=str(paper_tables_path() or ""), help="the paper's tables.json")
    ap.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1, help="worker processes for the synthetic classes")
    return ap


def run(args: argparse.Namespace) -> int:
    t0 = time.time()
    paper = load_paper(args.paper)
    rows, notes = [], []
    classes = [("synthetic", d, None) for d in zoo.DOFS]
    if not args.no_real:
        real = real_classes()
        classes += [("real", d, real[d]) for d in zoo.DOFS if d in real]
    pool = multiprocessing.get_context("spawn").Pool(args.jobs) if args.jobs > 1 else None
    for kind, dof, chains in classes:
        t = time.time()
        if chains is None:
            m = synthetic_metrics(dof, args.sample, args.seed, args.configs, args.collision_samples, pool)
        else:
            m = metrics.dataset_metrics(chains, np.random.default_rng([args.seed, dof, 1]),
                                        n_configs=args.configs, collision_samples=args.collision_samples)
        label = f"{'' if kind == 'synthetic' else 'real '}{dof}-DoF"
        ours = ours_cells(m)
        rows.append((label, "ours", ours, "—" if m.collision_pct is None else f"{m.collision_pct:.1f}%"))
        key = f"{kind}_{dof}dof"
        if key in paper:
            pc = paper_cells(paper[key])
            rows.append((label, "paper", pc, "—"))
            notes += gaps(label, ours, pc)
        print(f"({label}: {m.robots} robots in {time.time() - t:.0f} s)", file=sys.stderr)

    if pool:
        pool.close()
        pool.join()
    head = ["", "", "robots"] + COLUMNS + ["collisions rejected"]
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join(["---"] * 2 + ["---:"] * (len(head) - 2)) + "|")
    for label, who, cells, col in rows:
        print("| " + " | ".join([label, who, fmt(cells["robots"])] + [fmt(cells[c]) for c in COLUMNS] + [col]) + " |")
    print()
    print("Values are median [5th, 95th percentile]; manipulability and condition number per robot are medians over "
          f"{args.configs} uniform configurations; 'collisions rejected' is the share of {args.collision_samples} uniform "
          "configurations per robot that the capsule model rejects.")
    if notes:
        print(f"\nGaps over {GAP:.0%} against the paper (medians / shares):")
        for line in notes:
            print(f"- {line}")
    print(f"\n({time.time() - t0:.0f} s)")
    return 0



def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik dataset-table") -> int:
    return main_of(build_parser, run, argv, prog)
