"""Figure 5: per real robot, the mean position and orientation errors of Table III (raw, +1, +3 DLS)."""
from __future__ import annotations

import numpy as np

from .table3 import Table3Result

__all__ = ["figure5"]


def figure5(result: Table3Result, path: str, title: str = "") -> str:
    """Per-robot bar chart of mean position error (% of reach) and orientation error (°): raw, +1, +3 DLS.

    Writes a PNG to `path` and returns it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    P, O = result.per_robot_means()
    cols = [c for c in (0, 1, 3) if c in result.columns]
    labels = {0: "raw", 1: "+1 DLS", 3: "+3 DLS"}
    R = len(result.robots)
    x = np.arange(R)
    w = 0.8 / len(cols)
    fig, axes = plt.subplots(2, 1, figsize=(max(8, 0.22 * R + 2), 7), sharex=True)
    for j, c in enumerate(cols):
        k = result.columns.index(c)
        axes[0].bar(x + (j - (len(cols) - 1) / 2) * w, P[:, k], w, label=labels[c])
        axes[1].bar(x + (j - (len(cols) - 1) / 2) * w, O[:, k], w, label=labels[c])
    axes[0].set_ylabel("position error [% of reach]")
    axes[1].set_ylabel("orientation error [°]")
    for ax in axes:
        ax.grid(axis="y", alpha=0.3)
        ax.set_yscale("log")
    axes[0].legend()
    axes[1].set_xticks(x)
    axes[1].set_xticklabels([f"{n} ({d})" for n, d in zip(result.robots.names, result.robots.dof)], rotation=90, fontsize=7)
    fig.suptitle(title or f"Mean error per real robot ({len(result.idx) // max(R, 1)} random poses each), best of 16")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
