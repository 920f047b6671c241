"""Exact symmetries of revolute chains (`morphik.robot.symmetry`), judged with Pinocchio's FK: whole turns and the
flips of spherical wrists and shoulders keep the tip pose to 1e-10 and the joints within their limits."""
import numpy as np
import pinocchio as pin
import pytest

from morphik import Solver
from morphik.robots import real as robots
from morphik.robot.symmetry import ChainSymmetries, FlipTriple, flip_triples, turn_joints


def _tip_poses(e, model, chain, angles):
    data, fid = model.createData(), model.getFrameId(e.tip)
    out = []
    for q in chain.to_pinocchio_q(angles):
        pin.framesForwardKinematics(model, data, q)
        out.append(data.oMf[fid].homogeneous.copy())
    return np.stack(out)


def test_spread_turns_keeps_the_pose_and_the_limits_and_fills_every_turn():
    """ChainSymmetries.spread (turns only) on UR5 (every joint but the elbow spans +-2 pi): Pinocchio's FK of every moved
    configuration equals the original's to 1e-10, every angle stays inside the limits, the elbow (a single
    turn of range) and a skipped joint stay bit for bit, and each wide joint lands on both of its turns about
    equally often."""
    e = robots.get("ur5")
    model = e.pinocchio_model()
    s = Solver(model, tip=e.tip, base=e.base, seeds="uniform")
    c = s.chain
    rng = np.random.default_rng(0)
    a = 0.5 * c.random_q(400, rng)  # inside one turn of every joint
    cols = turn_joints(c.lower, c.upper, skip=np.arange(c.n) == 0)
    assert list(cols) == [1, 3, 4, 5]  # not the elbow (+-pi) nor the skipped joint 0
    b = ChainSymmetries(c.lower, c.upper, cols, []).spread(a, rng)
    assert np.all((b >= c.lower) & (b <= c.upper))
    np.testing.assert_array_equal(b[:, [0, 2]], a[:, [0, 2]])
    turns = np.round((b - a) / (2 * np.pi))
    np.testing.assert_allclose(b - a, 2 * np.pi * turns, atol=1e-12)
    moved = (turns[:, cols] != 0).mean(axis=0)
    assert np.all((moved > 0.4) & (moved < 0.6)), moved  # two admissible turns each: half move
    np.testing.assert_allclose(_tip_poses(e, model, c, b[::20]), _tip_poses(e, model, c, a[::20]), atol=1e-10)



@pytest.mark.parametrize("name, want", [("panda", [(0, 0.0)]),  # shoulder z-y-z, parallel outer axes at zero
                                        ("talos_left_arm", [(4, np.pi)]),  # wrist, three perpendicular axes
                                        # the canonical zero (range middles) bends shoulder and elbow off the
                                        # parallel and perpendicular poses: mirrors of 2 x the bend
                                        ("human_left_arm", [(0, -5 * np.pi / 3), (2, -5 * np.pi / 6), (4, -np.pi)]),
                                        ("ur5", [])])  # offset wrist: no triple meets in a point
def test_flip_triples_are_found_and_keep_the_pose(name, want):
    """flip_triples finds the spherical triples of real arms, at any middle angle of the zero configuration (and
    none on UR5's offset wrist); each flip gives Pinocchio's tip pose to 1e-10 at 50 random configurations, and
    flipping twice gives the angles back modulo whole turns."""
    e = robots.get(name)
    model = e.pinocchio_model()
    s = Solver(model, tip=e.tip, base=e.base, seeds="uniform")
    cc = s.canonical.chain
    triples = flip_triples(cc.w, cc.p)
    assert [t.first for t in triples] == [f for f, _ in want]
    np.testing.assert_allclose([t.mirror for t in triples], [m for _, m in want], atol=1e-5)  # URDF decimals
    # the canonical triples act on chain angles through the canonical map (sign flips and offsets)
    rng = np.random.default_rng(1)
    theta = cc.lower + rng.random((50, cc.n)) * (cc.upper - cc.lower)
    for t in triples:
        other = t.apply(theta)
        assert np.abs(other - theta).max(axis=1).min() > 0.1  # a different configuration
        a, b = s.canonical.to_original_q(theta), s.canonical.to_original_q(other)
        np.testing.assert_allclose(_tip_poses(e, model, s.chain, b), _tip_poses(e, model, s.chain, a), atol=1e-10)
        back = t.apply(other) - theta
        np.testing.assert_allclose(np.mod(back + np.pi, 2 * np.pi) - np.pi, 0, atol=1e-12)


def test_spread_flips_flips_about_half_inside_the_limits():
    """ChainSymmetries.spread (flips only) on panda's shoulder: every row stays inside the limits and keeps its pose; about half the
    rows whose flip fits the limits are flipped, the rest are untouched."""
    e = robots.get("panda")
    model = e.pinocchio_model()
    s = Solver(model, tip=e.tip, base=e.base, seeds="uniform")
    cc = s.canonical.chain
    triples = flip_triples(cc.w, cc.p)
    rng = np.random.default_rng(2)
    theta = cc.lower + rng.random((600, cc.n)) * (cc.upper - cc.lower)
    out = ChainSymmetries(cc.lower, cc.upper, [], triples).spread(theta, rng)
    assert np.all((out >= cc.lower) & (out <= cc.upper))
    changed = np.abs(out - theta).max(axis=1) > 0
    assert 0.2 < changed.mean() < 0.5  # half of the rows whose flip fits (a shoulder at +-166 deg)
    np.testing.assert_array_equal(out[~changed], theta[~changed])
    a, b = s.canonical.to_original_q(theta[changed][:30]), s.canonical.to_original_q(out[changed][:30])
    np.testing.assert_allclose(_tip_poses(e, model, s.chain, b), _tip_poses(e, model, s.chain, a), atol=1e-10)


def test_spread_symmetries_is_reproducible_and_checks_its_indices():
    """The same rng state gives the same result (each row its own stream); joint indices out of range are a
    ValueError, not a write past the row."""
    from morphik import _core

    lo, hi = -2 * np.pi * np.ones(6), 2 * np.pi * np.ones(6)
    theta = np.random.default_rng(0).uniform(-1, 1, (3, 50, 6))
    t = [FlipTriple(3, 0.0)]
    sym = ChainSymmetries(lo, hi, np.arange(6), t)
    a, b = sym.spread(theta, np.random.default_rng(7)), sym.spread(theta, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    assert a.shape == theta.shape and not np.array_equal(a, theta)
    with pytest.raises(ValueError):
        _core.spread_symmetries(theta, lo, hi, np.array([6]), np.zeros(0, np.int64), np.zeros(0), 1)
    with pytest.raises(ValueError):
        _core.spread_symmetries(theta, lo, hi, np.zeros(0, np.int64), np.array([4]), np.array([0.0]), 1)
