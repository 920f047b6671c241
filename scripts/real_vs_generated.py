"""The prior's raw best-of-16 on the dev-set arms against held-out generated robots (one selection rule, one
error definition): a thin entry point over `morphik.commands.real_vs_generated`.

    python scripts/real_vs_generated.py --checkpoint models/morphik-cpu-fast.pt
"""
import sys

from morphik.commands.real_vs_generated import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/real_vs_generated.py"))
