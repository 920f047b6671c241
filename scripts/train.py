"""Train (or resume) a MorphIK model on the zoo's training robots.

A thin entry point over `morphik.commands.train`; the same command as `morphik train`:

    python scripts/train.py --help
"""
import sys

from morphik.commands.train import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/train.py"))
