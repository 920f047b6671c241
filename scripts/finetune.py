"""The paper's Table IV: fine-tuning vs training from scratch.

A thin entry point over `morphik.commands.finetune`; the same command as `morphik finetune`:

    python scripts/finetune.py --help
"""
import sys

from morphik.commands.finetune import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/finetune.py"))
