"""The paper's Tables III, II, V and Figure 5 for a checkpoint.

A thin entry point over `morphik.commands.evaluate`; the same command as `morphik evaluate`:

    python scripts/evaluate.py --help
"""
import sys

from morphik.commands.evaluate import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/evaluate.py"))
