"""Training benchmarks.

    morphik bench-train train                          # flow samples/s per preset and option (training step)
    morphik bench-train train --presets cpu-xs --draws 1 4 8 --bf16 0 1 --threads 2
    morphik bench-train curve runs/<name>/metrics.jsonl models/<name>.png   # learning curve

(or `python scripts/bench.py train|curve ...`). A training step = online batch (uniform q, capsule filter,
torch FK) + forward + FM/FK loss + backward + AdamW + EMA: `morphik.learn.training.TrainStep`, the step training
runs. "Flow samples" counts (noise, t) draws: targets_per_step * draws per step.
"""
from __future__ import annotations

import argparse
import itertools
import os
import time
from typing import Optional, Sequence

from . import Parser, main_of, nonnegative_int, positive_float, positive_int


def bench_train(a: argparse.Namespace) -> int:
    """Steps, targets and flow samples per second of the training step, per preset and option."""
    import torch

    from .._threads import set_threads
    from ..learn.model import MODEL_PRESETS, ModelConfig, MorphIK
    from ..learn.training import LossConfig, OnlineData, TrainStep, toy_chains

    set_threads(a.threads, core=False)
    if a.zoo:
        from ..robots.zoo import load_zoo
        pool = load_zoo("train").subset(slice(0, a.zoo))
    else:
        pool = toy_chains(512, seed=0)
    data = OnlineData(pool)
    print(f"threads {a.threads}, pool {len(pool)} robots ({'zoo' if a.zoo else 'toy'}), "
          f"{a.targets} targets per step")
    print("| preset | params | time_mode | draws | bf16 | steps/s | targets/s | flow samples/s |")
    print("|---|---|---|---|---|---|---|---|")
    for preset, tm, draws, bf16 in itertools.product(a.presets, a.time_mode, a.draws, a.bf16):
        torch.manual_seed(0)
        model = MorphIK(ModelConfig(**{**MODEL_PRESETS[preset], "time_mode": tm}))
        step = TrainStep(model, loss=LossConfig(), draws=draws, bf16=bool(bf16), optimizer={"lr": 1e-4})
        g = torch.Generator().manual_seed(0)
        n_targets = max(1, a.targets * 4 // draws) if a.equal_samples else a.targets
        k = 0

        def one():
            nonlocal k
            step(data.batch(n_targets, g), g, k)
            k += 1

        for _ in range(a.warmup):
            one()
        t0 = time.perf_counter()
        n = 0
        while time.perf_counter() - t0 < a.seconds:
            one()
            n += 1
        dt = time.perf_counter() - t0
        params = sum(p.numel() for p in model.parameters())
        print(f"| {preset} | {params / 1e6:.2f}M | {tm} | {draws} | {bf16} | {n / dt:.2f} | {n * n_targets / dt:.0f} | "
              f"{n * n_targets * draws / dt:.0f} |", flush=True)
    return 0


def plot_curve(a: argparse.Namespace) -> int:
    """Held-out (and own-pool) best-of-16 median errors vs flow samples seen, with the random-seed level."""
    import json

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(a.metrics) as fh:
        ev = [json.loads(x) for x in fh]
    stages = [r for r in ev if r.get("kind") == "stage"]
    ev = [r for r in ev if r.get("kind") == "eval"]
    x = [r["samples"] / 1e6 for r in ev]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(x, [r["pos_median"] for r in ev], "o-", label="model, held-out")
    ax[0].plot(x, [r["pool_pos_median"] for r in ev], ".--", label="model, current training pool")
    ax[0].plot(x, [r["rand_pos_median"] for r in ev], "k:", label="random seeds, held-out")
    ax[0].set_ylabel("best-of-16 position error, median [% of reach]")
    ax[1].plot(x, [r["ori_median"] for r in ev], "o-", label="model, held-out")
    ax[1].plot(x, [r["rand_ori_median"] for r in ev], "k:", label="random seeds, held-out")
    ax[1].set_ylabel("orientation error of that sample, median [deg]")
    for axis in ax:
        for s in stages:
            sx = next((r["samples"] / 1e6 for r in ev if r["step"] >= s["step"]), None)
            if sx is not None:
                axis.axvline(sx, color="0.8", lw=0.8)
        axis.set_xlabel("flow samples seen [millions]")
        axis.legend(fontsize=8)
        axis.grid(alpha=0.3)
    hours = ev[-1]["wall_s"] / 3600 if ev else 0
    fig.suptitle(f"{os.path.basename(os.path.dirname(a.metrics))}: {hours:.2f} h wall (grey lines: curriculum widens)")
    fig.tight_layout()
    fig.savefig(a.out, dpi=90)
    plt.close(fig)
    print(f"wrote {a.out}")
    return 0


def build_parser(prog: str = "morphik bench-train") -> argparse.ArgumentParser:
    from ..learn.model import MODEL_PRESETS

    ap = Parser(prog=prog, description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="training throughput")
    t.add_argument("--presets", nargs="+", default=["cpu-xs", "cpu-s"], choices=list(MODEL_PRESETS))
    t.add_argument("--draws", nargs="+", type=positive_int, default=[1, 4, 8])
    t.add_argument("--bf16", nargs="+", type=int, choices=(0, 1), default=[0, 1])
    t.add_argument("--time-mode", nargs="+", default=["adaln"], choices=["adaln", "add"])
    t.add_argument("--targets", type=positive_int, default=512, help="targets per step")
    t.add_argument("--equal-samples", action="store_true", help="scale targets so targets*draws = 4*targets")
    t.add_argument("--threads", type=positive_int, default=2)
    t.add_argument("--seconds", type=positive_float, default=6.0)
    t.add_argument("--warmup", type=nonnegative_int, default=2)
    t.add_argument("--zoo", type=nonnegative_int, default=0, help="use the first N zoo training robots instead of toy chains")
    c = sub.add_parser("curve", help="plot a run's held-out learning curve")
    c.add_argument("metrics", help="runs/<name>/metrics.jsonl")
    c.add_argument("out", help="PNG path, e.g. models/<name>.png")
    return ap


def run(a: argparse.Namespace) -> int:
    return bench_train(a) if a.cmd == "train" else plot_curve(a)


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik bench-train") -> int:
    return main_of(build_parser, run, argv, prog)
