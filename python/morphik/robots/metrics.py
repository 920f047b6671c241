"""The dataset metrics of the paper's Table I, for any set of robots (`Chain`s).

Definitions, used everywhere in morphik:

- **Links** of a chain are the segments of its canonical path: axis point to axis point (each axis point the
  point of its axis closest to the previous one, the first where axis 0 comes closest to the next axis not
  parallel to it), then the last axis point to the tool point. Their lengths sum to the **reach**
  (`Chain.reach`); the **longest link** is the longest of them. Both are in the chain's own length unit
  (metres for real robots, fractions of the reach for canonical ones).
- **Joint range** is `upper - lower` of each joint, at most a full turn (2 pi: a continuous joint's wider
  limits reach no new pose), pooled over every joint of every robot.
- **Manipulability** (Yoshikawa) at a configuration is the product of the singular values of the 6 x n
  Jacobian (`Chain.jacobian`: tool-point linear velocity and angular velocity, base frame) -- for n >= 6
  this is sqrt(det(J J^T)). The **condition number** is the largest over the smallest of those singular
  values. Per robot we take the median over `N_CONFIGS` configurations uniform within the limits.
- **3 parallel**: three consecutive axes pairwise parallel (`1 - |w_i . w_j| < PARALLEL_TOL`).
  **3 meeting**: three consecutive axes, not all parallel, through one point (within `MEETING_TOL` times the
  reach): a spherical wrist. These are the two Pieper criteria; both are properties of the kinematic
  structure, the same at every configuration.
- **Collision rate**: the share of configurations uniform within the limits that the capsule model
  (`Chain.self_collision`) rejects.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

import morphik._core as _core
from ..robot.chain import Chain

__all__ = [
    "N_CONFIGS", "PARALLEL_TOL", "MEETING_TOL", "joint_ranges", "link_lengths", "longest_link", "singular_values",
    "manipulability", "condition_number", "three_parallel", "three_meeting", "robot_metrics",
    "collision_rate", "Summary", "DatasetMetrics", "summarize", "dataset_metrics",
]

N_CONFIGS = 32
PARALLEL_TOL = 1e-6
"""Axes with 1 - |w_i . w_j| below this count as parallel (about 0.08 degrees: URDF round-off passes)."""
MEETING_TOL = 1e-2
"""Three axes meet when a point lies within this fraction of the reach of all three (1 cm on a 1 m arm:
real wrists whose axes miss each other by a few millimetres count as spherical, as the paper's real rows
suggest; the zoo's intersecting axes are exact and insensitive to it)."""


def link_lengths(chain: Chain) -> np.ndarray:
    """`(n,)` lengths of the canonical path's segments in the chain's own unit; they sum to `chain.reach`."""
    c = _core.canonicalize(chain.w, chain.p, chain.lower, chain.upper, chain.M)  # what Chain.canonical() wraps
    pts = np.vstack([np.asarray(c["p"]).reshape(-1, 3), np.asarray(c["M"])[:3, 3]])
    return np.linalg.norm(np.diff(pts, axis=0), axis=1) / float(c["scale"])


def joint_ranges(chain: Chain) -> np.ndarray:
    """`(n,)` each joint's range `upper - lower` [rad], capped at a full turn."""
    return np.minimum(chain.upper - chain.lower, 2 * np.pi)


def longest_link(chain: Chain) -> float:
    """The longest segment of the canonical path, in the chain's own unit."""
    return float(link_lengths(chain).max())


def singular_values(chain: Chain, q: np.ndarray) -> np.ndarray:
    """`(B, min(6, n))` singular values of the 6 x n Jacobians at configurations `q (B,n)`, largest first."""
    return np.linalg.svd(chain.jacobian(q), compute_uv=False)


def manipulability(chain: Chain, q: np.ndarray) -> np.ndarray:
    """`(B,)` Yoshikawa manipulability: the product of the Jacobian's singular values (sqrt det J J^T for n >= 6)."""
    return np.prod(singular_values(chain, q), axis=1)


def condition_number(chain: Chain, q: np.ndarray) -> np.ndarray:
    """`(B,)` largest over smallest singular value of the Jacobian (inf at a singularity)."""
    return _condition(singular_values(chain, q))


def _condition(s: np.ndarray) -> np.ndarray:
    ok = s[:, -1] > 0
    return np.where(ok, s[:, 0] / np.where(ok, s[:, -1], 1.0), np.inf)


def _parallel_triples(chain: Chain, tol: float) -> np.ndarray:
    """`(n-2,)` whether joints i, i+1, i+2 have pairwise parallel axes (1 - |w_i . w_j| below `tol`)."""
    par = 1.0 - np.abs(np.sum(chain.w[1:] * chain.w[:-1], axis=1)) < tol
    return par[1:] & par[:-1]


def three_parallel(chain: Chain, tol: float = PARALLEL_TOL) -> bool:
    """Whether some three consecutive joint axes are pairwise parallel (Pieper's first case)."""
    return bool(np.any(_parallel_triples(chain, tol)))


def three_meeting(chain: Chain, tol: float = MEETING_TOL) -> bool:
    """Whether some three consecutive joint axes, not all parallel, meet in one point (Pieper's second case: a
    spherical wrist). The meeting test is the C++ one that finds `sample()`'s flips (`_core.triples_meet`)."""
    if chain.n < 3:
        return False
    meet = _core.triples_meet(chain.w, chain.p, tol * max(chain.reach, 1e-300))
    return bool(np.any(meet & ~_parallel_triples(chain, PARALLEL_TOL)))


def robot_metrics(chain: Chain, rng: np.random.Generator, n_configs: int = N_CONFIGS) -> dict:
    """One robot's entries: joint ranges, longest link, median manipulability and condition number over
    `n_configs` random configurations, and its two Pieper flags."""
    q = chain.random_q(n_configs, rng)
    s = singular_values(chain, q)
    cond = _condition(s)
    return dict(joint_range=joint_ranges(chain), longest_link=longest_link(chain),
                manipulability=float(np.median(np.prod(s, axis=1))), condition_number=float(np.median(cond)),
                three_parallel=three_parallel(chain), three_meeting=three_meeting(chain))


def collision_rate(chains: Sequence[Chain], rng: np.random.Generator, samples: int = 64, margin: float = 0.0) -> float:
    """The share of configurations (`samples` per robot, uniform within the limits) that collide with
    themselves under the capsule model, over all `chains`."""
    hits = total = 0
    for c in chains:
        collides, _ = c.self_collision(c.random_q(samples, rng), margin=margin)
        hits += int(np.count_nonzero(collides))
        total += samples
    return hits / max(total, 1)


@dataclass
class Summary:
    """Median and 5th / 95th percentiles of a quantity."""

    median: float
    p5: float
    p95: float

    @classmethod
    def of(cls, x: np.ndarray) -> "Summary":
        x = np.asarray(x, dtype=np.float64)
        if x.size == 0:
            return cls(np.nan, np.nan, np.nan)
        method = "linear" if np.all(np.isfinite(x)) else "nearest"  # singular robots: inf condition numbers
        p5, med, p95 = np.percentile(x, [5, 50, 95], method=method)
        return cls(float(med), float(p5), float(p95))

    def format(self, fmt: str = ".2f") -> str:
        """`median [p5, p95]`; values of 1e5 and more (near-singular robots) in scientific notation."""
        def f(v: float) -> str:
            return f"{v:.1e}" if np.isfinite(v) and abs(v) >= 1e5 else f"{v:{fmt}}"

        return f"{f(self.median)} [{f(self.p5)}, {f(self.p95)}]"


@dataclass
class DatasetMetrics:
    """One row of Table I: the robots' count and the summaries of each column (manipulability raw, not x1e-3)."""

    robots: int
    joint_range: Summary
    longest_link: Summary
    manipulability: Summary
    condition_number: Summary
    three_parallel_pct: float
    three_meeting_pct: float
    collision_pct: Optional[float] = None
    per_robot: list = field(default_factory=list, repr=False)


def summarize(rows: Sequence[dict], collision_pct: Optional[float] = None) -> DatasetMetrics:
    """Table I's row from per-robot entries (`robot_metrics` outputs, in any order)."""
    if not rows:
        nan = Summary(np.nan, np.nan, np.nan)
        return DatasetMetrics(0, nan, nan, nan, nan, np.nan, np.nan, collision_pct)
    return DatasetMetrics(
        robots=len(rows),
        joint_range=Summary.of(np.concatenate([r["joint_range"] for r in rows])),
        longest_link=Summary.of([r["longest_link"] for r in rows]),
        manipulability=Summary.of([r["manipulability"] for r in rows]),
        condition_number=Summary.of([r["condition_number"] for r in rows]),
        three_parallel_pct=100.0 * float(np.mean([r["three_parallel"] for r in rows])),
        three_meeting_pct=100.0 * float(np.mean([r["three_meeting"] for r in rows])),
        collision_pct=collision_pct, per_robot=list(rows))


def dataset_metrics(chains: Sequence[Chain], rng: Optional[np.random.Generator] = None, n_configs: int = N_CONFIGS,
                    collision_samples: int = 0) -> DatasetMetrics:
    """Table I's row for `chains`; with `collision_samples > 0` also the capsule rejection rate (in %)."""
    rng = np.random.default_rng(0) if rng is None else rng
    rows = [robot_metrics(c, rng, n_configs) for c in chains]
    col = 100.0 * collision_rate(chains, rng, collision_samples) if collision_samples > 0 and rows else None
    return summarize(rows, col)
