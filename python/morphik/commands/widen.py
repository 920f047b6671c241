"""Widen a one-step student export's head MLPs without changing its outputs (`morphik.learn.widen`), to start a
run of more capacity from it:

    morphik widen results/s13_step193140.pt runs/s13_wide.pt --mult 4
    morphik distill --name wide --init-from runs/s13_wide.pt ...

or to add a refinement stage (`OneStepIK.refine`) instead, the same way:

    morphik widen results/s16_step235760.pt runs/s16_refine.pt --refine 64
"""
from __future__ import annotations

import json
from typing import Optional, Sequence

from . import Parser, main_of, nonnegative_int, positive_int


def build_parser(prog: str = "morphik widen") -> Parser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("src", help="a one-step student export (or last.pt)")
    ap.add_argument("dst", help="where to write the widened export")
    ap.add_argument("--mult", type=positive_int, default=4, help="head MLP hidden width, in head widths (shipped: 2)")
    ap.add_argument("--refine", type=nonnegative_int, default=0, metavar="WIDTH",
                    help="add a refinement stage of this width instead of widening the head MLPs")
    ap.add_argument("--refine-blocks", type=positive_int, default=2)
    ap.add_argument("--seed", type=nonnegative_int, default=0)
    return ap


def run(a) -> int:
    from ..learn.widen import refine_export, widen_export

    if a.refine:
        print(json.dumps(refine_export(a.src, a.dst, a.refine, a.refine_blocks, seed=a.seed)))
    else:
        print(json.dumps(widen_export(a.src, a.dst, a.mult, seed=a.seed)))
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik widen") -> int:
    return main_of(build_parser, run, argv, prog)
