"""Seeds per target of `solve()`: model seeds at several counts beside uniform seeds.

A thin entry point over `morphik.commands.seed_budget`; the same command as `morphik seed-budget`:

    python scripts/seed_budget.py --help
"""
import sys

from morphik.commands.seed_budget import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/seed_budget.py"))
