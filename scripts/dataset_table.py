"""The paper's Table I: dataset metrics of the zoo and the real catalogue.

A thin entry point over `morphik.commands.dataset_table`; the same command as `morphik dataset-table`:

    python scripts/dataset_table.py --help
"""
import sys

from morphik.commands.dataset_table import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/dataset_table.py"))
