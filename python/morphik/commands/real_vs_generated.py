"""`morphik real-vs-generated`: the prior's raw best-of-16 on the dev-set arms against held-out generated robots,
one selection rule and one error definition for both (`morphik.bench.gap`).

    morphik real-vs-generated --checkpoint models/morphik-cpu-fast.pt
"""
from __future__ import annotations

import os
from typing import Optional, Sequence

from . import Parser, main_of


def build_parser(prog: str = "morphik real-vs-generated") -> Parser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--manifest", default=os.path.join("..", "shared", "robots", "manifest.json"))
    ap.add_argument("--checkpoint", default=None, help="default: the shipped model")
    ap.add_argument("--targets", type=int, default=32, help="targets per robot")
    ap.add_argument("--per-class", type=int, default=25, help="held-out generated robots per DoF class")
    ap.add_argument("--out", default=None, help="also write the markdown table here")
    return ap


def run(a) -> int:
    from .._threads import set_threads
    from ..bench.gap import generated_chains, real_chains, compare_groups
    from ..bench.report import markdown_table, print_and_write
    from ..learn.checkpoint import load_checkpoint

    set_threads(1)
    net = load_checkpoint(a.checkpoint)
    res = compare_groups(net, real_chains(a.manifest), generated_chains(a.per_class), a.targets)
    rows = [[k, r["targets"], f"{r['pos_mean']:.2f} / {r['pos_median']:.2f}", f"{r['ori_mean']:.1f}",
             f"{r['within_30deg']:.1%}"] for k, r in res.items()]
    print_and_write(markdown_table(["group", "targets", "raw pos % reach (mean / median)", "raw ori ° (mean)",
                                    "within 30°"], rows), a.out)
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik real-vs-generated") -> int:
    return main_of(build_parser, run, argv, prog)
