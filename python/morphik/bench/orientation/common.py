"""What every part of the orientation diagnosis shares: the robot groups, the prior's 16 draws per target as
`Solver.solve(..., samples=16, polish_steps=0)` makes them, the selection rules, and the two angle metrics.

Everything runs on canonical chains (reach 1): position errors are fractions of the reach. The solver's rule
weighs 1 mm as 1 degree in the robot's own units, so it needs each robot's reach in metres (`RobotGroup.reach_m`;
1 for generated robots, as `morphik.bench.gap` takes them).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ...robot.chain import N_MAX, PackedChains
from ...errors import InvalidArgument
from ..pipeline import packed_errors, random_targets

__all__ = ["RobotGroup", "robot_group", "Draws", "prior_draws", "uniform_draws", "select", "SELECTIONS",
           "half_angle_deg", "SOLVER_NOISE_SCALE"]

SOLVER_NOISE_SCALE = 1.25
"""The prior's temperature in `Solver.solve` (`SolverOptions.noise_scale`)."""

SELECTIONS = ("rule", "position", "pose", "orientation", "none")
"""Best-of-k rules: "rule" = the solver's (position / 1 mm + orientation / 1 degree, robot units); "position";
"pose" = position [reach] + orientation [rad] (this project's Table III); "orientation"; "none" = the first draw."""


@dataclass
class RobotGroup:
    """A named set of canonical chains with each robot's reach in metres."""

    name: str
    chains: PackedChains
    names: list
    reach_m: np.ndarray

    def __len__(self) -> int:
        return len(self.chains)


def robot_group(which: str, per_class: int = 50) -> RobotGroup:
    """"erd": the distinct example-robot-data arms; "dev": the shared dev set (the catalogue's manifest
    entries); "heldout": the zoo's first `per_class` held-out robots of each DoF class (reach 1 m)."""
    from ... import robots
    from ...robot.chain import pack
    from ..sets import heldout_set

    if which == "heldout":
        rs = heldout_set(per_class)
        return RobotGroup("held-out generated", rs.chains, rs.names, np.ones(len(rs)))
    if which not in ("erd", "dev"):
        raise InvalidArgument(f"group must be 'erd', 'dev' or 'heldout', got {which!r}")
    entries = (robots.catalogue(sources=["example-robot-data"], distinct=True) if which == "erd"
               else robots.catalogue(sources=["manifest"]))
    chains = [e.chain() for e in entries]
    return RobotGroup("example-robot-data" if which == "erd" else "dev set", pack([c.canonical().chain for c in chains]),
                      [e.name for e in entries], np.array([c.reach for c in chains]))


@dataclass
class Draws:
    """Targets and k draws each: robot index `idx (N,)`, target configurations `q (N,9)`, poses `T (N,4,4)`,
    draws `theta (N,k,9)` [rad, canonical], and their errors `ep (N,k)` [reach] and `eo (N,k)` [rad, full angle]."""

    idx: np.ndarray
    q: np.ndarray
    T: np.ndarray
    theta: np.ndarray
    ep: np.ndarray
    eo: np.ndarray


def _errors(group: RobotGroup, idx, q, T, theta) -> Draws:
    ep, eo = packed_errors(group.chains, idx, theta, T)
    return Draws(idx, q, T, theta, ep, eo)


def prior_draws(net, group: RobotGroup, per_robot: int, rng: np.random.Generator, samples: int = 16,
                noise_scale: float = SOLVER_NOISE_SCALE) -> Draws:
    """The prior's `samples` draws per target, drawn as `Solver.solve` draws them (`ModelSeeds` at the
    solver's noise scale), for `per_robot` targets per robot (FK of uniform in-limit configurations)."""
    from ...solve.seeds import ModelSeeds

    idx, q, T = random_targets(group.chains, per_robot, rng)
    theta = np.zeros((len(idx), samples, N_MAX))
    for r in range(len(group)):
        rows = np.flatnonzero(idx == r)
        chain = group.chains.chain(r)
        src = ModelSeeds(net, chain, noise_scale=noise_scale)
        theta[rows, :, :chain.n] = src(T[rows], samples, rng)
    return _errors(group, idx, q, T, theta)


def uniform_draws(group: RobotGroup, per_robot: int, rng: np.random.Generator, samples: int = 16,
                  kind: str = "uniform") -> Draws:
    """`samples` configurations per target drawn without a model: "uniform" within the limits; "gauss-x":
    N(0, 1) in the model's normalised joints (mid + half-range * x) clamped to the limits, what an untrained
    AdaLN-Zero network returns (its velocity, or its head's residual, is exactly 0)."""
    idx, q, T = random_targets(group.chains, per_robot, rng)
    C = group.chains.subset(idx)
    lo, hi = C.lower[:, None, :], C.upper[:, None, :]
    shape = (len(idx), samples, N_MAX)
    if kind == "uniform":
        theta = lo + (hi - lo) * rng.random(shape)
    elif kind == "gauss-x":
        theta = 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.clip(rng.standard_normal(shape), -1.0, 1.0)
    else:
        raise InvalidArgument(f"kind must be 'uniform' or 'gauss-x', got {kind!r}")
    theta *= (np.arange(N_MAX)[None, None, :] < C.dof[:, None, None])
    return _errors(group, idx, q, T, theta)


def select(d: Draws, rule: str, reach_m: Optional[np.ndarray] = None) -> np.ndarray:
    """The column each target keeps under `rule` (one of `SELECTIONS`); "rule" needs the group's `reach_m`."""
    if rule == "rule":
        r = np.ones(len(d.idx)) if reach_m is None else np.asarray(reach_m)[d.idx]
        score = d.ep * r[:, None] / 1e-3 + np.degrees(d.eo)
    elif rule == "position":
        score = d.ep
    elif rule == "pose":
        score = d.ep + d.eo
    elif rule == "orientation":
        score = d.eo
    elif rule == "none":
        return np.zeros(len(d.idx), dtype=np.int64)
    else:
        raise InvalidArgument(f"rule must be one of {SELECTIONS}, got {rule!r}")
    return np.argmin(score, axis=1)


def half_angle_deg(full_rad: np.ndarray) -> np.ndarray:
    """The quaternion half-angle arccos |<q1, q2>| in degrees: exactly half the full rotation angle."""
    return np.degrees(np.asarray(full_rad)) / 2.0
