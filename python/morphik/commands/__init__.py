"""The `morphik` subcommands that run the paper's experiments; `scripts/*.py` are thin entry points over them.

Each module has `build_parser(prog)` (argparse, `Parser`), `run(args) -> int` and `main(argv=None, prog=...)`.
Modules import torch and the rest of morphik only inside `run`, so `--help` is quick. Bad arguments and
`MorphikError`s print one line on stderr and exit with status 2, as argparse does.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Callable, Optional, Sequence

from ..errors import MorphikError, UsageError

__all__ = ["COMMANDS", "Parser", "UsageError", "run_command", "main_of", "report_error", "positive_int",
           "nonnegative_int", "positive_float"]

COMMANDS: dict[str, tuple[str, str]] = {
    "train": ("morphik.commands.train", "train or resume a model on the zoo (scripts/train.py)"),
    "evaluate": ("morphik.commands.evaluate", "the paper's Tables III, II, V and Figure 5 (scripts/evaluate.py)"),
    "compare": ("morphik.commands.compare", "morphik vs TRAC-IK vs random-seed DLS (scripts/compare.py)"),
    "bench": ("morphik.commands.bench_core", "C++ core speed beside Pinocchio (scripts/bench_core.py)"),
    "bench-cpp": ("morphik.commands.bench_cpp", "the C++ Solver beside the Python path and TRAC-IK (scripts/bench_cpp.py)"),
    "bench-train": ("morphik.commands.bench", "training throughput, learning curves (scripts/bench.py)"),
    "finetune": ("morphik.commands.finetune", "Table IV: fine-tuning vs training from scratch (scripts/finetune.py)"),
    "dataset-table": ("morphik.commands.dataset_table", "Table I: dataset metrics (scripts/dataset_table.py)"),
    "distill": ("morphik.commands.distill", "distil the flow model into the one-step student (scripts/distill.py)"),
    "sampler-table": ("morphik.commands.sampler_table", "seed sources side by side: uniform, flow, one-step (scripts/sampler_table.py)"),
    "robots-manifest": ("morphik.commands.robots_manifest", "the catalogue's arms as a manifest for the acceptance checks"),
    "seed-budget": ("morphik.commands.seed_budget", "seeds and DLS steps per target, for each seed source (scripts/seed_budget.py)"),
    "orientation-diagnosis": ("morphik.commands.orientation_diagnosis", "the orientation gap, part by part (scripts/orientation_diagnosis.py, results/orientation.md)"),
    "precision": ("morphik.commands.precision", "exactness of solutions, cost of unreachable batches (scripts/precision.py)"),
    "scaling": ("morphik.commands.scaling", "the scaling study: held-out error against samples per model size (scripts/scaling.py)"),
    "widen": ("morphik.commands.widen", "widen a student's head without changing its outputs, to train on (scripts/widen.py)"),
    "real-vs-generated": ("morphik.commands.real_vs_generated", "the prior on real arms vs held-out generated robots (scripts/real_vs_generated.py)"),
}
"""Subcommand -> (its module in `morphik.commands`, with `main(argv, prog)`; one-line help)."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors raise `UsageError` instead of printing the usage and exiting."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        raise UsageError(message, prog=self.prog)


def _number(kind: Callable, check: Callable[[float], bool], what: str) -> Callable[[str], float]:
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not check(value):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return value

    parse.__name__ = what
    return parse


positive_int = _number(int, lambda v: v >= 1, "an integer >= 1")
nonnegative_int = _number(int, lambda v: v >= 0, "an integer >= 0")
positive_float = _number(float, lambda v: v > 0, "a number > 0")


def report_error(e: BaseException) -> int:
    """Print `e` as one line on stderr; returns the exit status 2."""
    text = str(e).splitlines()[0] if str(e) else type(e).__name__
    if isinstance(e, UsageError):
        print(f"{e.prog}: error: {text}", file=sys.stderr)
    else:
        print(f"morphik: error: {type(e).__name__}: {text}", file=sys.stderr)
    return 2


def main_of(build_parser: Callable[[str], argparse.ArgumentParser], run: Callable[[argparse.Namespace], int],
            argv: Optional[Sequence[str]], prog: str) -> int:
    """Parse `argv` and run; `--help` returns 0, usage and morphik errors print one line and return 2."""
    try:
        args = build_parser(prog).parse_args(None if argv is None else list(argv))
    except SystemExit as e:  # --help, --version
        return int(e.code or 0) if not isinstance(e.code, str) else 2
    except UsageError as e:
        return report_error(e)
    try:
        return int(run(args) or 0)
    except UsageError as e:  # a bad value found after parsing
        e.prog = prog
        return report_error(e)
    except MorphikError as e:
        return report_error(e)
    except KeyboardInterrupt:
        print("morphik: interrupted", file=sys.stderr)
        return 130


def run_command(name: str, argv: Sequence[str]) -> int:
    """Run subcommand `name` of `COMMANDS` with `argv` (as `morphik <name> ...`); returns the exit status."""
    return int(importlib.import_module(COMMANDS[name][0]).main(list(argv), prog=f"morphik {name}") or 0)
