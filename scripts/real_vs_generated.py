"""The prior's raw best-of-16 on the dev-set arms against held-out generated robots (one selection rule, one
error definition): a thin entry point over `morphik.bench.gap.main`.

    python scripts/real_vs_generated.py --checkpoint models/morphik-cpu-fast.pt
"""
from morphik.bench.gap import main

if __name__ == "__main__":
    main()
