"""`Solver`: Pinocchio model in, accurate and diverse Pinocchio configurations out.

Pipeline, batched end to end: canonicalise the chain once; map targets into the canonical frame; draw
`samples` seeds per target from the flow model; polish every seed with the C++ DLS; targets without a
converged seed after `polish_steps` get `SolverOptions.refine_steps` more DLS steps on their best
`refine_candidates` seeds, then `restarts` random restarts if still failing; select per target the best
converged seed (or the converged seed nearest `closest_to`); map back to the robot's joint convention and
Pinocchio's q.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence, Union

import numpy as np
import torch

from .chain import MAX_DOF, MIN_DOF, Chain, pack, pose_error
from .errors import InvalidChain, InvalidTarget

__all__ = ["Solver", "SolverOptions", "IKResult", "SampleSet", "as_poses", "distinct_solutions"]


@dataclass
class SolverOptions:
    """Tolerances and knobs of `Solver` (lengths in the robot's unit, usually metres).

    Attributes:
        position_tolerance: a solution converges within this position error [m].
        orientation_tolerance: ... and this orientation error [rad] (default 1 degree).
        flow_steps: Euler steps of the flow model per sample.
        damping: DLS damping lambda, in units of the robot's reach (the polish runs on the unit-length
            canonical chain, so one value suits every robot size).
        refine_steps: extra DLS steps for targets that no seed reached after `polish_steps` (0 disables).
        refine_candidates: how many of a failing target's best seeds get those extra steps.
        restarts: targets still failing after the refinement get this many fresh seeds, uniform within the
            limits, polished `restart_steps` steps; they replace the target's worst samples (0 disables).
            A last resort, as TRAC-IK's random restarts: it costs time only on hard targets.
        final_steps: DLS steps on each selected solution (B of them, cheap), taking converged solutions from
            the tolerance down to near machine precision (adaptive damping converges quadratically there).
        seed: seed of the sampling noise (None: a fresh draw each call).
        threads: torch threads for sampling; None: one thread for batches of at most `SMALL_BATCH` samples
            (small matrix products gain nothing from more, and torch's thread pool stalls badly when another
            process holds a core), torch's default above.
    """

    position_tolerance: float = 1e-3
    orientation_tolerance: float = float(np.radians(1.0))
    flow_steps: int = 10
    damping: float = 0.05
    refine_steps: int = 30
    refine_candidates: int = 4
    restarts: int = 16
    restart_steps: int = 60
    final_steps: int = 5
    seed: Optional[int] = None
    threads: Optional[int] = None


SMALL_BATCH = 4096
"""Sample batches up to this size run the model on one torch thread unless `SolverOptions.threads` says otherwise."""


@contextmanager
def torch_threads(n: Optional[int]):
    """Run the block with `n` torch threads (None: leave the setting alone), restoring the previous setting."""
    old = torch.get_num_threads()
    if n is None or n == old:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


@dataclass
class IKResult:
    """One solution per target.

    Attributes:
        q: (B, model.nq) Pinocchio configurations (continuous joints as cos/sin, joints off the chain at q_ref).
        joint_angles: (B, n) the chain's joint angles [rad] in the robot's own convention.
        position_error: (B,) [m]; orientation_error: (B,) [rad].
        converged: (B,) within `SolverOptions` tolerances (and collision-free when a geometry model is given).
    """

    q: np.ndarray
    joint_angles: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    converged: np.ndarray

    def __len__(self) -> int:
        return int(self.q.shape[0])


@dataclass
class SampleSet:
    """All polished samples for one target: `q (S, nq)`, `joint_angles (S, n)`, errors `(S,)`, `in_spec (S,)`."""

    q: np.ndarray
    joint_angles: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    in_spec: np.ndarray

    def distinct(self, threshold: float = 0.25) -> np.ndarray:
        """Indices of in-spec samples that differ from every other kept one by >= `threshold` rad in some joint."""
        idx = np.flatnonzero(self.in_spec)
        return idx[distinct_solutions(self.joint_angles[idx], threshold)]


def distinct_solutions(q: np.ndarray, threshold: float = 0.25) -> np.ndarray:
    """Greedy selection of rows of `q (S,n)` that differ from all selected ones by >= threshold in one joint."""
    kept: list[int] = []
    for i in range(q.shape[0]):
        if not kept or np.all(np.abs(q[kept] - q[i]).max(axis=1) >= threshold):
            kept.append(i)
    return np.asarray(kept, dtype=np.int64)


def as_poses(targets: Any) -> np.ndarray:
    """Targets as `(B,4,4)`: one `pinocchio.SE3`, a list of them, a (4,4) or a (B,4,4) array.

    Raises `InvalidTarget` for NaN/inf entries, a non-rigid rotation block or a wrong shape."""
    try:
        import pinocchio as pin

        if isinstance(targets, pin.SE3):
            targets = [targets]
        if isinstance(targets, (list, tuple)) and targets and isinstance(targets[0], pin.SE3):
            targets = np.stack([t.homogeneous for t in targets])
    except ImportError:  # pragma: no cover
        pass
    T = np.asarray(targets, dtype=np.float64)
    if T.ndim == 2:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4) or T.shape[0] == 0:
        raise InvalidTarget(f"targets must be a pinocchio.SE3, a list of them, (4,4) or (B,4,4); got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        bad = np.flatnonzero(~np.isfinite(T).all(axis=(1, 2))).tolist()
        raise InvalidTarget(f"target(s) {bad[:10]} contain NaN or inf")
    R = T[:, :3, :3]
    ortho = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.flatnonzero((ortho > 1e-6) | (np.abs(det - 1) > 1e-6)).tolist()
    if bad:
        raise InvalidTarget(f"target(s) {bad[:10]} have a rotation block that is not a rotation (R R^T != I or det != 1)")
    return np.ascontiguousarray(T)


class Solver:
    """Neural IK seeds + C++ DLS polishing for one base->tip chain of a Pinocchio model.

    Args:
        model: a `pinocchio.Model`, or a URDF path.
        tip: the tool frame; base: the base frame (default: the model root).
        checkpoint: a checkpoint path, or a loaded `MorphIK` model (default: the shipped checkpoint).
        device: torch device of the flow model.
        options: `SolverOptions`.
        geometry_model: optional `pinocchio.GeometryModel` with collision pairs: solutions in self-collision
            (`pinocchio.computeCollisions`) are never selected and count as not converged.
        q_ref: configuration of the joints off the chain (default: neutral).
        adapt: use this robot's fine-tuned weights from the cache (keyed by the canonical fingerprint), or
            fine-tune for `morphik.finetune.ADAPT_STEPS` steps first and cache them.
    """

    def __init__(self, model: Any, tip: str, base: Optional[str] = None, checkpoint: Any = None,
                 device: Union[str, torch.device] = "cpu", options: Optional[SolverOptions] = None,
                 geometry_model: Any = None, q_ref: Optional[np.ndarray] = None, adapt: bool = False):
        import pinocchio as pin

        if isinstance(model, (str, os.PathLike)):
            self.urdf_path = os.fspath(model)
            model = pin.buildModelFromUrdf(self.urdf_path)
        else:
            self.urdf_path = None
        self.pin_model = model
        self.chain: Chain = Chain.from_pinocchio(model, tip, base=base, q_ref=q_ref)
        if not MIN_DOF <= self.chain.n <= MAX_DOF:
            raise InvalidChain(f"the chain {base or 'root'} -> {tip} has {self.chain.n} joints "
                               f"({', '.join(self.chain.joint_names or [])}); morphik's model handles "
                               f"{MIN_DOF} to {MAX_DOF}. Pick a base or tip that gives {MIN_DOF}-{MAX_DOF} joints.")
        self.tip, self.base = tip, base
        self.options = options or SolverOptions()
        self.device = torch.device(device)
        self.canonical = self.chain.canonical()
        self._packed = pack([self.canonical.chain])
        self.geometry_model = geometry_model
        self._geometry_data = geometry_model.createData() if geometry_model is not None else None
        self._pin_data = model.createData()
        self.net = self._load_net(checkpoint)
        self.checkpoint = checkpoint
        self.adapt_cache_hit: Optional[bool] = None  # set by adapt=True: whether cached weights were found
        if adapt:
            from .finetune import adapt_solver

            self.adapt_cache_hit = adapt_solver(self)

    # model --------------------------------------------------------------------------------------
    def _load_net(self, checkpoint: Any):
        from .checkpoint import load_checkpoint
        from .model import MorphIK

        if isinstance(checkpoint, MorphIK):
            return checkpoint.to(self.device).eval()
        return load_checkpoint(checkpoint, device=self.device)

    def _generator(self) -> Optional[torch.Generator]:
        if self.options.seed is None:
            return None
        g = torch.Generator(device=self.device)
        g.manual_seed(self.options.seed)
        return g

    def _seeds(self, Tc: np.ndarray, samples: int) -> np.ndarray:
        """Canonical joint angles `(B, S, n)` from the flow model for canonical targets `Tc (B,4,4)`."""
        B, n = Tc.shape[0], self.chain.n
        chains = self._packed.subset(np.zeros(B, dtype=np.int64))
        threads = self.options.threads
        if threads is None and B * samples <= SMALL_BATCH:
            threads = 1
        with torch_threads(threads):
            theta = self.net.sample(chains, Tc, n_samples=samples, steps=self.options.flow_steps,
                                    generator=self._generator())
        return theta[..., :n].double().cpu().numpy()

    # core pipeline --------------------------------------------------------------------------------
    def _polish_canonical(self, theta: np.ndarray, Tc: np.ndarray, steps: int):
        """DLS on the canonical chain: theta `(K,n)`, Tc `(K,4,4)` -> (theta, pos_err [m], rot_err [rad])."""
        res = self.canonical.chain.polish(theta, Tc, steps=steps, damping=self.options.damping)
        return res.q, res.position_error[:, -1] / self.canonical.scale, res.orientation_error[:, -1]

    def _in_spec(self, ep: np.ndarray, eo: np.ndarray) -> np.ndarray:
        return (ep < self.options.position_tolerance) & (eo < self.options.orientation_tolerance)

    def _collision_free(self, q_pin: np.ndarray) -> np.ndarray:
        import pinocchio as pin

        free = np.ones(len(q_pin), dtype=bool)
        for i, q in enumerate(q_pin):
            free[i] = not pin.computeCollisions(self.pin_model, self._pin_data, self.geometry_model,
                                                self._geometry_data, q, True)
        return free

    def _candidates(self, targets: Any, samples: int, polish_steps: int):
        """All polished samples: theta (B,S,n) canonical, errors (B,S), the original targets (B,4,4)."""
        if samples < 1:
            raise ValueError("samples must be >= 1")
        if polish_steps < 0:
            raise ValueError("polish_steps must be >= 0")
        T = as_poses(targets)
        Tc = self.canonical.to_canonical_pose(T)
        B, n = T.shape[0], self.chain.n
        theta = self._seeds(Tc, samples).reshape(B * samples, n)
        Tk = np.repeat(Tc, samples, axis=0)
        theta, ep, eo = self._polish_canonical(theta, Tk, polish_steps)
        return theta.reshape(B, samples, n), ep.reshape(B, samples), eo.reshape(B, samples), T, Tc

    def _refine(self, theta, ep, eo, Tc, polish_steps):
        """More DLS on the best few seeds of targets that no seed reached yet, then random restarts for those
        still failing (in place). Never with `polish_steps=0`, which returns the raw model samples."""
        opt = self.options
        if polish_steps <= 0:
            return
        score = self._score(ep, eo)
        failing = np.flatnonzero(~self._in_spec(ep, eo).any(axis=1))
        if opt.refine_steps > 0 and failing.size:
            k = min(opt.refine_candidates, theta.shape[1])
            rows = np.repeat(failing, k)
            cols = np.argsort(score[failing], axis=1)[:, :k].ravel()
            th, e_p, e_o = self._polish_canonical(theta[rows, cols], Tc[rows], opt.refine_steps)
            theta[rows, cols], ep[rows, cols], eo[rows, cols] = th, e_p, e_o
            failing = np.flatnonzero(~self._in_spec(ep, eo).any(axis=1))
        if opt.restarts > 0 and failing.size:
            k = min(opt.restarts, theta.shape[1])
            rng = np.random.default_rng(opt.seed)
            c = self.canonical.chain
            starts = rng.uniform(c.lower, c.upper, size=(failing.size * k, c.n))
            rows = np.repeat(failing, k)
            th, e_p, e_o = self._polish_canonical(starts, Tc[rows], opt.restart_steps)
            new_score = self._score(e_p, e_o).reshape(failing.size, k)
            old_score = self._score(ep, eo)[failing]
            worst = np.argsort(-old_score, axis=1)[:, :k]  # (F, k) columns to replace
            better = new_score < np.take_along_axis(old_score, worst, axis=1)
            r, j = np.nonzero(better)
            tgt_rows, tgt_cols, src = failing[r], worst[r, j], r * k + j
            theta[tgt_rows, tgt_cols], ep[tgt_rows, tgt_cols], eo[tgt_rows, tgt_cols] = th[src], e_p[src], e_o[src]

    def _score(self, ep: np.ndarray, eo: np.ndarray) -> np.ndarray:
        """Selection score: errors in units of the tolerances (position and orientation weighed alike)."""
        return ep / self.options.position_tolerance + eo / self.options.orientation_tolerance

    def _to_user(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        angles = self.canonical.to_original_q(theta)
        return angles, self.chain.to_pinocchio_q(angles)

    def solve(self, targets: Any, samples: int = 16, polish_steps: int = 3,
              closest_to: Optional[np.ndarray] = None) -> IKResult:
        """One configuration per target (a `pinocchio.SE3`, a list of them, (4,4) or (B,4,4) in the base frame).

        Unreachable targets come back with `converged=False` and the best effort.
        With `closest_to` (a Pinocchio q `(nq,)` or `(B,nq)`), the converged sample nearest to it in joint
        space is chosen instead of the most accurate one (continuity for control). `polish_steps=0` gives the
        raw best-of-`samples` model output (no DLS, no refinement).
        """
        theta, ep, eo, T, Tc = self._candidates(targets, samples, polish_steps)
        self._refine(theta, ep, eo, Tc, polish_steps)
        B, S, n = theta.shape
        ok = self._in_spec(ep, eo)
        angles, q_pin = self._to_user(theta.reshape(B * S, n))
        angles, q_pin = angles.reshape(B, S, n), q_pin.reshape(B, S, -1)
        if self.geometry_model is not None:
            check = ok.ravel()
            free = np.ones(B * S, dtype=bool)
            free[check] = self._collision_free(q_pin.reshape(B * S, -1)[check])
            ok &= free.reshape(B, S)
        accuracy = self._score(ep, eo)
        if closest_to is not None:
            ref = self.chain.from_pinocchio_q(np.asarray(closest_to, dtype=np.float64))
            ref = np.broadcast_to(ref, (B, n))
            dist = np.linalg.norm(angles - ref[:, None, :], axis=2)
            score = np.where(ok, dist, np.inf)
            # targets with no converged sample fall back to the most accurate one
            fallback = ~ok.any(axis=1)
            score[fallback] = accuracy[fallback]
        else:
            score = np.where(ok, accuracy, accuracy + 1e12)  # converged (and collision-free) samples first
        pick = np.argmin(score, axis=1)
        r = np.arange(B)
        out = IKResult(q=q_pin[r, pick], joint_angles=angles[r, pick], position_error=ep[r, pick],
                       orientation_error=eo[r, pick], converged=ok[r, pick])
        if polish_steps > 0 and self.options.final_steps > 0:
            self._final_polish(out, theta[r, pick], Tc)
        return out

    def _final_polish(self, res: IKResult, theta: np.ndarray, Tc: np.ndarray) -> None:
        """`final_steps` more DLS steps on the selected solutions, kept where they lower the error (in place);
        with a geometry model, only where the polished configuration is still collision-free."""
        th, e_p, e_o = self._polish_canonical(theta, Tc, self.options.final_steps)
        spec = self._in_spec(e_p, e_o)
        better = (self._score(e_p, e_o) < self._score(res.position_error, res.orientation_error)) & (spec | ~res.converged)
        angles, q_pin = self._to_user(th)
        if self.geometry_model is not None and better.any():
            better[better] = self._collision_free(q_pin[better])
        res.q[better], res.joint_angles[better] = q_pin[better], angles[better]
        res.position_error[better], res.orientation_error[better] = e_p[better], e_o[better]
        res.converged[better] = spec[better]

    def sample(self, target: Any, n: int = 128, polish_steps: int = 3) -> SampleSet:
        """Null-space exploration: `n` polished samples for one target, with errors and an in-spec mask."""
        T = as_poses(target)
        if T.shape[0] != 1:
            raise InvalidTarget(f"sample() takes one target, got {T.shape[0]}")
        theta, ep, eo, _, _ = self._candidates(T, n, polish_steps)
        angles, q_pin = self._to_user(theta[0])
        ok = self._in_spec(ep[0], eo[0])
        if self.geometry_model is not None and ok.any():
            ok[ok] = self._collision_free(q_pin[ok])
        return SampleSet(q=q_pin, joint_angles=angles, position_error=ep[0], orientation_error=eo[0], in_spec=ok)

    def polish(self, q: Any, targets: Any, steps: int = 3) -> IKResult:
        """The C++ DLS alone, from Pinocchio configurations `q (B,nq)` towards `targets`."""
        T = as_poses(targets)
        angles = self.chain.from_pinocchio_q(q)
        if angles.shape[0] != T.shape[0]:
            raise ValueError(f"{angles.shape[0]} configurations for {T.shape[0]} targets")
        theta = self.canonical.to_canonical_q(angles)
        theta, ep, eo = self._polish_canonical(theta, self.canonical.to_canonical_pose(T), steps)
        angles, q_pin = self._to_user(theta)
        return IKResult(q=q_pin, joint_angles=angles, position_error=ep, orientation_error=eo,
                        converged=self._in_spec(ep, eo))

    def finetune(self, steps: int = 1000, batch_size: int = 256, lr: float = 3e-4, progress: bool = True,
                 save: Optional[Union[str, os.PathLike]] = None, seed: int = 0) -> dict:
        """Continue training the model on this robot alone (same loss, online samples, EMA), in place.

        Interrupting keeps the last good weights; `save` writes a checkpoint that `Solver(..., checkpoint=save)`
        loads. Returns a summary (steps, seconds, final loss)."""
        from .finetune import finetune_solver

        return finetune_solver(self, steps=steps, batch_size=batch_size, lr=lr, progress=progress, save=save, seed=seed)

    def forward(self, q: Any) -> np.ndarray:
        """Tip poses `(B,4,4)` in the base frame for Pinocchio configurations `q (B,nq)`."""
        return self.chain.fk(self.chain.from_pinocchio_q(q))

    def errors(self, q: Any, targets: Any) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and orientation [rad] errors of Pinocchio configurations against targets."""
        return pose_error(self.forward(q), as_poses(targets))
