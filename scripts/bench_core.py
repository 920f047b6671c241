"""C++ core speed (FK, Jacobian, DLS) beside Pinocchio.

A thin entry point over `morphik.commands.bench_core`; the same command as `morphik bench`:

    python scripts/bench_core.py --help
"""
import sys

from morphik.commands.bench_core import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/bench_core.py"))
