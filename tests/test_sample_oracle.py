"""`sample()` and `solve()` outputs judged by Pinocchio over the whole catalogue, at the symmetry maps' edges.

Seeds are placed at and next to (one ulp to 0.02 rad either side) every boundary of every map of a chain
(`morphik.robot.symmetry`): each joint's own limits, the limits a whole turn away, and the angles whose flipped
values land on a limit after whole turns. Targets are Pinocchio's FK of the seeds, so every sample starts as an
exact solution that the maps may move. Each returned configuration is judged by Pinocchio alone:

- its angles lie inside the limits exactly (no slack), its Pinocchio q inside the model's limits;
- Pinocchio's pose errors equal the errors sample() and solve() report, to 1e-9 (sample() recomputes them
  after the maps, so a map that moved the tip would show);
- `converged` is true exactly where Pinocchio's errors are within the tolerances.
"""
import functools

import numpy as np
import pinocchio as pin
import pytest

from morphik import Solver, SolverOptions
from morphik.robots import real as robots
from morphik.solve.seeds import ConfigurationSeeds
from morphik.robot.symmetry import ChainSymmetries

TWO_PI = 2 * np.pi
# how far from a boundary the seeds sit, either side (0: on it; the ulp step is added separately)
NUDGES = np.array([0.0, 1e-12, 1e-9, 1e-6, 1e-4, 5e-4, 2e-3, 0.02])
SAMPLES = 6  # samples per target: each draws its own maps


def nudged(x, lo, hi):
    """x and its neighbours (one ulp and `NUDGES` either side), those inside [lo, hi]."""
    v = np.concatenate([[np.nextafter(x, -np.inf), np.nextafter(x, np.inf)], x - NUDGES, x + NUDGES[1:]])
    return v[(v >= lo) & (v <= hi)]


def boundary_values(lo, hi, image, mirror=0.0):
    """Angles in [lo, hi] whose image (`theta + pi`, `mirror - theta` or a whole turn) plus whole turns is lo or hi."""
    out = []
    for b in (lo, hi):
        for k in range(-3, 4):
            for x in {"plus_pi": [b - TWO_PI * k - np.pi], "mirror": [mirror - (b - TWO_PI * k)],
                      "turn": [b - TWO_PI * k]}[image]:
                if lo <= x <= hi:
                    out.append(x)
    return out


def boundary_seeds(sym: ChainSymmetries, rng, per_value=1):
    """Canonical rows `(K, n)` inside the limits, each with one or three joints at or next to a map boundary."""
    lo, hi, n = sym.lower, sym.upper, len(sym.lower)
    cols = []  # (joint, values)
    for j in range(n):  # every joint's own limits, where the DLS clamp puts it
        cols.append((j, np.concatenate([nudged(lo[j], lo[j], hi[j]), nudged(hi[j], lo[j], hi[j])])))
    for j in sym.turn_cols:
        cols.append((j, np.concatenate([nudged(x, lo[j], hi[j]) for x in boundary_values(lo[j], hi[j], "turn")])))
    triples = []
    for t in sym.triples:
        images = ("plus_pi", "mirror", "plus_pi")
        vals = [np.concatenate([nudged(x, lo[j], hi[j]) for x in boundary_values(lo[j], hi[j], im, t.mirror)] or [[]])
                for j, im in zip(range(t.first, t.first + 3), images)]
        cols += [(t.first + k, v) for k, v in enumerate(vals)]
        triples.append((t.first, vals))
    rows = []
    for j, values in cols:
        for v in np.repeat(values, per_value):
            r = rng.uniform(lo, hi)
            r[j] = v
            rows.append(r)
    for first, vals in triples:  # all three joints of a triple at their boundaries at once
        if all(len(v) for v in vals):
            for _ in range(8 * per_value):
                r = rng.uniform(lo, hi)
                r[first:first + 3] = [rng.choice(v) for v in vals]
                rows.append(r)
    return np.array(rows)


@functools.lru_cache(maxsize=None)
def solver_of(name):
    """One solver per robot, on caller-given seeds (`ConfigurationSeeds`, its rows replaced per call)."""
    e = robots.get(name)
    seeds = ConfigurationSeeds(np.zeros((1, e.dof)))
    return Solver(e.pinocchio_model(), tip=e.tip, base=e.base, seeds=seeds, options=SolverOptions(seed=0)), seeds


def pin_poses(s, q):
    """Pinocchio's tip poses in the base frame `(K,4,4)` for Pinocchio configurations `q (K,nq)`."""
    model, data = s.pin_model, s.pin_model.createData()
    b, t = model.getFrameId(s.base), model.getFrameId(s.tip)
    out = np.empty((len(q), 4, 4))
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, qk)
        out[k] = data.oMf[b].actInv(data.oMf[t]).homogeneous
    return out


def pin_errors(s, q, T):
    """Pinocchio's position and orientation errors of `q (K,nq)` against targets `T (K,4,4)`."""
    P = pin_poses(s, q)
    ep = np.linalg.norm(P[:, :3, 3] - T[:, :3, 3], axis=1)
    eo = np.array([np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3])) for a, b in zip(P, T)])
    return ep, eo


def assert_judged_by_pinocchio(s, q, angles, ep, eo, ok, T):
    """Exact limits, reported errors equal to Pinocchio's, converged exactly where Pinocchio agrees."""
    c, m = s.chain, s.pin_model
    assert np.all((angles >= c.lower) & (angles <= c.upper)), "an angle left its limits"
    pm = c.pinocchio_map
    rev = ~pm.continuous
    iq = pm.idx_q[rev]
    lo, hi = m.lowerPositionLimit[iq], m.upperPositionLimit[iq]
    assert np.all((q[:, iq] >= lo) & (q[:, iq] <= hi)), "a Pinocchio q left the model's limits"
    pin_ep, pin_eo = pin_errors(s, q, T)
    np.testing.assert_allclose(ep, pin_ep, rtol=0, atol=1e-9, err_msg="position errors not Pinocchio's")
    np.testing.assert_allclose(eo, pin_eo, rtol=0, atol=1e-9, err_msg="orientation errors not Pinocchio's")
    o = s.options
    clear = (np.abs(pin_ep - o.position_tolerance) > 1e-9) & (np.abs(pin_eo - o.orientation_tolerance) > 1e-9)
    agree = (pin_ep < o.position_tolerance) & (pin_eo < o.orientation_tolerance)
    np.testing.assert_array_equal(ok[clear], agree[clear], err_msg="converged where Pinocchio disagrees")
    return pin_ep, pin_eo


CATALOGUE = [e.name for e in robots.catalogue()]


def test_boundary_seeds_cover_every_map():
    """The seeds sit on both sides of each boundary: for every turn joint of the catalogue, seeds a whole turn
    from a limit exactly and a hair past it; for every flip triple whose flipped first angle can reach a limit
    (22 of example-robot-data's), seeds flipping exactly onto it and a hair past it."""
    rng = np.random.default_rng(0)
    mapped = reachable = 0
    for name in CATALOGUE:
        sym = solver_of(name)[0].symmetries
        if not sym:
            continue
        mapped += 1
        rows = boundary_seeds(sym, rng)
        assert np.all((rows >= sym.lower) & (rows <= sym.upper))
        for t in sym.triples:
            j = t.first
            lo, hi = sym.lower[j], sym.upper[j]
            if not boundary_values(lo, hi, "plus_pi"):
                continue  # the flipped angle never fits (a joint of less than pi of range)
            reachable += 1
            moved = rows[:, j] + np.pi
            moved -= TWO_PI * np.floor((moved - lo) / TWO_PI)
            on = np.abs(moved - hi) <= 1e-15 if hi - lo < TWO_PI else np.abs(moved - lo) <= 1e-15
            past = (moved > hi) & (moved < hi + 1e-9) if hi - lo < TWO_PI else (moved > lo) & (moved < lo + 1e-9)
            assert on.any() and past.any(), name
        for j in sym.turn_cols:
            hi = sym.upper[j]
            assert np.any(np.abs(rows[:, j] + TWO_PI - hi) <= 1e-15) and np.any(rows[:, j] + TWO_PI > hi), name
    assert mapped >= 30 and reachable >= 20, (mapped, reachable)  # 33 and 22 from example-robot-data alone


def test_spread_keeps_every_boundary_seed_inside_the_limits_exactly():
    """ChainSymmetries.spread on the boundary seeds of every catalogue chain: every angle inside the canonical
    limits exactly, and the chain's Pinocchio pose unchanged (1e-10) after mapping back."""
    rng = np.random.default_rng(1)
    for name in CATALOGUE:
        s = solver_of(name)[0]
        sym = s.symmetries
        if not sym:
            continue
        theta = boundary_seeds(sym, rng)
        out = np.concatenate([sym.spread(theta, rng) for _ in range(4)])
        theta = np.tile(theta, (4, 1))
        bad = ~((out >= sym.lower) & (out <= sym.upper))
        assert not bad.any(), f"{name}: {bad.sum()} mapped angles outside the limits, by up to " \
                              f"{np.max(np.maximum(sym.lower - out, out - sym.upper)):.3g} rad"
        pick = rng.choice(len(out), size=min(len(out), 64), replace=False)
        to_q = lambda th: s.chain.to_pinocchio_q(s.canonical.to_original_q(th))  # noqa: E731
        np.testing.assert_allclose(pin_poses(s, to_q(out[pick])), pin_poses(s, to_q(theta[pick])), rtol=0, atol=1e-10)


def test_sample_at_the_map_boundaries_is_judged_exact_by_pinocchio():
    """sample() on the whole catalogue (well over 10,000 samples, seeds at and next to every map boundary,
    targets their Pinocchio FK, no DLS; flips and whole turns): every sample is converged, every returned configuration reaches its
    target by Pinocchio's FK to 1e-9, inside the limits exactly, with the errors sample() reports; the maps
    did move samples (a flip or a turn on over 5% of them)."""
    rng = np.random.default_rng(2)
    total = moved = 0
    for name in CATALOGUE:
        s, seeds = solver_of(name)
        sym = s.symmetries
        theta = boundary_seeds(sym, rng) if sym else s.uniform(np.zeros((1, 4, 4)), 24, rng)[0]
        seeds.theta = theta[:, None, :]
        T = pin_poses(s, s.to_user(theta)[1])
        out = s.sample(T, n=SAMPLES, polish_steps=0, seed=int(rng.integers(1 << 30)), turns=True)
        K = len(theta) * SAMPLES
        q, a = out.q.reshape(K, -1), out.joint_angles.reshape(K, -1)
        Tk = np.repeat(T, SAMPLES, axis=0)
        pin_ep, pin_eo = assert_judged_by_pinocchio(s, q, a, out.position_error.ravel(), out.orientation_error.ravel(),
                                                    out.converged.ravel(), Tk)
        assert out.converged.all(), f"{name}: an exact seed came back unconverged"
        assert pin_ep.max() < 1e-9 and pin_eo.max() < 1e-9, f"{name}: a mapped sample moved the tip"
        seed_angles = np.repeat(s.to_user(theta)[0], SAMPLES, axis=0)
        moved += int(np.sum(np.abs(a - seed_angles).max(axis=1) > 1.0))
        total += K
    assert total >= 10_000, total
    assert moved > 0.05 * total, (moved, total)  # 12% of them


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova_j2s6s200_anymal", "talos_torso_left_arm", "tiago_arm_wrist2"])
def test_polished_samples_near_the_limits_are_judged_by_pinocchio(name):
    """sample() with DLS from boundary seeds towards targets 0.01 rad past them (the clamp holds samples at
    their limits, some targets are missed): exact limits, Pinocchio's errors reported, converged exactly where
    Pinocchio agrees, and both outcomes occur."""
    s, seeds = solver_of(name)
    rng = np.random.default_rng(3)
    theta = boundary_seeds(s.symmetries, rng) if s.symmetries else s.uniform(np.zeros((1, 4, 4)), 64, rng)[0]
    cc = s.canonical.chain
    theta = np.clip(theta, cc.lower, cc.upper)
    past = theta + 0.01 * np.sign(theta) * (np.abs(theta) >= 0.9 * cc.upper)  # beyond the limit it is near
    seeds.theta = theta[:, None, :]
    T = pin_poses(s, s.chain.to_pinocchio_q(s.canonical.to_original_q(past)))
    out = s.sample(T, n=SAMPLES, polish_steps=3, seed=4)
    K = len(theta) * SAMPLES
    assert_judged_by_pinocchio(s, out.q.reshape(K, -1), out.joint_angles.reshape(K, -1), out.position_error.ravel(),
                               out.orientation_error.ravel(), out.converged.ravel(), np.repeat(T, SAMPLES, axis=0))
    assert out.converged.any() and not out.converged.all()


@pytest.fixture(scope="module")
def net():
    from morphik.learn.checkpoint import load_checkpoint

    return load_checkpoint()  # the shipped prior; a CheckpointError fails the tests that need it


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova_j2s6s200_anymal", "talos_torso_left_arm", "pr2_left_arm_wrist2"])
def test_model_sample_and_solve_are_judged_by_pinocchio(net, name):
    """With the shipped prior, solve() (most accurate, and closest_to) and sample() on targets at and near the
    joint limits and the maps' boundaries: exact limits, Pinocchio's errors reported, converged exactly where
    Pinocchio agrees; most targets converge."""
    e = robots.get(name)
    s = Solver(e.pinocchio_model(), tip=e.tip, base=e.base, checkpoint=net, options=SolverOptions(seed=0))
    rng = np.random.default_rng(5)
    theta = boundary_seeds(s.symmetries, rng) if s.symmetries else np.empty((0, e.dof))
    cc = s.canonical.chain
    edge = cc.lower + rng.random((24, e.dof)) * (cc.upper - cc.lower)
    cols = rng.integers(e.dof, size=24)
    edge[np.arange(24), cols] = np.where(rng.random(24) < 0.5, cc.lower[cols], cc.upper[cols])
    theta = np.concatenate([theta[rng.choice(len(theta), size=min(len(theta), 40), replace=False)], edge])
    T = pin_poses(s, s.to_user(theta)[1])
    res = s.solve(T, seed=1)
    assert_judged_by_pinocchio(s, res.q, res.joint_angles, res.position_error, res.orientation_error, res.converged, T)
    assert res.converged.mean() >= 0.8
    near = s.solve(T[:16], closest_to=s.to_user(theta[:16])[1], seed=2)
    assert_judged_by_pinocchio(s, near.q, near.joint_angles, near.position_error, near.orientation_error,
                               near.converged, T[:16])
    out = s.sample(T[:16], n=32, seed=3, turns=True)
    K = 16 * 32
    assert_judged_by_pinocchio(s, out.q.reshape(K, -1), out.joint_angles.reshape(K, -1), out.position_error.ravel(),
                               out.orientation_error.ravel(), out.converged.ravel(), np.repeat(T[:16], 32, axis=0))
    # sample() draws hot (sample_noise_scale 4.0: more arm shapes, fewer samples in spec; 30% on this arm),
    # so a quarter in spec after 10 steps shows the samples come from a working prior
    assert out.converged.mean() > 0.25
