"""Training benchmarks: training-step throughput and learning curves.

A thin entry point over `morphik.commands.bench`; the same command as `morphik bench-train`:

    python scripts/bench.py --help
"""
import sys

from morphik.commands.bench import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/bench.py"))
