"""`morphik sampler-table`: seed sources side by side on a manifest's robots (uniform seeds, the flow model at
1/2/4/10 steps, the one-step student), and the sweeps behind results/sampler.md (`morphik.bench.sampler_table`).

    morphik sampler-table --manifest ../shared/robots/manifest.json --student models/morphik-cpu-fast.pt
"""
from __future__ import annotations

from typing import Optional, Sequence

from . import Parser, main_of


def build_parser(prog: str = "morphik sampler-table") -> Parser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--manifest", default=None, help="robots manifest (JSON); default: catalogue arms")
    ap.add_argument("--flow", default="models/morphik-cpu-xs.pt", help="the flow model (teacher)")
    ap.add_argument("--student", default=None, help="the one-step model (default: the shipped one, if one-step)")
    ap.add_argument("--flow-steps", type=int, nargs="*", default=[1, 2, 4, 10])
    ap.add_argument("--targets", type=int, default=16)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--threads", type=int, default=1, help="torch and C++ threads")
    ap.add_argument("--out", default=None, help="also write the table to this markdown file")
    ap.add_argument("--noise-scales", type=float, nargs="+", default=[1.0, 1.25, 1.5],
                    help="the noise scales of --sweep noise")
    ap.add_argument("--sweep", choices=("samplers", "polish", "noise", "bound", "symmetry"), default="samplers",
                    help="samplers: the table above; polish: sample()'s polish budget for model and uniform seeds; "
                         "noise: the one-step prior's noise scale; bound: how many distinct solutions the poses "
                         "of 6/7-DoF arms have at all; symmetry: sample() with and without its symmetry maps")
    return ap


def run(a) -> int:
    from .._threads import set_threads
    from ..bench.report import print_and_write
    from ..bench.sampler_table import (distinct_bound, format_table, measure, noise_sweep, polish_sweep,
                                       symmetry_sweep)
    from ..learn.checkpoint import load_checkpoint

    set_threads(a.threads)
    if a.sweep != "samplers":
        if a.sweep == "noise":
            print_and_write(noise_sweep(a.manifest, scales=tuple(a.noise_scales)), a.out)
        else:
            sweeps = {"polish": polish_sweep, "bound": distinct_bound, "symmetry": symmetry_sweep}
            print_and_write(sweeps[a.sweep](a.manifest), a.out)
        return 0
    flow = load_checkpoint(a.flow)
    samplers: dict = {"uniform seeds": (flow, 1, "uniform")}
    for k in a.flow_steps:
        samplers[f"flow, {k} step{'s' if k > 1 else ''}"] = (flow, k, "model")
    student = load_checkpoint(a.student) if a.student else None
    if student is not None:
        samplers["one-step student"] = (student, 1, "model")
    print_and_write(format_table(measure(samplers, a.manifest, a.targets, a.batch)), a.out)
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik sampler-table") -> int:
    return main_of(build_parser, run, argv, prog)
