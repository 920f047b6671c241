"""The torch capsule filter (`morphik.learn.capsules`) against the C++ core's `self_collision_packed`, which
tests/test_core.py checks against coal: identical verdicts and distances to rounding in float64 on thousands
of random configurations of zoo robots, the same verdicts in float32, and the device data source built on it."""
import numpy as np
import pytest
import torch

from morphik import _core
from morphik.learn import kinematics
from morphik.robots import zoo
from morphik.learn.capsules import link_points, segment_distance, self_collision
from morphik.robot.chain import Chain, PackedChains, pack


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def robots():
    """Zoo robots of every DoF (generator classes, zero-length links included), 300 per DoF."""
    return PackedChains.concatenate([zoo.generate_packed(d, 300, start=200) for d in zoo.DOFS])


def _configs(P: PackedChains, count: int, seed: int):
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, len(P), count)
    S = P.subset(rows)
    q = (S.lower + rng.random(S.lower.shape) * (S.upper - S.lower)) * (np.arange(9)[None] < S.dof[:, None])
    return S, np.ascontiguousarray(q)


def _torch(S: PackedChains, q, margin=0.0, dtype=torch.float64):
    t = torch.as_tensor
    col, dist = self_collision(t(S.w), t(S.p), t(S.M), t(S.dof), t(q), t(S.radii), margin, dtype=dtype)
    return col.numpy(), dist.double().numpy()


@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_verdicts_and_distances_equal_the_core_on_zoo_robots(robots, margin):
    S, q = _configs(robots, 5000, seed=1)
    col, dist = _core.self_collision_packed(S.w, S.p, S.M, S.dof, q, S.radii, margin)
    col_t, dist_t = _torch(S, q, margin)
    assert 0.05 < col.mean() < 0.6             # a real mix of colliding and free configurations
    np.testing.assert_array_equal(col_t, col)
    np.testing.assert_array_equal(np.isinf(dist_t), np.isinf(dist))
    fin = np.isfinite(dist)
    assert np.abs(dist_t[fin] - dist[fin]).max() < 1e-6 and np.abs(dist_t[fin] - dist[fin]).max() < 1e-12


def test_float32_verdicts_match_the_core(robots):
    S, q = _configs(robots, 5000, seed=2)
    col, dist = _core.self_collision_packed(S.w, S.p, S.M, S.dof, q, S.radii, 0.0)
    col_32, dist_32 = _torch(S, q, dtype=torch.float32)
    # a flip needs a distance within float32 rounding of the margin
    flips = col_32 != col
    assert flips.sum() <= 2 and (np.abs(dist[flips]) < 1e-5).all()
    fin = np.isfinite(dist)
    assert np.abs(dist_32[fin] - dist[fin]).max() < 1e-4


def test_link_points_equal_the_core(robots):
    S, q = _configs(robots, 400, seed=3)
    t = torch.as_tensor
    pts = link_points(t(S.w), t(S.p), t(S.M), t(S.dof), t(q)).numpy()
    for b in range(len(q)):
        n = int(S.dof[b])
        ref = _core.link_points(S.w[b, :n], S.p[b, :n], S.M[b], q[b:b + 1, :n])[0]
        np.testing.assert_allclose(pts[b, :n + 1], ref, atol=1e-12)
        np.testing.assert_allclose(pts[b, n:], np.repeat(ref[-1:], 9 - n + 1, 0), atol=1e-12)  # padding: the tool


def test_segment_distance_equals_the_core_on_hard_cases():
    """Random, parallel, crossing and degenerate (point) segments."""
    rng = np.random.default_rng(4)
    cases = []
    for k in range(400):
        a0, a1, b0, b1 = rng.normal(size=(4, 3))
        kind = k % 5
        if kind == 1:
            b1 = b0 + (a1 - a0) * rng.uniform(-2, 2)         # parallel
        elif kind == 2:
            a1 = a0.copy()                                    # a is a point
        elif kind == 3:
            b1 = b0.copy()                                    # b is a point
        elif kind == 4:
            a1, b1 = a0.copy(), b0.copy()                     # two points
        cases.append((a0, a1, b0, b1))
    arr = torch.as_tensor(np.array(cases))
    ours = segment_distance(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3]).numpy()
    ref = np.array([_core.segment_distance(*c) for c in cases])
    np.testing.assert_allclose(ours, ref, atol=1e-12, rtol=0)


def test_dropped_and_touching_links_follow_the_core_rule():
    """Chains with coincident axis points (zero-length links, dropped) and short links between capsules
    (pairs skipped): verdicts and distances equal the core's."""
    rng = np.random.default_rng(5)
    chains = []
    for k in range(60):
        n = 6 + k % 4
        w = rng.normal(size=(n, 3))
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        steps = rng.normal(size=(n, 3)) * 0.3
        steps[rng.random(n) < 0.3] = 0.0                      # coincident points: zero-length links
        steps[rng.random(n) < 0.2] *= 0.01                    # links shorter than two radii
        p = np.cumsum(steps, 0)
        M = np.eye(4)
        M[:3, 3] = p[-1] + rng.normal(size=3) * 0.3
        chains.append(Chain(w, p, -np.pi * np.ones(n), np.pi * np.ones(n), M, radii=np.full(n, 0.04)))
    P = pack(chains)
    S, q = _configs(P, 3000, seed=6)
    col, dist = _core.self_collision_packed(S.w, S.p, S.M, S.dof, q, S.radii, 0.0)
    col_t, dist_t = _torch(S, q)
    np.testing.assert_array_equal(col_t, col)
    np.testing.assert_array_equal(np.isinf(dist_t), np.isinf(dist))
    fin = np.isfinite(dist)
    assert np.abs(dist_t[fin] - dist[fin]).max() < 1e-12


def test_device_data_is_collision_free_and_consistent(robots):
    from morphik.learn.distill import DeviceData

    data = DeviceData(robots, "cpu")
    g = torch.Generator().manual_seed(0)
    ch, targets, theta = data.batch(512, g)
    assert targets.shape == (512, 4, 4) and theta.shape == (512, 9) and theta.dtype == torch.float32
    lo, up = ch.lower, ch.upper
    assert bool(((theta >= lo - 1e-6) & (theta <= up + 1e-6)).all())
    np.testing.assert_allclose(targets.numpy(), kinematics.fk(ch.w, ch.p, ch.M, theta).numpy(), atol=1e-6)
    # the C++ filter finds no collision but the few the filter gave up on (robots that collide nearly everywhere)
    kept = data.kept_colliding
    idx = torch.randint(len(robots), (4000,), generator=g)
    q = data.sample_q(idx, g).numpy()
    S = robots.subset(idx.numpy())
    col, _ = _core.self_collision_packed(S.w, S.p, S.M, S.dof, np.ascontiguousarray(q), S.radii, 0.0)
    assert col.sum() == data.kept_colliding - kept and col.mean() < 0.005


def test_device_data_gives_up_on_a_robot_that_always_collides(caplog):
    """As OnlineData: after RESAMPLE_ROUNDS redraws the colliding samples are kept, counted and logged."""
    from morphik.learn.distill import RESAMPLE_ROUNDS, DeviceData

    tool = np.eye(4)
    tool[:3, 3] = [0.5, 0.02, 0.0]
    points = [[0, 0, 0], [1, 0, 0], [1, 0.5, 0], [0.5, 0.5, 0], [0.4, 0.5, 0], [0.3, 0.5, 0]]
    chain = Chain(np.array([[0.0, 0.0, 1.0]] * 6), np.array(points, float), -1e-3 * np.ones(6), 1e-3 * np.ones(6),
                  tool, radii=np.full(6, 0.05))
    data = DeviceData(pack([chain]), "cpu")
    with caplog.at_level("WARNING", logger="morphik.learn.distill"):
        theta = data.sample_q(torch.zeros(5, dtype=torch.long), torch.Generator().manual_seed(0))
    assert theta.shape == (5, 9) and data.kept_colliding == 5
    assert f"still collide after {RESAMPLE_ROUNDS} redraws" in caplog.text


def test_device_data_draws_as_the_cpu_rejection_sampler(robots):
    """The batched redraws (several candidates per round) give the distribution of plain rejection sampling:
    per-joint means and spreads equal OnlineData's (C++ filter) within sampling error, on a robot that rejects
    a large share of uniform draws."""
    from morphik.learn.distill import DeviceData
    from morphik.learn.training import OnlineData

    # the robot that rejects most uniform draws, short of rejecting nearly all
    R = len(robots)
    rows = np.repeat(np.arange(R), 40)
    S = robots.subset(rows)
    rng = np.random.default_rng(9)
    q = np.ascontiguousarray((S.lower + rng.random(S.lower.shape) * (S.upper - S.lower)))
    col, _ = _core.self_collision_packed(S.w, S.p, S.M, S.dof, q, S.radii, 0.0)
    rate = col.reshape(R, 40).mean(1)
    robot = int(np.argmax(np.where(rate < 0.8, rate, 0)))
    assert rate[robot] > 0.3
    one = robots.subset([robot])
    idx = torch.zeros(20000, dtype=torch.long)
    a = DeviceData(one, "cpu").sample_q(idx, torch.Generator().manual_seed(1)).numpy()
    b = OnlineData(one).sample_q(idx, torch.Generator().manual_seed(2))
    n = int(one.dof[0])
    a, b = a[:, :n], b[:, :n]
    se = np.sqrt((a.var(0) + b.var(0)) / len(a))
    assert (np.abs(a.mean(0) - b.mean(0)) < 5 * se).all()
    assert (np.abs(a.std(0) - b.std(0)) < 0.05 * b.std(0)).all()
