"""Distil the flow model into the one-step student: a thin entry point over `morphik.commands.distill`, the same
command as `morphik distill`:

    python scripts/distill.py --name morphik-cpu-fast --teacher models/morphik-cpu-xs.pt   # new run
    python scripts/distill.py --name morphik-cpu-fast --resume                              # continue exactly
    torchrun --nproc_per_node 2 scripts/distill.py ...                                      # DDP (gloo on CPU)
"""
import sys

from morphik.commands.distill import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/distill.py"))
