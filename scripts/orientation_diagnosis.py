"""The orientation diagnosis (issue 18, results/orientation.md): one subcommand per part, each printing its
markdown tables and writing its numbers as JSON under --out.

    python scripts/orientation_diagnosis.py metric            # what the paper's random-init row means
    python scripts/orientation_diagnosis.py wrist             # where the error lives
    python scripts/orientation_diagnosis.py ratio             # orientation per position of joint-space noise
    python scripts/orientation_diagnosis.py signal            # gradient norms of the loss terms, draw spread
    python scripts/orientation_diagnosis.py capacity --robot panda --minutes 10 --loss fk
    python scripts/orientation_diagnosis.py evaluate CKPT...  # raw best-of-16 of exports, every rule, both angles
    python scripts/orientation_diagnosis.py rule-weight       # check.py model's figures, orientation weighed more
"""
import sys

from morphik.commands.orientation_diagnosis import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/orientation_diagnosis.py"))
