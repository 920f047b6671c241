"""morphik's C++ core: POE kinematics, canonical form, DLS polishing, capsule self-collision.

Arrays are converted to C-contiguous float64 (dof to int64). Every function checks the shape of each array
argument and raises ValueError naming the argument, the expected shape and the shape it got; NaN or inf in
chains, configurations and targets raise ValueError too. Batched calls release the GIL and split the batch over
`get_num_threads()` threads.

Shapes: n joints, B batch items; packed chains pad every chain to N joint slots (`dof` of them used).
"""
from typing import Callable, Literal, Optional, TypedDict, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

_F = NDArray[np.float64]

class CanonicalDict(TypedDict):
    w: _F  # (n, 3) canonical axis directions
    p: _F  # (n, 3) canonical axis points
    lower: _F  # (n,) symmetric canonical limits
    upper: _F  # (n,)
    M: _F  # (4, 4) canonical home tool pose
    base: _F  # (4, 4): T_orig = base @ unscale(T_canon)
    flips: _F  # (n,): q = flips * theta + offsets
    offsets: _F  # (n,) mid-range of each joint
    scale: float  # canonical length = scale * original length

def set_num_threads(n: int) -> None:
    """Threads used by batched calls (default: all cores; values below 1 mean 1)."""

def get_num_threads() -> int:
    """Threads used by batched calls."""

def fk(w: ArrayLike, p: ArrayLike, M: ArrayLike, q: ArrayLike) -> _F:
    """Tool poses (B, 4, 4) of the chain w (n, 3), p (n, 3), M (4, 4) at q (B, n)."""

def fk_jacobian(w: ArrayLike, p: ArrayLike, M: ArrayLike, q: ArrayLike) -> tuple[_F, _F]:
    """(T (B, 4, 4), J (B, 6, n)); J rows [v; omega] of the tool point in the base frame (LOCAL_WORLD_ALIGNED)."""

def link_points(w: ArrayLike, p: ArrayLike, M: ArrayLike, q: ArrayLike) -> _F:
    """Moved axis points then the tool: (B, n + 1, 3)."""

def pose_defects(T: ArrayLike, rot_tol: float, bottom_tol: float) -> NDArray[np.int8]:
    """Per matrix of T (B, 4, 4): 0 a rigid transform, 1 NaN/inf entries, 2 a bottom row off [0, 0, 0, 1] by more
    than bottom_tol, 3 a 3x3 block with |R R^T - I| or |det R - 1| above rot_tol."""

def flip_triples(w: ArrayLike, p: ArrayLike, tol: float = 1e-9) -> list[tuple[int, float]]:
    """The flip triples of the chain with unit axes w (n, 3) through points p (n, 3) at its zero configuration:
    [(first, mirror)], every triple of consecutive axes through one point within tol (the chain's length unit)
    with the middle axis perpendicular to the other two (within tol rad), overlapping ones included; the flip
    is (a + pi, mirror - b, c + pi)."""

def triples_meet(w: ArrayLike, p: ArrayLike, tol: float) -> NDArray[np.bool_]:
    """For each triple of consecutive lines p_k + t w_k (w, p (n, 3)), whether they pass through one point within
    tol (the least-squares point's distance to each line; three parallel lines meet only where they coincide):
    bool (n-2,), the test that flip_triples uses."""

def spread_symmetries(theta: ArrayLike, lower: ArrayLike, upper: ArrayLike, turn_cols: ArrayLike, flip_first: ArrayLike,
                      flip_mirror: ArrayLike, seed: int) -> NDArray[np.float64]:
    """theta (K, n) mapped at random through whole turns of `turn_cols` and the flips of the triples starting at
    `flip_first` (middle angle mirror - b, `flip_mirror`), within [lower, upper]; a new array. Row k draws from its
    own stream of `seed`."""

def solver_defaults() -> dict:
    """The C++ SolverOptions' defaults and the seeds per solve (model_samples, uniform_samples): the one source
    of the Python SolverOptions' defaults."""

def solve_candidates(w: ArrayLike, p: ArrayLike, M: ArrayLike, lower: ArrayLike, upper: ArrayLike, theta: ArrayLike,
                     targets: ArrayLike, *, polish_steps: int, damping: float, pos_weight: float, rot_weight: float,
                     pos_spec: float, rot_spec: float, early_stop: bool, refine_steps: int, refine_candidates: int,
                     restarts: int, restart_rounds: int, restart_steps: int, final_steps: int, select: bool = True,
                     scale: float = 1.0, seed: int = 0, final_candidates: int = 4, restart_targets: int = 8,
                     restart_share: float = 0.015, restart_yield: float = 0.25, lazy: bool = False,
                     active_set: bool = True) -> tuple:
    """A solve's candidate stages per target on canonical candidates theta (B, S, n) towards targets (B, 4, 4):
    polish_steps DLS steps on each (early stop at pos_spec / rot_spec when early_stop), refine_steps more on
    the best refine_candidates of a target none reached, up to restart_rounds rounds of restarts uniform seeds
    (restart_steps each, replacing the worst candidates where better; drawn from `seed`, per target) for the
    failing targets in chunks of max(restart_targets, ceil(restart_share * B)), nearest to spec first, the next
    chunk only while at least restart_yield of the last got solved; then with select the most accurate in-spec
    candidate and up to final_steps steps on it towards machine precision (active set, kept where better; at most 5
    for a best effort over 10 tolerances from spec; the
    next in-spec candidates up to final_candidates, then one round of restarts, where it stops short). lazy
    (with select): the seeds polished best first by their own errors, the first in spec that polishes to
    machine precision selected at once, the others left as seeded. active_set: every DLS step freezes the joints
    at a limit that it pushes outwards (the final polish always does).

    Returns (theta (B, S, n), pos_err (B, S), rot_err (B, S), ok (B, S) bool) and, with select, (pick (B,) int64,
    selected (B, n), pos_err (B,), rot_err (B,), ok (B,)); position errors divided by scale."""
@overload
def dls(w: ArrayLike, p: ArrayLike, M: ArrayLike, lower: ArrayLike, upper: ArrayLike, q0: ArrayLike,
        targets: ArrayLike, steps: int = 3, damping: float = 0.05, pos_weight: float = 1.0, rot_weight: float = 1.0,
        adaptive: bool = True, *, pos_tol: float = 0.0, rot_tol: float = 0.0,
        return_steps: Literal[False] = False, active_set: bool = False) -> tuple[_F, _F, _F]: ...
@overload
def dls(w: ArrayLike, p: ArrayLike, M: ArrayLike, lower: ArrayLike, upper: ArrayLike, q0: ArrayLike,
        targets: ArrayLike, steps: int = 3, damping: float = 0.05, pos_weight: float = 1.0, rot_weight: float = 1.0,
        adaptive: bool = True, *, pos_tol: float = 0.0, rot_tol: float = 0.0,
        return_steps: Literal[True], active_set: bool = False) -> tuple[_F, _F, _F, NDArray[np.int64]]: ...
def dls(w: ArrayLike, p: ArrayLike, M: ArrayLike, lower: ArrayLike, upper: ArrayLike, q0: ArrayLike,
        targets: ArrayLike, steps: int = 3, damping: float = 0.05, pos_weight: float = 1.0, rot_weight: float = 1.0,
        adaptive: bool = True, *, pos_tol: float = 0.0, rot_tol: float = 0.0,
        return_steps: bool = False, active_set: bool = False) -> tuple[_F, _F, _F] | tuple[_F, _F, _F, NDArray[np.int64]]:
    """Damped least squares from q0 (B, n) towards targets (B, 4, 4), limits lower, upper (n,).

    Returns (q (B, n), pos_err (B, steps + 1), rot_err (B, steps + 1)): the errors before each step and after
    the last; with return_steps=True also steps_taken (B,) int64. Each step is
    dq = J^T (J J^T + damping^2 I)^-1 W e with W = diag(pos_weight, rot_weight) (weight 0: that part is ignored
    in the step and in convergence), then q is clamped into [lower, upper] exactly. A sample stops early once
    pos_err < pos_tol and rot_err < rot_tol (a part with weight 0 counts as met; a tolerance of 0 is never met;
    a start outside the limits takes at least one step); its remaining error entries repeat the final errors.
    Both tolerances 0 (the default) turn early stop off. damping, weights and tolerances must be >= 0. With
    active_set, a joint at a limit that a step pushes outwards sits that step out (its Jacobian column dropped,
    the step solved again on the others) instead of being clamped after a step that counted on it.
    """

def self_collision(w: ArrayLike, p: ArrayLike, M: ArrayLike, q: ArrayLike, radii: ArrayLike,
                   margin: float = 0.0) -> tuple[NDArray[np.bool_], _F]:
    """Capsule self-collision at q (B, n) with radii (n,): (collides (B,) bool, min_distance (B,))."""

def segment_distance(a0: ArrayLike, a1: ArrayLike, b0: ArrayLike, b1: ArrayLike) -> float:
    """Distance between segments [a0, a1] and [b0, b1], each point (3,)."""

def canonicalize(w: ArrayLike, p: ArrayLike, lower: ArrayLike, upper: ArrayLike, M: ArrayLike) -> CanonicalDict:
    """Canonical form of the chain with limits lower <= upper (n,). ValueError for a zero-length chain."""

def reach(w: ArrayLike, p: ArrayLike, M: ArrayLike) -> float:
    """Canonical path length (axis points then tool) at the chain's zero."""

def fk_packed(w: ArrayLike, p: ArrayLike, M: ArrayLike, dof: ArrayLike, q: ArrayLike) -> _F:
    """FK of packed chains w, p (B, N, 3), M (B, 4, 4), dof (B,), one q (B, N) each: (B, 4, 4)."""

@overload
def dls_packed(w: ArrayLike, p: ArrayLike, M: ArrayLike, dof: ArrayLike, lower: ArrayLike, upper: ArrayLike,
               q0: ArrayLike, targets: ArrayLike, steps: int = 3, damping: float = 0.05, pos_weight: float = 1.0,
               rot_weight: float = 1.0, adaptive: bool = True, *, pos_tol: float = 0.0, rot_tol: float = 0.0,
               return_steps: Literal[False] = False) -> tuple[_F, _F, _F]: ...
@overload
def dls_packed(w: ArrayLike, p: ArrayLike, M: ArrayLike, dof: ArrayLike, lower: ArrayLike, upper: ArrayLike,
               q0: ArrayLike, targets: ArrayLike, steps: int = 3, damping: float = 0.05, pos_weight: float = 1.0,
               rot_weight: float = 1.0, adaptive: bool = True, *, pos_tol: float = 0.0, rot_tol: float = 0.0,
               return_steps: Literal[True]) -> tuple[_F, _F, _F, NDArray[np.int64]]: ...
def dls_packed(w: ArrayLike, p: ArrayLike, M: ArrayLike, dof: ArrayLike, lower: ArrayLike, upper: ArrayLike,
               q0: ArrayLike, targets: ArrayLike, steps: int = 3, damping: float = 0.05, pos_weight: float = 1.0,
               rot_weight: float = 1.0, adaptive: bool = True, *, pos_tol: float = 0.0, rot_tol: float = 0.0,
               return_steps: bool = False) -> tuple[_F, _F, _F] | tuple[_F, _F, _F, NDArray[np.int64]]:
    """DLS of packed chains, one start q0 (B, N) and target (B, 4, 4) each, limits (B, N); options and outputs
    as `dls` (errors (B, steps + 1))."""

def self_collision_packed(w: ArrayLike, p: ArrayLike, M: ArrayLike, dof: ArrayLike, q: ArrayLike, radii: ArrayLike,
                          margin: float = 0.0) -> tuple[NDArray[np.bool_], _F]:
    """Capsule self-collision of packed chains, one q (B, N) and radii (B, N) each."""

_F32 = NDArray[np.float32]

class _OneStepForward:
    """The one-step network's forward pass for one chain: `morphik.solve.fastpath.FastOneStep`'s C++ backend (build
    it with `FastOneStep(net, chain)`).

    weights: the network's safetensors bytes (`morphik.learn.weights.weights_bytes`), checked (CheckpointError);
    w, p (n, 3), lower, upper (n,), M (4, 4): the chain, encoded here as the C++ Solver encodes its robot. isa:
    "auto" (the fastest this CPU runs), "generic", "avx2" or "avx512"; ValueError for one not available here.
    int8: one target's pass on int8 weights with a scale per output column.
    """

    def __init__(self, weights: bytes, w: ArrayLike, p: ArrayLike, lower: ArrayLike, upper: ArrayLike,
                 M: ArrayLike, *, isa: str = "auto", int8: bool = False) -> None: ...
    @property
    def n_max(self) -> int: ...
    @property
    def n_mod(self) -> int: ...
    @property
    def isa(self) -> str:
        """The instruction set of the kernels in use: generic, avx2 or avx512."""
    @staticmethod
    def available_isas() -> list[str]:
        """Instruction sets compiled in that this CPU runs, best last (isa="auto" takes the last)."""
    def modulation(self, Tc: ArrayLike) -> _F32:
        """AdaLN modulation (B, n_mod) float32 of canonical targets Tc (B, 4, 4)."""
    def forward(self, Tc: ArrayLike, z: ArrayLike) -> _F32:
        """Normalised joint values (B, S, n_max) float32, unclamped, for canonical targets Tc (B, 4, 4) and noise
        z (B, S, n_max); large batches are split over get_num_threads() threads."""
    def angles(self, Tc: ArrayLike, z: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> _F:
        """forward mapped to joint angles (B, S, n) float64: the first n normalised values x as
        (lower + upper) / 2 + (upper - lower) / 2 * x, clamped to [lower, upper] (the seeds of one solve)."""


class Solver:
    """`morphik::Solver` (cpp/include/morphik/chain_solver.hpp) over an imported chain: every stage of a solve
    after the import in one call (`morphik.Solver.solve` without a geometry model). `weights`: a network's bytes in
    the C++ weights format (`morphik.weights.weights_bytes`), a weights file path, or None (the shipped prior);
    seeds "model" or "uniform" (no network: seeds are handed to `solve`); options: SolverOptions fields by name
    (plus samples, polish_steps, sample_polish_steps, seed, threads, isa). Errors: morphik.errors' classes."""

    def __init__(self, w: ArrayLike, p: ArrayLike, lower: ArrayLike, upper: ArrayLike, M: ArrayLike, nq: int,
                 idx_q: ArrayLike, continuous: ArrayLike, q_ref: ArrayLike, joint_names: list[str], name: str,
                 base: str, tip: str, *, weights: object = None, seeds: str = "model", options: dict = {}) -> None: ...
    def solve(self, targets: ArrayLike, *, noise: object = None, seeds: object = None, q_init: object = None,
              closest_to: object = None, polish_steps: int = 8, stream: int = 0, samples: int = 0,
              admissible: Optional[Callable[[_F], bool]] = None
              ) -> Optional[tuple[_F, _F, _F, _F, NDArray[np.bool_], Optional[tuple[_F, _F, _F, NDArray[np.bool_]]]]]:
        """B targets (B,4,4) in the base frame with the prior's noise (B,S,n_max) float32 (temperature applied) or
        canonical seeds (B,S,n), or `samples` S seeds per target drawn in C++ from `stream` by the seed source
        (the prior's noise at noise_scale, or uniform within the limits); q_init / closest_to (rows, nq), rows 1 or B;
        admissible: a veto q (nq,) -> bool asked of in-spec configurations (e.g. self-collision), False: not
        converged in any stage. With q_init and neither noise nor
        seeds: the q_init shortcut alone, None where it does not answer. Returns (q (B,nq), joint_angles
        (B,n), pos_err, rot_err, converged (B,), candidates): candidates None on the q_init shortcut, else
        (theta (B,S',n) canonical, pos_err (B,S'), rot_err (B,S'), converged (B,S'))."""
    def model_seeds(self, Tc: ArrayLike, z: ArrayLike) -> _F:
        """The prior's canonical seeds (B,S,n) for canonical targets Tc (B,4,4) and noise z (B,S,n_max) float32."""
    def to_canonical(self, T: ArrayLike) -> _F:
        """Targets (B,4,4) in the base frame -> the canonical frame (InvalidTarget if not rigid transforms)."""
    @property
    def n(self) -> int: ...
    @property
    def nq(self) -> int: ...
    @property
    def n_max(self) -> int: ...
    @property
    def scale(self) -> float: ...
    @property
    def isa(self) -> str: ...
    @property
    def canonical(self) -> CanonicalDict:
        """The canonical chain and its maps: dict(w, p, lower, upper, M, base, flips, offsets, scale)."""
