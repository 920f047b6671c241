"""`scripts/orientation_diagnosis.py`: each part of the orientation diagnosis as a subcommand that prints its
markdown tables and writes its numbers to `<out>/<part>.json`."""
from __future__ import annotations

import argparse
import json
import os
from typing import Optional

import numpy as np

from ..report import markdown_table

__all__ = ["main"]


def _write(out: str, part: str, data) -> None:
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, f"{part}.json"), "w") as f:
        json.dump(data, f, indent=1)


def _f(x: float, fmt: str = ".1f") -> str:
    return format(x, fmt)


def cmd_metric(a) -> dict:
    from .common import robot_group
    from .metric import PAPER_P99, PAPER_RANDOM, alpha_fit, dls_rows, random_init_rows

    groups = {"erd": robot_group("erd"), "dev": robot_group("dev"), "heldout": robot_group("heldout", a.per_class)}
    per = {"erd": a.targets, "dev": a.targets, "heldout": a.heldout_targets}
    rows = []
    for key, g in groups.items():
        rows += random_init_rows(g, per[key], seed=a.seed)
    print("### Best of 16 without a model: every init and selection rule, both angles (means; medians in brackets)\n")
    print(markdown_table(
        ["group", "init", "selected by", "pos % reach", "full angle deg", "half-angle deg", "p99 full / half deg"],
        [[r["group"], r["init"], r["select"], f"{r['pos_mean']:.1f} [{r['pos_median']:.1f}]",
          f"{r['ori_full_mean']:.1f} [{r['ori_full_median']:.1f}]", f"{r['ori_half_mean']:.1f} [{r['ori_half_median']:.1f}]",
          f"{r['ori_full_p99']:.1f} / {r['ori_half_p99']:.1f}"] for r in rows]))
    print(f"paper, real: {PAPER_RANDOM['real'][0]}, p99 orientation {PAPER_P99['real']} deg; held-out: "
          f"{PAPER_RANDOM['heldout'][0]}, p99 {PAPER_P99['heldout']} deg (pos %, ori deg)\n")
    fits = {}
    for key, paper_key in (("erd", "real"), ("dev", "real"), ("heldout", "heldout")):
        paper = PAPER_RANDOM[paper_key][0]
        fits[key] = alpha_fit(groups[key], per[key], paper, seed=a.seed)
        print(f"### Selection score position + alpha * orientation [rad], uniform init, {groups[key].name} "
              f"(paper {paper_key}: {paper[0]}% / {paper[1]} deg)\n")
        print(markdown_table(["alpha", "pos %", "full deg", "half deg", "distance (full)", "distance (half)"],
                             [[f"{r['alpha']:g}", _f(r["pos_mean"]), _f(r["ori_full_mean"]), _f(r["ori_half_mean"]),
                               _f(r["dist_full"], ".2f"), _f(r["dist_half"], ".2f")] for r in fits[key]]))
    dls = []
    for key, paper_key in (("erd", "real"), ("heldout", "heldout")):
        for rule in ("pose", "position"):
            dls.append(dls_rows(groups[key], per[key], rule, seed=a.seed))
            dls[-1]["paper"] = PAPER_RANDOM[paper_key]
    print("### Random init with its DLS columns (uniform init; the project's DLS; means)\n")
    hd = ["group", "selected by", "angle"] + [f"{'raw' if c == 0 else f'+{c} DLS'} pos % / deg" for c in (0, 1, 3, 5)]
    body = []
    for r in dls:
        for ang in ("full", "half"):
            body.append([r["group"], r["select"], ang] + [f"{p:.1f} / {o:.1f}" for p, o in zip(r["pos_mean"], r[f"ori_{ang}_mean"])])
        body.append([r["group"], "paper", ""] + [f"{p:.1f} / {o:.1f}" for p, o in r["paper"]])
    print(markdown_table(hd, body))
    return {"rows": rows, "alpha_fit": fits, "dls": dls}


def main(argv: Optional[list] = None) -> None:
    """Parse the subcommand and run it (one thread for torch and the C++ core)."""
    ap = argparse.ArgumentParser(prog="orientation_diagnosis", description=__doc__)
    ap.add_argument("--out", default=os.path.join("runs", "orientation"), help="where the JSON numbers go")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--checkpoint", default=None, help="the prior (default: the shipped one)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("metric", help="what the paper's random-init row means")
    m.add_argument("--targets", type=int, default=64, help="targets per real robot")
    m.add_argument("--heldout-targets", type=int, default=16)
    m.add_argument("--per-class", type=int, default=50, help="held-out robots per DoF class")
    a = ap.parse_args(argv)
    from ..._threads import set_threads

    set_threads(1)
    data = {"metric": cmd_metric}[a.cmd](a)
    _write(a.out, a.cmd, {"args": {k: v for k, v in vars(a).items()}, **data})


if __name__ == "__main__":
    main()
