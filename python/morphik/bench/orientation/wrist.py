"""Part 2 of the orientation diagnosis: where the prior's orientation error lives.

- `wrist_resolve`: keep the arm joints of the prior's selected draw and re-solve only the last `k` joints for
  orientation (DLS with position weight 0 on the sub-chain of those joints, from the prior's values and from
  uniform restarts): the orientation left is what the arm joints alone get wrong; the position moves by what
  the wrist's lever arm carries.
- `joint_errors`: the selected draw against the solution DLS converges to from it (the nearest solution of its
  branch), joint by joint, in radians and in the model's normalised units, and the orientation error each group
  of joints (arm / last three) causes alone.
- `noise_ratio`: what isotropic joint-space noise costs in position and orientation: the orientation a prior
  whose only fault is joint-space imprecision would show at a given position error.
"""
from __future__ import annotations

import numpy as np

from ...robot.chain import Chain, pose_error
from .common import Draws, RobotGroup, half_angle_deg, prior_draws, select

__all__ = ["wrist_resolve", "joint_errors", "noise_ratio", "TIE_RAD"]

TIE_RAD = 1e-4
"""Wrist solutions whose orientation errors differ by less than this [rad] count as equally good."""


def _split(chain: Chain, k: int) -> tuple[Chain, Chain]:
    """(the first n-k joints with an identity tool, the last k joints with the chain's tool)."""
    n = chain.n
    head = Chain(chain.w[:n - k], chain.p[:n - k], chain.lower[:n - k], chain.upper[:n - k], np.eye(4))
    tail = Chain(chain.w[n - k:], chain.p[n - k:], chain.lower[n - k:], chain.upper[n - k:], chain.M)
    return head, tail


def _selected(d: Draws, group: RobotGroup, rule: str) -> np.ndarray:
    return d.theta[np.arange(len(d.idx)), select(d, rule, group.reach_m)]


def wrist_resolve(net, group: RobotGroup, per_robot: int, seed: int = 0, k: int = 3, restarts: int = 15,
                  steps: int = 60, rule: str = "rule") -> dict:
    """Per target (the prior's draw selected by `rule`): orientation before, after re-solving the last `k` joints
    for orientation only (from the prior's values: "local"; the best of those and `restarts` uniform starts,
    ties within `TIE_RAD` going to the least tool motion: "global"), the position error before and after, and
    how far the tool point moved [% of reach]."""
    rng = np.random.default_rng(seed)
    d = prior_draws(net, group, per_robot, rng)
    th0 = _selected(d, group, rule)
    N = len(d.idx)
    res = {key: np.zeros(N) for key in ("ori0", "pos0", "ori_local", "ori_global", "pos_global", "move_global",
                                        "move_local", "pos_local")}
    for r in range(len(group)):
        rows = np.flatnonzero(d.idx == r)
        chain = group.chains.chain(r)
        n = chain.n
        th = th0[rows, :n]
        head, tail = _split(chain, k)
        A = head.fk(th[:, :n - k])
        subT = np.linalg.inv(A) @ d.T[rows]
        starts = [th[:, n - k:]] + [tail.random_q(len(rows), rng) for _ in range(restarts)]
        T0 = chain.fk(th)
        qs, oris, moves = [], [], []
        for q0 in starts:
            out = tail.polish(q0, subT, steps=steps, pos_weight=0.0, rot_weight=1.0)
            T2 = chain.fk(np.concatenate([th[:, :n - k], out.q], axis=1))
            qs.append(out.q)
            oris.append(out.orientation_error[:, -1])
            moves.append(np.linalg.norm(T2[:, :3, 3] - T0[:, :3, 3], axis=1))
        oris, moves = np.array(oris), np.array(moves)
        # global: the lowest orientation; among starts within TIE_RAD of it, the one that moves the tool least
        # (several wrist solutions give the same orientation: a flipped wrist is not a better answer)
        tie = oris <= oris.min(axis=0) + TIE_RAD
        pick = np.argmin(np.where(tie, moves, np.inf), axis=0)
        best_q = np.stack(qs)[pick, np.arange(len(rows))]
        for tag, qw in (("local", qs[0]), ("global", best_q)):
            th2 = np.concatenate([th[:, :n - k], qw], axis=1)
            T2 = chain.fk(th2)
            ep, eo = pose_error(T2, d.T[rows])
            res[f"ori_{tag}"][rows], res[f"pos_{tag}"][rows] = eo, ep
            res[f"move_{tag}"][rows] = np.linalg.norm(T2[:, :3, 3] - T0[:, :3, 3], axis=1)
        ep0, eo0 = pose_error(T0, d.T[rows])
        res["ori0"][rows], res["pos0"][rows] = eo0, ep0
    return _summarise(group, d, res, k)


def _summarise(group: RobotGroup, d: Draws, res: dict, k: int) -> dict:
    out = {"group": group.name, "k": k, "targets": int(len(d.idx))}
    for key, v in res.items():
        if key.startswith("ori"):
            deg = np.degrees(v)
            out[key] = {"full_mean": float(deg.mean()), "full_median": float(np.median(deg)),
                        "half_mean": float(half_angle_deg(v).mean()), "under_5deg": float(np.mean(deg < 5)),
                        "under_1deg": float(np.mean(deg < 1))}
        else:
            out[key] = {"mean": float(v.mean() * 100), "median": float(np.median(v) * 100)}
    return out


def joint_errors(net, group: RobotGroup, per_robot: int, seed: int = 0, steps: int = 40, rule: str = "rule") -> dict:
    """The selected draw against the solution that `steps` DLS steps from it converge to (targets reached within
    1e-6 of the reach and 1e-4 rad only): |delta theta| per joint counted from the tool (last, second last, ...)
    in rad and in normalised units (delta / half-range), and the orientation and position errors that the arm
    joints' deltas alone (wrist at the solution) and the last three joints' deltas alone cause."""
    d = prior_draws(net, group, per_robot, np.random.default_rng(seed))
    th0 = _selected(d, group, rule)
    from_tip_rad, from_tip_x = [[] for _ in range(9)], [[] for _ in range(9)]
    parts = {"arm only": ([], []), "last three only": ([], []), "all": ([], [])}
    for r in range(len(group)):
        rows = np.flatnonzero(d.idx == r)
        chain = group.chains.chain(r)
        n = chain.n
        th = th0[rows, :n]
        out = chain.polish(th, d.T[rows], steps=steps)
        ok = (out.position_error[:, -1] < 1e-6) & (out.orientation_error[:, -1] < 1e-4)
        if not ok.any():
            continue
        sol, th = out.q[ok], th[ok]
        delta = th - sol
        half = 0.5 * (chain.upper - chain.lower)
        for j in range(n):
            from_tip_rad[n - 1 - j] += list(np.abs(delta[:, j]))
            from_tip_x[n - 1 - j] += list(np.abs(delta[:, j]) / half[j])
        T = d.T[rows][ok]
        for label, cols in (("arm only", slice(0, n - 3)), ("last three only", slice(n - 3, n)), ("all", slice(0, n))):
            mix = sol.copy()
            mix[:, cols] = th[:, cols]
            ep, eo = pose_error(chain.fk(mix), T)
            parts[label][0].extend(ep)
            parts[label][1].extend(eo)
    return {"group": group.name,
            "from_tip_rad": [float(np.mean(v)) if v else None for v in from_tip_rad],
            "from_tip_x": [float(np.mean(v)) if v else None for v in from_tip_x],
            "count": [len(v) for v in from_tip_rad],
            "parts": {k: {"pos_mean": float(np.mean(v[0]) * 100), "ori_full_mean": float(np.degrees(np.mean(v[1]))),
                          "ori_full_median": float(np.degrees(np.median(v[1]))), "n": len(v[0])} for k, v in parts.items()}}


def noise_ratio(group: RobotGroup, per_robot: int, sigmas=(0.02, 0.05, 0.1, 0.2, 0.3), seed: int = 0) -> list[dict]:
    """Uniform in-limit configurations perturbed by isotropic Gaussian noise of std `sigma`, in radians ("rad")
    and in the model's normalised units ("x": sigma * half-range per joint): mean position [% of reach] and
    orientation [deg, full angle] of the perturbed pose, and the ratio deg per % of reach."""
    rng = np.random.default_rng(seed)
    out = []
    for space in ("rad", "x"):
        for s in sigmas:
            P, O = [], []
            for r in range(len(group)):
                chain = group.chains.chain(r)
                q = chain.random_q(per_robot, rng)
                scale = s if space == "rad" else s * 0.5 * (chain.upper - chain.lower)
                ep, eo = pose_error(chain.fk(q + scale * rng.standard_normal(q.shape)), chain.fk(q))
                P.append(ep)
                O.append(eo)
            p, o = np.concatenate(P) * 100, np.degrees(np.concatenate(O))
            out.append({"group": group.name, "space": space, "sigma": s, "pos_mean": float(p.mean()),
                        "ori_full_mean": float(o.mean()), "deg_per_pct": float(o.mean() / p.mean())})
    return out
