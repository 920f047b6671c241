"""The polish stage: C++ damped least squares on the unit-length canonical chain, with the solver's tolerances.

`Polisher` owns what "in spec" means for a solve: a position and an orientation tolerance in the robot's
units, and per-component weights. A weight of 0 takes that component out of the DLS step *and* out of the
convergence test and the selection score (a position-only target: `orientation_weight=0`). The polish runs
on the canonical chain (reach 1), so one damping value suits every robot size; errors come back in the
robot's length unit. With `early_stop`, a sample stops iterating once it is in spec (C++ side); with
`active_set`, a joint at a limit that a step pushes outwards sits that step out rather than stall the others.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

import morphik._core as _core
from .._defaults import SOLVER_DEFAULTS as _DEFAULTS
from ..robot.chain import DEFAULT_DAMPING, CanonicalChain
from ..errors import InvalidArgument

__all__ = ["Polisher"]


class Polisher:
    """DLS on the canonical chain: `polisher(theta (K,n), Tc (K,4,4), steps) -> (theta, pos_err [m], ori_err [rad])`."""

    def __init__(self, canonical: CanonicalChain, damping: float = DEFAULT_DAMPING,
                 position_tolerance: float = _DEFAULTS["position_tolerance"],
                 orientation_tolerance: float = _DEFAULTS["orientation_tolerance"],
                 position_weight: float = _DEFAULTS["position_weight"],
                 orientation_weight: float = _DEFAULTS["orientation_weight"],
                 early_stop: bool = _DEFAULTS["early_stop"], active_set: bool = _DEFAULTS["active_set"]):
        if position_weight < 0 or orientation_weight < 0 or position_weight + orientation_weight <= 0:
            raise InvalidArgument("weights must be >= 0 and not both 0")
        self.canonical = canonical
        c = canonical.chain
        self._w, self._p, self._M, self._lo, self._hi = c.w, c.p, c.M, c.lower, c.upper
        self.scale = float(canonical.scale)
        self.damping = float(damping)
        self.position_tolerance, self.orientation_tolerance = float(position_tolerance), float(orientation_tolerance)
        self.position_weight, self.orientation_weight = float(position_weight), float(orientation_weight)
        self.early_stop = bool(early_stop)
        self.active_set = bool(active_set)

    def __call__(self, theta: np.ndarray, Tc: np.ndarray, steps: int, early_stop: Optional[bool] = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`steps` DLS steps; `early_stop` None: the polisher's setting (False: every sample takes every step,
        e.g. the final polish that takes converged solutions down to machine precision)."""
        theta = np.ascontiguousarray(theta, dtype=np.float64)
        Tc = np.ascontiguousarray(Tc, dtype=np.float64)
        pos_tol = rot_tol = 0.0  # both 0: early stop off
        if self.early_stop and early_stop is not False:
            pos_tol = self.position_tolerance * self.scale if self.position_weight > 0 else float("inf")
            rot_tol = self.orientation_tolerance if self.orientation_weight > 0 else float("inf")
        r = self.canonical.chain.dls(theta, Tc, steps, self.damping, self.position_weight, self.orientation_weight,
                                     True, pos_tol, rot_tol, active_set=self.active_set)
        return r.q, r.position_error[:, -1] / self.scale, np.array(r.orientation_error[:, -1])

    def candidates(self, theta: np.ndarray, Tc: np.ndarray, steps: int, *, refine_steps: int, refine_candidates: int,
                   restarts: int, restart_rounds: int, restart_steps: int, final_steps: int, select: bool = True,
                   seed: int = 0, final_candidates: int = _DEFAULTS["final_candidates"],
                   restart_targets: int = _DEFAULTS["restart_targets"],
                   restart_share: float = _DEFAULTS["restart_share"],
                   restart_yield: float = _DEFAULTS["restart_yield"]) -> tuple:
        """A solve's candidate stages in one C++ call, per target of `Tc (B,4,4)` on its candidates
        `theta (B,S,n)`: `steps` DLS steps on each, `refine_steps` more on the best `refine_candidates` of a
        target none reached, up to `restart_rounds` rounds of `restarts` uniform restarts (`restart_steps`
        each, replacing the worst candidates where better), then (with `select`) the most accurate in-spec
        candidate and up to `final_steps` steps on it towards machine precision, kept where they improve it (the
        next in-spec candidates, up to `final_candidates`, where it stops short). The failing targets get
        restarts in chunks of `max(restart_targets, ceil(restart_share * B))`, nearest to spec first, the next
        chunk only while at least `restart_yield` of the last one got solved. Restart draws follow `seed`.

        Returns (theta, pos_err [m], ori_err [rad], ok) per candidate and, with `select`, (pick (B,),
        selected theta (B,n), its pos_err, ori_err and ok)."""
        return _core.solve_candidates(
            self._w, self._p, self._M, self._lo, self._hi, np.ascontiguousarray(theta, dtype=np.float64),
            np.ascontiguousarray(Tc, dtype=np.float64), polish_steps=int(steps), damping=self.damping,
            pos_weight=self.position_weight, rot_weight=self.orientation_weight,
            pos_spec=self.position_tolerance * self.scale, rot_spec=self.orientation_tolerance,
            early_stop=self.early_stop, refine_steps=int(refine_steps), refine_candidates=int(refine_candidates),
            restarts=int(restarts), restart_rounds=int(restart_rounds), restart_steps=int(restart_steps),
            final_steps=int(final_steps), select=bool(select), scale=self.scale, seed=int(seed),
            final_candidates=int(final_candidates), restart_targets=int(restart_targets),
            restart_share=float(restart_share), restart_yield=float(restart_yield), active_set=self.active_set)

    def errors(self, theta: np.ndarray, Tc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and orientation [rad] errors without moving (a zero-step polish)."""
        _, ep, eo = self(theta, Tc, 0)
        return ep, eo

    def in_spec(self, ep: np.ndarray, eo: np.ndarray) -> np.ndarray:
        """Within the tolerances on every component with a non-zero weight."""
        ok = np.ones(np.shape(ep), dtype=bool)
        if self.position_weight > 0:
            ok &= ep < self.position_tolerance
        if self.orientation_weight > 0:
            ok &= eo < self.orientation_tolerance
        return ok

    def score(self, ep: np.ndarray, eo: np.ndarray) -> np.ndarray:
        """Selection score: errors in units of their tolerances, components of weight 0 left out."""
        s = np.zeros(np.shape(ep))
        if self.position_weight > 0:
            s = s + ep / self.position_tolerance
        if self.orientation_weight > 0:
            s = s + eo / self.orientation_tolerance
        return s
