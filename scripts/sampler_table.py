"""The sampler table (uniform seeds, the flow model at 1/2/4/10 steps, the one-step student): a thin entry
point over `morphik.commands.sampler_table`.

    python scripts/sampler_table.py --manifest ../robots/manifest.json --student models/morphik-cpu-fast.pt
"""
import sys

from morphik.commands.sampler_table import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/sampler_table.py"))
