"""Widen a one-step student export's head MLPs without changing its outputs (`morphik.learn.widen`).

A thin entry point over `morphik.commands.widen`; the same command as `morphik widen`:

    python scripts/widen.py results/s13_step193140.pt runs/s13_wide.pt --mult 4
"""
import sys

from morphik.commands.widen import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/widen.py"))
