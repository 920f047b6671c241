"""Exactness of the returned solutions and the cost of unreachable batches.

A thin entry point over `morphik.commands.precision`; the same command as `morphik precision`:

    python scripts/precision.py --help
"""
import sys

from morphik.commands.precision import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/precision.py"))
