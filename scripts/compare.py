"""morphik vs TRAC-IK vs random-seed DLS on the real robots.

A thin entry point over `morphik.commands.compare`; the same command as `morphik compare`:

    python scripts/compare.py --help
"""
import sys

from morphik.commands.compare import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/compare.py"))
