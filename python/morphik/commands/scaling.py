"""The scaling study: held-out error against training samples for several model sizes, a power law fitted to each
on log-log axes, and what the paper's figures would cost by extrapolation.

Each run is a one-step export (`morphik distill ... --export runs/<name>.pt`): its `metrics` history holds the
held-out evaluations (median position error in % of reach, median orientation error in degrees, the samples
seen and the wall time). Fitting `error = a * samples^-b` over the evaluations past `--min-samples` gives, per
size, the samples at which the fit reaches the paper's real-arm figures (4.04% / 3.18 deg, Table III) and the
CPU hours at the run's own rate. The runs compared must share their recipe; only their sizes differ:

    morphik scaling runs/scale-tiny.pt runs/scale-cpu-fast-64.pt --out results/scaling.md --plot results/scaling.png
"""
from __future__ import annotations

import math
import os
from typing import Optional, Sequence

import numpy as np

from . import Parser, main_of, positive_float

PAPER_POSITION = 4.04     # % of reach, the paper's real-arm best of 16 (Table III)
PAPER_ORIENTATION = 3.18  # degrees


def build_parser(prog: str = "morphik scaling") -> Parser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("runs", nargs="+", help="one-step exports (.pt) with a metrics history")
    ap.add_argument("--min-samples", type=positive_float, default=2e5,
                    help="fit only the evaluations past this many student samples (the start is a transient)")
    ap.add_argument("--out", default=None, help="write the table as markdown here")
    ap.add_argument("--plot", default=None, help="write the log-log curves and fits as a PNG here")
    return ap


def power_fit(samples: np.ndarray, error: np.ndarray) -> tuple[float, float]:
    """(a, b) of `error = a * samples^-b`, least squares on log-log axes."""
    slope, intercept = np.polyfit(np.log(samples), np.log(error), 1)
    return float(math.exp(intercept)), float(-slope)


def samples_to_reach(a: float, b: float, target: float) -> float:
    """Samples at which `a * samples^-b` reaches `target` (inf where the fit does not fall)."""
    return math.inf if b <= 0 else (a / target) ** (1.0 / b)


def curve(path: str) -> dict:
    """The held-out history of one export: name, size, parameters, and arrays of samples, errors and wall time."""
    import torch

    from ..learn.checkpoint import load_checkpoint

    ck = torch.load(path, map_location="cpu", weights_only=False)
    rows = [m for m in ck.get("metrics", []) if m.get("kind") == "eval" and m.get("samples", 0) > 0]
    if not rows:
        raise SystemExit(f"{path}: no held-out evaluations in its metrics")
    net = load_checkpoint(path)
    cfg = ck["model_config"]
    return dict(name=os.path.splitext(os.path.basename(path))[0],
                size=f"d{cfg['d_model']} L{cfg['n_layers']} cond{cfg['cond_dim']} head{cfg['head_width']}x{cfg['head_blocks']}",
                params=sum(p.numel() for p in net.parameters()),
                samples=np.array([m["samples"] for m in rows], dtype=float),
                pos=np.array([m["pos_median"] for m in rows]), ori=np.array([m["ori_median"] for m in rows]),
                wall=np.array([m["wall_s"] for m in rows], dtype=float))


def run(a) -> int:
    curves = [curve(p) for p in a.runs]
    lines = ["| run | size | parameters | samples seen | held-out pos % / ori deg at the end | pos fit a, b | ori fit a, b "
             "| samples to 4.04% | samples to 3.18 deg | CPU hours to 4.04% / 3.18 deg |", "|" + "---|" * 10]
    common = min(c["samples"].max() for c in curves)
    for c in curves:
        keep = c["samples"] >= a.min_samples
        if keep.sum() < 3:
            raise SystemExit(f"{c['name']}: fewer than 3 evaluations past {a.min_samples:g} samples")
        ap_, bp = power_fit(c["samples"][keep], c["pos"][keep])
        ao, bo = power_fit(c["samples"][keep], c["ori"][keep])
        rate = c["samples"][-1] / max(c["wall"][-1], 1e-9)  # student samples per second in this run
        n_pos, n_ori = samples_to_reach(ap_, bp, PAPER_POSITION), samples_to_reach(ao, bo, PAPER_ORIENTATION)
        c.update(fit_pos=(ap_, bp), fit_ori=(ao, bo))
        lines.append(f"| {c['name']} | {c['size']} | {c['params']:,} | {c['samples'][-1]:.3g} | "
                     f"{c['pos'][-1]:.2f} / {c['ori'][-1]:.1f} | {ap_:.3g}, {bp:.3f} | {ao:.3g}, {bo:.3f} | "
                     f"{n_pos:.3g} | {n_ori:.3g} | {n_pos / rate / 3600:.3g} / {n_ori / rate / 3600:.3g} |")
    lines.append("")
    lines.append(f"At equal samples ({common:.3g}, the shortest run's end), interpolated on log-log axes:")
    for c in curves:
        x = np.log(c["samples"])
        p = math.exp(np.interp(math.log(common), x, np.log(c["pos"])))
        o = math.exp(np.interp(math.log(common), x, np.log(c["ori"])))
        lines.append(f"- {c['name']} ({c['params']:,} parameters): {p:.2f}% / {o:.1f} deg")
    table = "\n".join(lines)
    print(table)
    if a.out:
        os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
        with open(a.out, "w") as f:
            f.write("# Scaling study: held-out error against samples, per model size\n\n"
                    f"`morphik scaling {' '.join(a.runs)} --min-samples {a.min_samples:g}`\n\n{table}\n")
    if a.plot:
        _plot(curves, a.plot)
    return 0


def _plot(curves: list, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, key, fit, paper, unit in ((axes[0], "pos", "fit_pos", PAPER_POSITION, "% of reach"),
                                      (axes[1], "ori", "fit_ori", PAPER_ORIENTATION, "deg")):
        for c in curves:
            line, = ax.loglog(c["samples"], c[key], ".", alpha=0.6, label=f"{c['name']} ({c['params']:,} params)")
            a_, b_ = c[fit]
            xs = np.geomspace(c["samples"][0], c["samples"][-1] * 100, 50)
            ax.loglog(xs, a_ * xs ** -b_, "-", color=line.get_color(), alpha=0.8)
        ax.axhline(paper, color="k", ls="--", lw=0.8, label=f"paper {paper} {unit}")
        ax.set_xlabel("student samples")
        ax.set_ylabel(f"held-out median {'position' if key == 'pos' else 'orientation'} error [{unit}]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("held-out error against samples, power-law fits (lines) extrapolated 100x")
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik scaling") -> int:
    return main_of(build_parser, run, argv, prog)
