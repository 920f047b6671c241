"""The scaling study: held-out error against samples per model size, power-law fits, the paper's cost.

A thin entry point over `morphik.commands.scaling`; the same command as `morphik scaling`:

    python scripts/scaling.py --help
"""
import sys

from morphik.commands.scaling import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/scaling.py"))
