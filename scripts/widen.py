"""Widen a one-step student export's head MLPs without changing its outputs (`morphik.learn.widen`), to start a
run of more capacity from it:

    python scripts/widen.py results/s13_step193140.pt runs/s13_wide.pt --mult 4
    python scripts/distill.py --name wide --init-from runs/s13_wide.pt ...
"""
from __future__ import annotations

import argparse


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", help="a one-step student export (or last.pt)")
    ap.add_argument("dst", help="where to write the widened export")
    ap.add_argument("--mult", type=int, default=4, help="head MLP hidden width, in head widths (shipped: 2)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    from morphik.learn.widen import widen_export

    print(widen_export(a.src, a.dst, a.mult, seed=a.seed))


if __name__ == "__main__":
    main()
