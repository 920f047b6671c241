"""The C++ benchmark on the dev set beside the Python path and TRAC-IK (results/cpp.md).

A thin entry point over `morphik.commands.bench_cpp`; the same command as `morphik bench-cpp`:

    python scripts/bench_cpp.py --bench build/cpp/cpp/tests/morphik_bench --targets 32
"""
import sys

from morphik.commands.bench_cpp import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/bench_cpp.py"))
