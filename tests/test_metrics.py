"""Table I metrics on hand-made robots with known answers, and on the zoo against its own labels."""
import numpy as np
import pytest

from morphik.robots import metrics, zoo
from morphik.robot.chain import Chain

X, Y, Z = np.eye(3)


def chain(w, p, tool, half=1.0, radii=None):
    n = len(w)
    M = np.eye(4)
    M[:3, 3] = tool
    return Chain(np.array(w, float), np.array(p, float), -half * np.ones(n), half * np.ones(n), M, radii=radii)


def planar():
    return chain([Z] * 6, [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [4, 0, 0], [5, 0, 0]], [6, 0, 0])


def wrist_at_tool():
    """3 arm joints whose tool velocities are (0,1,0), (0,0,2), (3,0,0), then a spherical wrist at the tool:
    J = [[A, 0], [C, I]] with |det A| = 6, so the manipulability at q = 0 is exactly 6."""
    return chain([Z, X, Y, X, Y, Z], [[-1, 0, 0], [0, -2, 0], [0, 0, -3], [0, 0, 0], [0, 0, 0], [0, 0, 0]], [0, 0, 0])


def test_planar_chain_parallel_triple():
    """A planar chain has three consecutive parallel axes and no meeting triple."""
    c = planar()
    assert metrics.three_parallel(c) and not metrics.three_meeting(c)


def test_spherical_wrist_meeting_triple():
    """Three consecutive axes through one point meet; 0.1% of the reach apart still do, 5% apart they do not."""
    c = wrist_at_tool()
    assert metrics.three_meeting(c) and not metrics.three_parallel(c)
    reach = c.reach
    for gap, meets in ((0.001, True), (0.05, False)):
        e = gap * reach
        off = chain([Z, X, Y, X, Y, Z], [[-1, 0, 0], [0, -2, 0], [0, 0, -3], [0, 0, 0], [0, e, 0], [e, 0, e]], [0, 0, 0])
        assert metrics.three_meeting(off) == meets


def test_parallel_triple_needs_three():
    """Two parallel pairs that are not consecutive do not make a parallel triple; round-off passes the tolerance."""
    c = chain([Z, Z, X, Z, Z, X], np.arange(18).reshape(6, 3) * [1, 0, 0], [20, 0, 0])
    assert not metrics.three_parallel(c)
    tilt = np.array([0.0, np.sin(3e-7), np.cos(3e-7)])  # a URDF's "1.5708"-style rounding
    assert metrics.three_parallel(chain([Z, tilt, Z, X, Y, Z], np.arange(18).reshape(6, 3) * [1, 0, 0], [20, 0, 0]))


def test_manipulability_known_configuration():
    """The block-triangular Jacobian at q = 0 has manipulability |det A| = 6; it matches sqrt(det J J^T)."""
    c = wrist_at_tool()
    q = np.zeros((1, 6))
    assert metrics.manipulability(c, q)[0] == pytest.approx(6.0, rel=1e-12)
    J = c.jacobian(np.random.default_rng(0).uniform(-1, 1, (5, 6)))
    np.testing.assert_allclose(metrics.manipulability(c, np.random.default_rng(0).uniform(-1, 1, (5, 6))),
                               np.sqrt(np.linalg.det(J @ np.transpose(J, (0, 2, 1)))), rtol=1e-9)


def test_condition_number():
    """The condition number is sigma_max / sigma_min of the 6 x n Jacobian, inf for a planar chain."""
    c = wrist_at_tool()
    q = np.random.default_rng(1).uniform(-1, 1, (4, 6))
    np.testing.assert_allclose(metrics.condition_number(c, q), np.linalg.cond(c.jacobian(q)), rtol=1e-9)
    assert np.all(metrics.manipulability(planar(), q) < 1e-12)
    assert np.all(np.isinf(metrics.condition_number(planar(), q)) | (metrics.condition_number(planar(), q) > 1e12))


def test_link_lengths_and_reach():
    """Links are the canonical path's segments: they sum to the reach and the longest is known."""
    c = chain([Z, Y, Y], [[0, 0, 0], [0.3, 0, 0], [0.3, 0, 0.5]], [0.3, 0, 0.6])
    np.testing.assert_allclose(metrics.link_lengths(c), [0.3, 0.5, 0.1], atol=1e-12)
    assert metrics.longest_link(c) == pytest.approx(0.5)
    assert metrics.link_lengths(c).sum() == pytest.approx(c.reach)
    big = chain([Z, Y, Y], [[0, 0, 0], [3, 0, 0], [3, 0, 5]], [3, 0, 6])
    assert metrics.longest_link(big) == pytest.approx(5.0)  # in the chain's own unit


def test_joint_range_capped_at_a_turn():
    """Joint ranges are upper - lower, capped at 2 pi for continuous joints."""
    c = chain([Z, X, Y], [[0, 0, 0], [1, 0, 0], [2, 0, 0]], [3, 0, 0])
    c.lower[:], c.upper[:] = [-1.0, -2 * np.pi, -0.2], [1.0, 2 * np.pi, 0.1]
    np.testing.assert_allclose(metrics.joint_ranges(c), [2.0, 2 * np.pi, 0.3])


def _folded_and_straight():
    """A 4-joint chain folded back onto its first link (always collides) and a straight one (never does)."""
    zero = 0.0
    folded = Chain([Z] * 4, [[0, 0, 0], [1, 0, 0], [1, 0.5, 0], [0.5, 0.5, 0]], [zero] * 4, [zero] * 4,
                   np.block([[np.eye(3), np.array([[0.5], [0.02], [0]])], [np.zeros((1, 3)), np.ones((1, 1))]]),
                   radii=np.full(4, 0.05))
    straight = Chain([Z] * 4, [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], [zero] * 4, [zero] * 4,
                     np.block([[np.eye(3), np.array([[4.0], [0], [0]])], [np.zeros((1, 3)), np.ones((1, 1))]]),
                     radii=np.full(4, 0.05))
    return folded, straight


def test_collision_rate_known():
    """A chain folded back onto its first link always collides; a straight one never does."""
    folded, straight = _folded_and_straight()
    rng = np.random.default_rng(0)
    assert metrics.collision_rate([folded], rng, samples=8) == 1.0
    assert metrics.collision_rate([straight], rng, samples=8) == 0.0
    assert metrics.collision_rate([folded, straight], rng, samples=8) == 0.5


@pytest.mark.parametrize("d", (6, 9))
def test_pieper_flags_agree_with_generator_labels(d):
    """On zoo robots: a parallel triple iff two consecutive parallel relations, an exact meeting triple iff two consecutive zero links."""
    raw = zoo.sample_raw(d, range(400))
    chains = zoo.generate(d, 400)
    rel, zero = raw["relation"], raw["zero_link"][:, :d - 1]
    par = (rel[:, 1:-1] == zoo.PARALLEL) & (rel[:, 2:] == zoo.PARALLEL)
    meet = zero[:, :-1] & zero[:, 1:]
    assert [metrics.three_parallel(c) for c in chains] == list(np.any(par, axis=1))
    assert [metrics.three_meeting(c, tol=1e-9) for c in chains] == list(np.any(meet, axis=1))  # exact zeros


def test_dataset_metrics_row():
    """dataset_metrics pools joint ranges over joints, takes per-robot medians, and reports percentages."""
    chains = [planar(), wrist_at_tool()]
    m = metrics.dataset_metrics(chains, np.random.default_rng(0), n_configs=8, collision_samples=4)
    assert m.robots == 2
    assert m.joint_range.median == pytest.approx(2.0)
    assert m.three_parallel_pct == 50.0 and m.three_meeting_pct == 50.0
    longest = np.array([metrics.longest_link(planar()), metrics.longest_link(wrist_at_tool())])
    assert longest == pytest.approx([1.0, np.sqrt(13)])  # planar unit links; the wrist's (0,-2,0)->(0,0,-3) link
    assert m.longest_link.median == pytest.approx(longest.mean())
    assert m.longest_link.p5 == pytest.approx(np.percentile(longest, 5))
    assert m.longest_link.p95 == pytest.approx(np.percentile(longest, 95))


def test_dataset_metrics_collision_share():
    """The rejection rate is the share of colliding configurations in percent: 100, 0 and 50 for known robots."""
    rng = np.random.default_rng(0)
    folded, straight = _folded_and_straight()
    assert metrics.dataset_metrics([folded], rng, n_configs=4, collision_samples=6).collision_pct == 100.0
    assert metrics.dataset_metrics([straight], rng, n_configs=4, collision_samples=6).collision_pct == 0.0
    assert metrics.dataset_metrics([folded, straight], rng, n_configs=4, collision_samples=6).collision_pct == 50.0
    assert metrics.dataset_metrics([folded], rng, n_configs=4).collision_pct is None


def test_dataset_table_script_smoke():
    """scripts/dataset_table.py prints one markdown table with our rows beside the paper's."""
    import os
    import subprocess
    import sys

    script = os.path.join(os.path.dirname(__file__), "..", "scripts", "dataset_table.py")
    out = subprocess.run([sys.executable, script, "--sample", "30", "--no-real", "--configs", "4",
                          "--collision-samples", "4", "--jobs", "1"], capture_output=True, text=True, check=True).stdout
    rows = [line for line in out.splitlines() if line.startswith("| ")]
    assert len(rows) == 1 + 4 * 2  # header, then ours + paper per synthetic class
    assert "| 6-DoF | ours | 30 |" in out and "| 9-DoF | paper | 99800 |" in out
