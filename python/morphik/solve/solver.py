"""`Solver`: Pinocchio model in, accurate and diverse Pinocchio configurations out.

A thin stateful wrapper over public stages, batched end to end:

1. **import** (`importers.import_chain`): the base->tip chain, checked (joint types, mimic joints, DoF);
2. **canonical form** (C++): computed once; targets are mapped into the canonical frame;
3. **seeds** (`morphik.solve.seeds`): `samples` starting configurations per target from the model, uniform within
   the limits, or any `SeedSource`;
4. **polish** (`morphik.solve.polish.Polisher`): C++ DLS on the seeds, best first by their own errors until one
   is in spec and polishes exactly (`SolverOptions.lazy_polish`; off: every seed); targets no seed reached get
   `refine_steps` more on their best `refine_candidates`, then `restarts` uniform restarts (the same for
   every seed source, so comparisons are fair);
5. **select** (C++): the most accurate in-spec sample, or the in-spec sample nearest a reference configuration
   (`closest_to`), then `final_steps` DLS steps on the selected ones;
6. **map back** to the robot's joint convention and Pinocchio's q.

`q_init` is the tracking path: it is checked first and returned unchanged when it already solves the target,
polished when it nearly does, and otherwise joins the candidates.

`solve` is one call of the C++ `morphik::Solver` (`_core.Solver`, the same class C++ programs use): Python draws
the call's stream from its generator (and the seeds, for a seed source of the caller's), and C++ runs the
canonical map, the q_init shortcut, the forward pass, the candidate pipeline, the selection and the map back to
Pinocchio's q. With a geometry model, Pinocchio's collision check is the pipeline's veto: an in-spec candidate
in self-collision counts as unsolved in every stage (so it gets the rescue, and selection passes it over).
"""
from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Optional, Union

import numpy as np

import morphik._core as _core
from .._defaults import SOLVER_DEFAULTS as _DEFAULTS
from ..robot.chain import PackedChains, network_view, pack
from ..robot.poses import as_poses
from .polish import Polisher
from .seeds import MODEL_CHUNK, ConfigurationSeeds, ModelSeeds, SeedSource, UniformSeeds
from .select import wrapped_distance
from ..robot.symmetry import ChainSymmetries
from ..errors import InvalidArgument

if TYPE_CHECKING:  # torch loads with the first network (model seeds), not with `import morphik`
    import torch

__all__ = ["Solver", "SolverOptions", "IKResult", "SampleSet", "distinct_solutions", "SAMPLE_POLISH_STEPS",
           "POLISH_STEPS", "MODEL_SAMPLES", "UNIFORM_SAMPLES"]

MODEL_SAMPLES: int = _DEFAULTS["model_samples"]
"""Default seeds per target of a model-seeded `solve()`: 2 since 0.12. With the active set in every DLS step,
2 seeds solve every target 4 do and are the model's fastest at one target (0.92-0.93 of 4 seeds' median against
uniform seeds, dev and example-robot-data arms) and at 512 (1.10-1.14x 4 seeds' throughput); 1 seed is as fast
at one target and slower at 512 (results/seed_budget.md, 0.12). 4 from 0.8 to 0.11."""
UNIFORM_SAMPLES: int = _DEFAULTS["uniform_samples"]
"""Default seeds per target of a `solve()` with uniform or custom seeds (the baseline's own default): 12 since
0.12, tuned for uniform seeds on their own. With the active set, 12 are faster than 16 at one target (0.88-0.93
of the median, mean 0.036-0.042 against 0.062-0.067 ms) and at 512 (1.03-1.06x); 8 are as fast at one target
and no faster at 512 (results/seed_budget.md, 0.12). 16 until 0.11."""

POLISH_STEPS: int = _DEFAULTS["polish_steps"]
"""Default DLS steps on each seed a `solve()` polishes, for either seed source. Under the lazy polish a seed in
spec after these steps ends the solve, so more steps per seed mean fewer seeds polished and fewer targets sent
to the rescue: 8 against 3 is 1.2-1.4x faster with model seeds and about 2x with uniform ones, at one target
and at 512 (results/seed_budget.md)."""
SAMPLE_POLISH_STEPS: int = _DEFAULTS["sample_polish_steps"]
"""Default DLS steps of `Solver.sample` (results/polish_budget.md: 3 steps leave many 6-DoF targets without a
solution). 12 since 0.8: `check.py sample` on the dev set, alternating in one sitting, gave 1.20-1.35x time-matched
uniform seeds on the unsaturated poses in 5 runs, against 1.00-1.13x at 10 (results/noise_scale.md, 0.8)."""


@dataclass
class SolverOptions:
    """Tolerances and knobs of `Solver` (lengths in the robot's unit, usually metres). The defaults are the C++
    `morphik::SolverOptions`' (`_core.solver_defaults()`), so the Python and C++ solvers cannot disagree.

    Attributes:
        samples: seeds per target of `solve()` when the call does not say; None: `MODEL_SAMPLES` (2) with model
            seeds, whose seeds land near a solution, and `UNIFORM_SAMPLES` (12) with uniform or custom seeds
            (the measured table: results/seed_budget.md).
        position_tolerance: a solution converges within this position error [m].
        orientation_tolerance: ... and this orientation error [rad] (default 1 degree).
        position_weight, orientation_weight: weights of the two error components in the DLS step, the
            convergence test and the selection score; 0 ignores a component (orientation_weight=0: a
            position-only target).
        flow_steps: Euler steps of a flow model per sample (a one-step model ignores it).
        damping: DLS damping lambda, in units of the robot's reach (the polish runs on the unit-length
            canonical chain, so one value suits every robot size).
        refine_steps: extra DLS steps for targets that no seed reached after `polish_steps` (0 disables).
        refine_candidates: how many of a failing target's best seeds get those extra steps.
        restarts: targets still failing after the refinement get this many fresh seeds, uniform within the
            limits, polished `restart_steps` steps (20: on hard targets a start succeeds 18.6% of the time at
            20 steps and 23.6% at 60, so short starts cost less per success; results/seed_budget.md, 0.8); they
            replace the target's worst samples (0 disables).
            A last resort, as TRAC-IK's random restarts: it costs time only on hard targets. Up to
            `restart_rounds` rounds, each on the targets the previous ones left unsolved (0.3-0.4% of the dev
            arms' targets after one round, with either seed source).
        final_steps: DLS steps on each selected solution (B of them, cheap), taking converged solutions from
            the tolerance down to machine precision (adaptive damping converges quadratically there; a solution
            stops stepping once its errors are below 1e-11 of the reach and 1e-11 rad). A target that no
            candidate reached keeps its best effort, and one far from spec (over 10 tolerances: beyond reach, or
            an orientation the arm cannot take) gets at most 5 of these steps, which keeps a batch of unreachable
            targets within about 5x the time of a reachable one (`morphik precision`).
        final_candidates: where the selected solution stops short of machine precision (a slow basin, a joint
            limit in the way), the next in-spec candidates, best first, get the same final polish, up to this
            many in all; the most accurate result is returned.
        restart_targets, restart_share, restart_yield: the rescue's bound per `solve` call. The targets that no
            seed reached get the refinement and the restarts in chunks of `max(restart_targets, ceil(restart_share
            * B))`, those nearest to spec first; the next chunk starts only while at least `restart_yield` of the
            last one got solved. A batch of unreachable targets then costs a bounded multiple of a reachable
            batch (one chunk), a batch the seeds serve badly still gets every rescue, and the bound is a count,
            not a time: a given seed reproduces the same result.
        early_stop: each sample stops iterating once it is within the tolerances.
        active_set: every DLS step of the solve freezes a joint at its limit that the step pushes outwards (its
            Jacobian column dropped, the step solved again on the others) instead of clamping it after a step
            that counted on it. A seed clamped at a limit then keeps converging instead of stalling there and
            sending its target to the refinement and the restarts (results/active_set.md). The final polish
            always uses it; False: the plain clamped step.
        lazy_polish: `solve()` polishes the seeds best first by their own errors and returns the first that is
            in spec after `polish_steps` and polishes to machine precision; the refinement of a failing target
            stops the same way, and so does each round of restarts (at its first start that does). A good
            prior's best seed is usually that one, so the other seeds
            cost one FK each (the seeds left unpolished keep their raw errors in `IKResult.samples`). Where no
            candidate does, every seed is polished and the stages run exactly as without it. False: every seed polished,
            the most accurate one selected (same convergence; the pick may differ). `closest_to` and
            `sample()` polish every seed either way.
        seed: default seed of a call's random draws (None: a fresh draw every call); `seed=` of a call wins.
        threads: torch threads for the model (None: leave torch's setting alone; switching per call costs).
        noise_scale: the one-step prior's temperature: its noise draws are `noise_scale * N(0, I)` (a flow
            model's ODE always starts from N(0, I)). Above 1 spreads the samples over more solution branches
            at fewer samples in spec; 1.25 measured best on the dev arms (results/noise_scale.md).
        sample_noise_scale: the same temperature for `sample()`, which explores rather than solves: a hotter
            prior spreads its samples over more solution branches (None: `noise_scale`; 4.0 measured best for
            distinct arm shapes, results/noise_scale.md).
        sample_symmetries: `sample()` maps each sample through the chain's exact symmetries at random
            (`symmetry.ChainSymmetries`): the flip of each spherical wrist or shoulder (three axes through one
            point) and, with `sample(turns=True)`, whole turns (2 pi k, uniformly among those within the limits).
            The same pose exactly, another configuration; for either seed source.
        bf16: run the model in torch with bfloat16 (GPUs); on the CPU the compiled float32 forward pass is faster.
        int8: the compiled forward pass reads the weights as int8 with a scale per output column (x86-64 with
            AVX2, every batch since 0.15; with AVX-512 VNNI its inputs rounded to 8 bits per row): they stay in a
            core's L2 cache, so a single solve is faster and a batch of 512 on AVX2 about 1.1x, and the seeds move
            by the rounding only (raw accuracy unchanged within noise: results/forward_int8.md). False: the weights
            as stored (half precision for the shipped prior), bit for bit as torch within float32 rounding.
    """

    samples: Optional[int] = None
    position_tolerance: float = _DEFAULTS["position_tolerance"]
    orientation_tolerance: float = _DEFAULTS["orientation_tolerance"]
    position_weight: float = _DEFAULTS["position_weight"]
    orientation_weight: float = _DEFAULTS["orientation_weight"]
    flow_steps: int = 10
    damping: float = _DEFAULTS["damping"]
    refine_steps: int = _DEFAULTS["refine_steps"]
    refine_candidates: int = _DEFAULTS["refine_candidates"]
    restarts: int = _DEFAULTS["restarts"]
    restart_steps: int = _DEFAULTS["restart_steps"]
    restart_rounds: int = _DEFAULTS["restart_rounds"]
    final_steps: int = _DEFAULTS["final_steps"]
    final_candidates: int = _DEFAULTS["final_candidates"]
    restart_targets: int = _DEFAULTS["restart_targets"]
    restart_share: float = _DEFAULTS["restart_share"]
    restart_yield: float = _DEFAULTS["restart_yield"]
    early_stop: bool = _DEFAULTS["early_stop"]
    active_set: bool = _DEFAULTS["active_set"]
    lazy_polish: bool = _DEFAULTS["lazy_polish"]
    seed: Optional[int] = None
    threads: Optional[int] = None
    noise_scale: float = _DEFAULTS["noise_scale"]
    sample_noise_scale: Optional[float] = _DEFAULTS["sample_noise_scale"]
    sample_symmetries: bool = _DEFAULTS["sample_symmetries"]
    bf16: bool = False
    int8: bool = _DEFAULTS["int8"]


class SampleSet:
    """Polished samples: `q (..., S, nq)`, `joint_angles (..., S, n)`, errors and `converged (..., S)`.

    One target gives arrays `(S, ...)`; B targets give `(B, S, ...)`. Configurations are mapped to the
    robot's convention on first access (a solve keeps all its samples at no cost until then).
    """

    def __init__(self, theta: np.ndarray, position_error: np.ndarray, orientation_error: np.ndarray,
                 converged: np.ndarray, to_user: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                 continuous: Optional[np.ndarray] = None):
        self._theta, self._to_user = theta, to_user
        self.position_error, self.orientation_error, self.converged = position_error, orientation_error, converged
        self.continuous = continuous
        self._angles: Optional[np.ndarray] = None
        self._q: Optional[np.ndarray] = None

    def _mapped(self) -> None:
        if self._q is None:
            shape = self._theta.shape
            a, q = self._to_user(self._theta.reshape(-1, shape[-1]))
            self._angles, self._q = a.reshape(shape), q.reshape(*shape[:-1], -1)

    @property
    def q(self) -> np.ndarray:
        """Pinocchio configurations `(..., S, nq)`."""
        self._mapped()
        return self._q

    @property
    def joint_angles(self) -> np.ndarray:
        """The chain's joint angles `(..., S, n)` [rad] in the robot's own convention."""
        self._mapped()
        return self._angles

    @property
    def in_spec(self) -> np.ndarray:
        """Alias of `converged` (the name before 0.2)."""
        return self.converged

    def __len__(self) -> int:
        return int(self.converged.shape[-1])

    def distinct(self, threshold: float = 0.25, turns: bool = False) -> Union[np.ndarray, list]:
        """Indices of converged samples that differ from every other kept one by >= `threshold` rad in some
        joint; a list of index arrays for B targets.

        By default the count is of distinct **arm shapes**: every joint is compared modulo 2 pi, since a
        configuration a whole turn away draws the same arm. `turns=True` counts in joint space, as the paper
        does: only continuous joints are compared modulo 2 pi, so a +-2 pi joint's whole turns count apart
        (what cable routing or a motion planner may care about)."""
        if self.converged.ndim == 2:
            return [self._distinct(a, c, threshold, turns) for a, c in zip(self.joint_angles, self.converged)]
        return self._distinct(self.joint_angles, self.converged, threshold, turns)

    def _distinct(self, angles: np.ndarray, ok: np.ndarray, threshold: float, turns: bool) -> np.ndarray:
        idx = np.flatnonzero(ok)
        periodic = self.continuous if turns else np.ones(angles.shape[-1], dtype=bool)
        return idx[distinct_solutions(angles[idx], threshold, periodic)]


@dataclass
class IKResult:
    """One solution per target.

    Attributes:
        q: (B, model.nq) Pinocchio configurations (continuous joints as cos/sin, joints off the chain at q_ref).
        joint_angles: (B, n) the chain's joint angles [rad] in the robot's own convention.
        position_error: (B,) [m]; orientation_error: (B,) [rad].
        converged: (B,) within `SolverOptions` tolerances (and collision-free when a geometry model is given).
        samples: every candidate of the solve (`SampleSet`, `(B, K, ...)`; None on the `q_init` fast path).
    """

    q: np.ndarray
    joint_angles: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    converged: np.ndarray
    samples: Optional[SampleSet] = None

    def __len__(self) -> int:
        return int(self.q.shape[0])


def distinct_solutions(q: np.ndarray, threshold: float = 0.25, continuous: Optional[np.ndarray] = None) -> np.ndarray:
    """Greedy selection of rows of `q (S,n)` that differ from all selected ones by >= threshold in one joint
    (columns flagged in `continuous` compared modulo 2 pi; all of them for arm shapes)."""
    kept: list[int] = []
    for i in range(q.shape[0]):
        if not kept or np.all(wrapped_distance(q[kept], q[i], continuous).max(axis=1) >= threshold):
            kept.append(i)
    return np.asarray(kept, dtype=np.int64)


class Solver:
    """Neural IK seeds + C++ DLS polishing for one base->tip chain of a Pinocchio model.

    Args:
        model: a `pinocchio.Model`, or a URDF path (its `<mimic>` tags are checked; a `pinocchio.Model`
            carries mimic joints only when it was built with `mimic=True`).
        tip: the tool frame; base: the base frame (default: the model root).
        checkpoint: a checkpoint path, or a loaded network (default: the shipped checkpoint).
        device: torch device of the network.
        options: `SolverOptions`.
        geometry_model: optional `pinocchio.GeometryModel` with collision pairs: solutions in self-collision
            (`pinocchio.computeCollisions`, the C++ stages' veto) count as not converged in every stage, so
            their targets get the refinement and restarts, and they are never selected.
        q_ref: configuration of the joints off the chain (default: neutral).
        adapt: use this robot's fine-tuned weights from the cache (keyed by the canonical fingerprint and the
            base weights), or fine-tune for the default budget first and cache them.
        seeds: where the `samples` seeds come from: "model" (the network), "uniform" (uniform within the
            limits: the baseline), or any `SeedSource` callable `(Tc, samples, rng) -> theta`.
    """

    def __init__(self, model: Any, tip: str, base: Optional[str] = None, checkpoint: Any = None,
                 device: Union[str, torch.device] = "cpu", options: Optional[SolverOptions] = None,
                 geometry_model: Any = None, q_ref: Optional[np.ndarray] = None, adapt: bool = False,
                 seeds: Union[str, SeedSource] = "model"):
        from ..robot.importers import import_chain

        if isinstance(seeds, str) and seeds not in ("model", "uniform"):
            raise InvalidArgument(f"seeds must be 'model', 'uniform' or a seed source, got {seeds!r}")
        self.urdf_path = os.fspath(model) if isinstance(model, (str, os.PathLike)) else None
        self.pin_model, self.chain = import_chain(model, tip, base=base, q_ref=q_ref)
        self.tip, self.base = tip, base
        self.options = options or SolverOptions()
        self.device = device  # a torch device or its name; used when the network loads
        self.canonical = self.chain.canonical()
        self._base_inv = np.linalg.inv(self.canonical.base)
        self._net_chain = network_view(self.canonical.chain)  # ranges of more than a turn, as the network learnt
        self._packed = pack([self._net_chain])
        o = self.options
        self.polisher = Polisher(self.canonical, damping=o.damping, position_tolerance=o.position_tolerance,
                                 orientation_tolerance=o.orientation_tolerance, position_weight=o.position_weight,
                                 orientation_weight=o.orientation_weight, early_stop=o.early_stop,
                                 active_set=o.active_set)
        self.uniform = UniformSeeds(self.canonical.chain)
        self.geometry_model = geometry_model
        self._geometry_data = geometry_model.createData() if geometry_model is not None else None
        self._collision_lock = threading.Lock()
        self._pin_data = self.pin_model.createData()
        self._continuous = np.asarray(getattr(self.chain.pinocchio_map, "continuous", np.zeros(self.chain.n, bool)))
        self._lower, self._upper = self.chain.lower, self.chain.upper
        cc = self.canonical.chain
        self.symmetries = ChainSymmetries.of_chain(cc.w, cc.p, cc.lower, cc.upper, self._continuous)
        self._flips = ChainSymmetries(cc.lower, cc.upper, np.zeros(0, np.int64), self.symmetries.triples)
        self.checkpoint = checkpoint
        self._cpp: Any = None  # the C++ Solver that runs solve(); `_cpp_noise`: it takes the prior's noise
        self._cpp_noise = False
        self._fresh = np.random.default_rng()
        self._seed_kind = seeds if isinstance(seeds, str) else "custom"
        self._custom_seeds = None if isinstance(seeds, str) else seeds
        self._net = None
        self._model_seeds: Optional[ModelSeeds] = None
        self._sample_seeds: Optional[ModelSeeds] = None
        if seeds == "model" or adapt:
            self._install(self._load_net(checkpoint))
        if self._cpp is None:  # uniform or custom seeds, or a network C++ does not run: seeds handed over
            self._cpp = self._cpp_solver("uniform")
        self.adapt_cache_hit: Optional[bool] = None  # set by adapt=True: whether cached weights were found
        if adapt:
            from ..learn.finetune import adapted_network

            net, self.adapt_cache_hit = adapted_network(self._net, self._packed, self.canonical.fingerprint())
            self._install(net)

    # the network ----------------------------------------------------------------------------------
    @property
    def net(self) -> Optional[torch.nn.Module]:
        """The network behind `seeds="model"` (loaded lazily for other seed sources)."""
        if self._net is None:
            self._install(self._load_net(self.checkpoint))
        return self._net

    @property
    def default_samples(self) -> int:
        """Seeds per target of a `solve()` that does not say: `SolverOptions.samples`, else by seed source."""
        if self.options.samples is not None:
            return _count(self.options.samples, "SolverOptions.samples")
        return MODEL_SAMPLES if self._seed_kind == "model" else UNIFORM_SAMPLES

    @property
    def packed(self) -> PackedChains:
        """The canonical chain as the network sees it (`network_view`: each range at most one turn), packed as
        the network and the training code take it."""
        return self._packed

    @property
    def sample_seed_source(self) -> SeedSource:
        """The seeds of `sample()`: the seed source, with model seeds at `SolverOptions.sample_noise_scale`."""
        if self._seed_kind == "model":
            _ = self.seed_source
            return self._sample_seeds
        return self.seed_source

    @property
    def seed_source(self) -> SeedSource:
        """The stage that draws the `samples` seeds of every solve and sample call."""
        if self._seed_kind == "uniform":
            return self.uniform
        if self._seed_kind == "custom":
            return self._custom_seeds
        if self._model_seeds is None:
            _ = self.net
        return self._model_seeds

    def _load_net(self, checkpoint: Any) -> torch.nn.Module:
        import torch

        from ..learn.checkpoint import load_checkpoint

        if isinstance(checkpoint, torch.nn.Module):
            return checkpoint.to(self.device).eval()
        return load_checkpoint(checkpoint, device=self.device)

    def _cpp_solver(self, kind: str, weights: Optional[bytes] = None) -> Any:
        """The C++ Solver of this chain with these options: kind "model" (the network's weights in the C++
        format) or "uniform" (no network: the seeds come from Python)."""
        o, c, m = self.options, self.chain, self.chain.pinocchio_map
        options = dict(position_tolerance=o.position_tolerance, orientation_tolerance=o.orientation_tolerance,
                       position_weight=o.position_weight, orientation_weight=o.orientation_weight, damping=o.damping,
                       refine_steps=o.refine_steps, refine_candidates=o.refine_candidates, restarts=o.restarts,
                       restart_steps=o.restart_steps, restart_rounds=o.restart_rounds, final_steps=o.final_steps,
                       final_candidates=o.final_candidates, restart_targets=o.restart_targets,
                       restart_share=o.restart_share, restart_yield=o.restart_yield, early_stop=o.early_stop,
                       active_set=o.active_set, lazy_polish=o.lazy_polish, noise_scale=o.noise_scale, int8=o.int8, threads=0)
        return _core.Solver(c.w, c.p, c.lower, c.upper, c.M, m.nq, m.idx_q, m.continuous, m.q_ref,
                            list(c.joint_names or [f"joint{i}" for i in range(c.n)]), c.name, self.base or "",
                            self.tip, weights=weights, seeds=kind, options=options)

    def _install(self, net: torch.nn.Module) -> None:
        from .fastpath import compiled_pass_runs

        self._net = net.eval()
        cpp = None
        import torch

        if compiled_pass_runs(net) and torch.device(self.device).type == "cpu" and not self.options.bf16:
            from ..learn.weights import weights_bytes

            cpp = self._cpp_solver("model", weights_bytes(net.state_dict(), net.config_dict(), "F32"))
            self._cpp, self._cpp_noise = cpp, True
        elif self._cpp_noise:  # a network C++ does not run replaces one it did
            self._cpp, self._cpp_noise = self._cpp_solver("uniform"), False
        self._model_seeds = ModelSeeds(net, self.canonical.chain, flow_steps=self.options.flow_steps,
                                       threads=self.options.threads, bf16=self.options.bf16,
                                       noise_scale=self.options.noise_scale, cpp=cpp, packed=self._packed)
        hot = self.options.sample_noise_scale
        self._sample_seeds = self._model_seeds if hot is None else self._model_seeds.with_noise_scale(hot)

    # stages -----------------------------------------------------------------------------------------
    def rng(self, seed: Optional[int] = None) -> np.random.Generator:
        """The generator of one call: `seed`, else `SolverOptions.seed`, else fresh entropy."""
        if seed is None and self.options.seed is None:
            return self._fresh  # one stream for the solver's life: every call a fresh draw, no entropy read per call
        return np.random.default_rng(self.options.seed if seed is None else seed)

    def to_canonical(self, targets: Any) -> tuple[np.ndarray, np.ndarray]:
        """Validated targets `(B,4,4)` in the base frame and the same poses in the canonical frame."""
        T = as_poses(targets)
        Tc = self._base_inv @ T
        Tc[:, :3, 3] *= self.canonical.scale
        return T, Tc

    def polish_canonical(self, theta: np.ndarray, Tc: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The polish stage on canonical angles `theta (K,n)` towards `Tc (K,4,4)`: (theta, pos_err [m], ori_err [rad])."""
        return self.polisher(theta, Tc, steps)

    def to_user(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Canonical angles `(K,n)` -> (the robot's joint angles `(K,n)`, Pinocchio q `(K,nq)`), inside the limits."""
        angles = np.clip(self.canonical.to_original_q(theta), self._lower, self._upper)
        return angles, self.chain.pinocchio_map.to_pinocchio_q(angles)

    def from_user(self, q: Any, batch: int) -> np.ndarray:
        """Pinocchio configurations `(nq,)` or `(B,nq)` -> canonical angles `(batch, n)`."""
        angles = self.chain.from_pinocchio_q(np.asarray(q, dtype=np.float64))
        if angles.shape[0] not in (1, batch):
            raise InvalidArgument(f"{angles.shape[0]} configurations for {batch} targets")
        return np.array(np.broadcast_to(self.canonical.to_canonical_q(angles), (batch, self.chain.n)))

    def _admissible(self, q: np.ndarray) -> bool:
        """The C++ stages' veto with a geometry model: one Pinocchio configuration free of self-collision
        (under a lock: the stages may ask from several threads, and the Pinocchio data is shared)."""
        import pinocchio as pin

        with self._collision_lock:
            return not pin.computeCollisions(self.pin_model, self._pin_data, self.geometry_model,
                                             self._geometry_data, q, True)

    def _collision_free(self, q_pin: np.ndarray) -> np.ndarray:
        """`_admissible` of each Pinocchio configuration of `q_pin (B,nq)`."""
        return np.array([self._admissible(q) for q in q_pin], dtype=bool)

    def _converged(self, theta: np.ndarray, ep: np.ndarray, eo: np.ndarray) -> np.ndarray:
        """In spec, and collision-free when a geometry model is given; any leading shape."""
        ok = self.polisher.in_spec(ep, eo)
        if self.geometry_model is not None and ok.any():
            flat = ok.reshape(-1)
            th = theta.reshape(-1, theta.shape[-1])
            flat[flat] = self._collision_free(self.to_user(th[flat])[1])
            ok = flat.reshape(ok.shape)
        return ok

    # public calls ----------------------------------------------------------------------------------
    def solve(self, targets: Any, samples: Optional[int] = None, polish_steps: int = POLISH_STEPS, closest_to: Optional[Any] = None,
              q_init: Optional[Any] = None, seed: Optional[int] = None) -> IKResult:
        """One configuration per target (a `pinocchio.SE3`, a list of them, (4,4) or (B,4,4) in the base frame).

        Args:
            samples: seeds per target from the seed source (None: `SolverOptions.samples`, whose default depends
                on the seed source: 2 model seeds, 12 uniform ones).
            polish_steps: DLS steps on each seed polished (`POLISH_STEPS`, 8; every seed, or best first until one converges:
                `SolverOptions.lazy_polish`); 0 returns the raw best-of-`samples` seeds (no DLS, no
                refinement, no restarts, no final polish).
            closest_to: a Pinocchio q `(nq,)` or `(B,nq)`: pick the converged candidate nearest to it in joint
                space (continuous joints modulo 2 pi) instead of the most accurate one; the configuration
                itself, polished, is one of the candidates.
            q_init: Pinocchio q `(nq,)` or `(B,nq)` to track from: returned unchanged where it already solves
                the target, returned polished where `polish_steps` bring it in spec, a candidate otherwise.
            seed: seed of this call's random draws (None: `SolverOptions.seed`, else fresh).

        Unreachable targets come back with `converged=False` and the best effort.
        """
        samples = self.default_samples if samples is None else _count(samples, "samples")
        polish_steps = _count(polish_steps, "polish_steps", 0)
        return self._solve_cpp(targets, samples, polish_steps, closest_to, q_init, seed)

    def _solve_cpp(self, targets: Any, samples: int, polish_steps: int, closest_to: Optional[Any],
                   q_init: Optional[Any], seed: Optional[int]) -> IKResult:
        """`solve`: the call's random draws here, every stage in one C++ call (with a geometry model, its
        collision check vetoes in-spec candidates there)."""
        T = _pose_array(targets)
        B = T.shape[0]
        q_init, closest_to = _configurations(q_init), _configurations(closest_to)
        in_cpp = self._cpp_noise or self._seed_kind == "uniform"  # the seeds are drawn in C++
        veto = None if self.geometry_model is None else self._admissible
        if q_init is not None and not in_cpp:  # a Python seed source is only called when q_init does not answer
            out = self._cpp.solve(T, q_init=q_init, polish_steps=polish_steps, admissible=veto)
            if out is not None:
                return IKResult(*out[:5])
        rng = self.rng(seed)
        stream = call_stream(rng)
        if in_cpp:  # the seed source's own draws, in C++ from `stream`
            draws: dict = dict(samples=samples)
        else:  # a seed source of the caller's, or a network that C++ does not run
            Tc = self._cpp.to_canonical(T)
            draws = dict(seeds=np.ascontiguousarray(self.seed_source(Tc, samples, rng).reshape(B, samples, -1)))
        q, angles, ep, eo, ok, cand = self._cpp.solve(
            T, q_init=q_init, closest_to=closest_to, polish_steps=polish_steps, stream=stream, admissible=veto,
            **draws)
        samples_set = None if cand is None else SampleSet(*cand, self.to_user, self._continuous)
        return IKResult(q=q, joint_angles=angles, position_error=ep, orientation_error=eo, converged=ok,
                        samples=samples_set)

    def sample(self, target: Any, n: int = 128, polish_steps: int = SAMPLE_POLISH_STEPS,
               seed: Optional[int] = None, turns: bool = False) -> SampleSet:
        """Null-space exploration: `n` polished samples per target, with errors and a `converged` mask.

        One target (a `pinocchio.SE3`, (4,4) or (1,4,4)) gives arrays `(n, ...)`; B > 1 targets give
        `(B, n, ...)`. Large
        `n` runs in chunks, so memory stays bounded. No refinement and no restarts: every sample is a seed of
        the seed source (model seeds at `SolverOptions.sample_noise_scale`), polished `polish_steps` DLS steps.
        With `SolverOptions.sample_symmetries`, each sample then takes the flips of the chain's spherical wrists
        and shoulders at random; `turns=True` also spreads the joints with more than a turn of range over their
        whole turns (the same arm shape, another configuration: for cable routing or planning).
        """
        n, polish_steps = _count(n, "n"), _count(polish_steps, "polish_steps", 0)
        T, Tc = self.to_canonical(target)
        single = T.shape[0] == 1
        B, dof = T.shape[0], self.chain.n
        rng = self.rng(seed)
        theta = np.empty((B, n, dof))
        ep, eo = np.empty((B, n)), np.empty((B, n))
        chunk = max(1, MODEL_CHUNK // B)
        for k in range(0, n, chunk):
            kk = min(n, k + chunk) - k
            th = self.sample_seed_source(Tc, kk, rng).reshape(B * kk, dof)
            Tk = np.repeat(Tc, kk, axis=0)
            th, e_p, e_o = self.polisher(th, Tk, polish_steps)
            theta[:, k:k + kk], ep[:, k:k + kk], eo[:, k:k + kk] = th.reshape(B, kk, dof), e_p.reshape(B, kk), e_o.reshape(B, kk)
        maps = self.symmetries if turns else self._flips
        if self.options.sample_symmetries and maps:  # exact maps; the errors reported are the mapped samples'
            theta = maps.spread(theta, rng)
            e_p, e_o = self.polisher.errors(theta.reshape(B * n, dof), np.repeat(Tc, n, axis=0))
            ep, eo = e_p.reshape(B, n), e_o.reshape(B, n)
        ok = self._converged(theta, ep, eo)
        if single:
            return SampleSet(theta[0], ep[0], eo[0], ok[0], self.to_user, self._continuous)
        return SampleSet(theta, ep, eo, ok, self.to_user, self._continuous)

    def polish(self, q: Any, targets: Any, steps: int = 3) -> IKResult:
        """The C++ DLS alone, from Pinocchio configurations `q (B,nq)` towards `targets`."""
        T, Tc = self.to_canonical(targets)
        theta = self.from_user(q, T.shape[0])
        theta, ep, eo = self.polisher(theta, Tc, _count(steps, "steps", 0))
        angles, q_pin = self.to_user(theta)
        return IKResult(q=q_pin, joint_angles=angles, position_error=ep, orientation_error=eo,
                        converged=self._converged(theta, ep, eo))

    def finetune(self, steps: Optional[int] = None, progress: bool = True,
                 save: Optional[Union[str, os.PathLike]] = None, **kwargs: Any) -> dict:
        """Fine-tune the network to this robot alone and install the result (what `adapt=True` spends by default).

        `steps` None: the default budget (`morphik.learn.finetune.adapt_steps(net)`). Interrupting keeps the last good
        weights; `save` writes a checkpoint `Solver(..., checkpoint=save)` loads, and for a one-step network the
        same weights beside it as `<save>.safetensors` for C++ (`SolverOptions::weights`). Returns a summary.

        `kwargs` go to `morphik.learn.finetune.finetune_network` (batch_size, lr, draws, ema_decay, seed, ...);
        `anchor=` sets a one-step network's objective weights (`morphik.learn.training.anchored.AnchorConfig`, or a
        dict of its fields): `{"lambda_anchor": 2, "w_ori": 2}` took six real arms from 3.0% of reach / 28 deg raw
        to 3.4% / 22 deg, with 4% fewer distinct arm shapes in `sample()` (results/orientation.md, section 13)."""
        from ..learn.finetune import finetune_network, save_finetuned

        net, summary = finetune_network(self.net, self._packed, steps=steps,
                                        progress=progress, **kwargs)
        self._install(net)
        if save is not None:
            save_finetuned(net, save, summary)
            from ..learn.onestep import OneStepIK

            if isinstance(net, OneStepIK):  # the same weights for C++ (SolverOptions::weights), beside the .pt
                from ..learn.weights import save_weights, weights_path_of

                save_weights(net, weights_path_of(save))
        return summary

    def forward(self, q: Any) -> np.ndarray:
        """Tip poses `(B,4,4)` in the base frame for Pinocchio configurations `q (B,nq)`."""
        return self.chain.fk(self.chain.from_pinocchio_q(q))

    def errors(self, q: Any, targets: Any) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and orientation [rad] errors of Pinocchio configurations against targets."""
        from ..robot.chain import pose_error

        return pose_error(self.forward(q), as_poses(targets))


def call_stream(rng: np.random.Generator) -> int:
    """The 62-bit stream of one solve's draws in C++, from the call's generator (its raw bits: a quarter of the
    time of `rng.integers`, which a single-target solve notices)."""
    return int(rng.bit_generator.random_raw()) >> 2


def _pose_array(targets: Any) -> np.ndarray:
    """Targets as a float64 array `(B,4,4)`: one `pinocchio.SE3`, a list of them, (4,4) or (B,4,4). Their values
    are checked by the C++ Solver (InvalidTarget); a wrong shape goes through `as_poses` for its message."""
    if type(targets).__name__ == "SE3" and hasattr(targets, "homogeneous"):
        return np.asarray(targets.homogeneous, dtype=np.float64)[None]
    if isinstance(targets, (list, tuple)) and targets and all(type(t).__name__ == "SE3" for t in targets):
        return np.stack([np.asarray(t.homogeneous, dtype=np.float64) for t in targets])
    try:
        T = np.asarray(targets, dtype=np.float64)
    except (TypeError, ValueError):
        return as_poses(targets)
    if T.ndim == 2:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4) or T.shape[0] == 0:
        return as_poses(targets)
    return np.ascontiguousarray(T)


def _configurations(q: Any) -> Optional[np.ndarray]:
    """Pinocchio configurations `(nq,)` or `(B,nq)` as a float64 `(rows, nq)` array (None stays None)."""
    if q is None:
        return None
    q = np.asarray(q, dtype=np.float64)
    return q[None] if q.ndim == 1 else q


def _count(x: Any, name: str, minimum: int = 1) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < minimum:
        raise InvalidArgument(f"{name} must be an integer >= {minimum}, got {x!r}")
    return int(x)
