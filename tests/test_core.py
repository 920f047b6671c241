"""The C++ core through `Chain`: Jacobians, DLS, capsules against coal, canonical form, bad input."""
import ast
import pathlib

import coal
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import morphik
from morphik import Chain, _core
from morphik.robot.chain import pack, pose_error


def random_chain(rng, n=7, scale=1.0):
    w = rng.normal(size=(n, 3))
    p = rng.normal(size=(n, 3)) * scale
    M = np.eye(4)
    M[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * np.sign(np.linalg.det(np.linalg.qr(rng.normal(size=(3, 3)))[0]))
    if np.linalg.det(M[:3, :3]) < 0:
        M[:3, 0] *= -1
    M[:3, 3] = rng.normal(size=3) * scale
    lo = rng.uniform(-3, 0, n)
    return Chain(w, p, lo, lo + rng.uniform(0.5, 3, n), M)


def random_rigid(rng):
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(Q) < 0:
        Q[:, 0] *= -1
    G = np.eye(4)
    G[:3, :3], G[:3, 3] = Q, rng.normal(size=3)
    return G


def transformed(chain, G):
    """The same robot with its base moved by the rigid transform G."""
    return Chain(chain.w @ G[:3, :3].T, chain.p @ G[:3, :3].T + G[:3, 3], chain.lower, chain.upper, G @ chain.M)


def canon_vec(chain):
    return chain.canonical().chain.parameter_vector()


def test_jacobian_matches_finite_differences():
    """Each Jacobian column is the central finite difference of FK (linear and angular rows)."""
    rng = np.random.default_rng(0)
    c = random_chain(rng)
    q = c.random_q(8, rng)
    T, J = c.fk_jacobian(q)
    eps = 1e-6
    for i in range(c.n):
        dq = np.zeros(c.n)
        dq[i] = eps
        Tp, Tm = c.fk(q + dq), c.fk(q - dq)
        v = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * eps)
        Om = (Tp[:, :3, :3] - Tm[:, :3, :3]) / (2 * eps) @ T[:, :3, :3].transpose(0, 2, 1)
        om = np.stack([Om[:, 2, 1], Om[:, 0, 2], Om[:, 1, 0]], 1)
        assert np.abs(v - J[:, :3, i]).max() < 1e-7
        assert np.abs(om - J[:, 3:, i]).max() < 1e-7


def test_fk_at_zero_is_home_pose():
    """FK at q = 0 is the home tool pose M."""
    c = random_chain(np.random.default_rng(1))
    assert np.abs(c.fk(np.zeros(c.n))[0] - c.M).max() < 1e-15


def test_dls_lowers_error_each_step_and_converges():
    """DLS from nearby starts lowers the error at every step and reaches < 1e-9 in position and orientation."""
    rng = np.random.default_rng(2)
    c = random_chain(rng)
    c = Chain(c.w, c.p, c.lower - 10, c.upper + 10, c.M)  # limits far away: pure convergence
    q = c.random_q(32, rng)
    T = c.fk(q)
    res = c.polish(q + 0.05 * rng.normal(size=q.shape), T, steps=12)
    total = res.position_error + res.orientation_error
    assert np.all(np.diff(total, axis=1) <= 1e-12)
    assert res.position_error[:, -1].max() < 1e-9 and res.orientation_error[:, -1].max() < 1e-9
    ep, eo = c.pose_error(res.q, T)
    assert np.allclose(ep, res.position_error[:, -1]) and np.allclose(eo, res.orientation_error[:, -1], atol=1e-12)


def test_dls_respects_limits():
    """Every DLS result lies within the joint limits, even towards targets outside them."""
    rng = np.random.default_rng(3)
    c = random_chain(rng)
    wide = Chain(c.w, c.p, c.lower - 2, c.upper + 2, c.M)
    T = wide.fk(wide.random_q(64, rng))
    res = c.polish(c.random_q(64, rng), T, steps=5)
    assert np.all(c.within_limits(res.q, tol=0))


def test_polished_angles_map_back_inside_the_limits_exactly():
    """Canonical polishing clamps to the canonical limits; mapped back (q = flips * theta + offsets) every angle
    lies in [lower, upper] with no tolerance, including the many that end on a limit."""
    rng = np.random.default_rng(30)
    on_limit = 0
    for _ in range(40):
        c = random_chain(rng)
        cc = c.canonical()
        wide = Chain(c.w, c.p, c.lower - 3, c.upper + 3, c.M)
        T = cc.to_canonical_pose(wide.fk(wide.random_q(32, rng)))
        q = cc.to_original_q(cc.chain.polish(cc.chain.random_q(32, rng), T, steps=5).q)
        assert np.all((q >= c.lower) & (q <= c.upper))
        on_limit += np.sum(np.isclose(q, c.lower, rtol=0, atol=1e-12) | np.isclose(q, c.upper, rtol=0, atol=1e-12))
        # the canonical limits themselves map inside
        for theta in (cc.chain.lower, cc.chain.upper):
            qq = cc.to_original_q(theta)
            assert np.all((qq >= c.lower) & (qq <= c.upper))
    assert on_limit > 100


def test_canonical_limits_lose_at_most_an_ulp():
    """The canonical half-range is (upper - lower) / 2 shrunk by at most a few ulps, and symmetric."""
    rng = np.random.default_rng(31)
    for _ in range(20):
        c = random_chain(rng)
        cc = c.canonical().chain
        half = 0.5 * (c.upper - c.lower)
        assert np.all(cc.upper <= half) and np.all(half - cc.upper <= 4 * np.spacing(half))
        assert np.array_equal(cc.lower, -cc.upper)


def test_dls_zero_steps_reports_initial_error():
    """With steps=0 DLS returns the start and its error."""
    rng = np.random.default_rng(4)
    c = random_chain(rng)
    q, T = c.random_q(3, rng), c.fk(c.random_q(3, rng))
    res = c.polish(q, T, steps=0)
    ep, eo = c.pose_error(q, T)
    assert np.array_equal(res.q, q) and np.allclose(res.position_error[:, 0], ep) and np.allclose(res.orientation_error[:, 0], eo)


# early stop and weights -------------------------------------------------------------------------------------
def early_stop_case(seed=11, B=64):
    """A chain with wide limits, targets it can reach, starts at several distances (some converge, some not)."""
    rng = np.random.default_rng(seed)
    c = random_chain(rng)
    c = Chain(c.w, c.p, c.lower - 1, c.upper + 1, c.M)
    q = c.random_q(B, rng)
    start = q + rng.normal(size=q.shape) * np.repeat([0.02, 0.1, 0.4, 1.5], B // 4)[:, None]
    return c, np.clip(start, c.lower, c.upper), c.fk(q)


def test_early_stop_defaults_reproduce_the_full_run():
    """Without tolerances every sample takes all steps, bit for bit what the call without the new options gives."""
    c, q0, T = early_stop_case()
    a = c.polish(q0, T, steps=8)
    b = _core.dls(c.w, c.p, c.M, c.lower, c.upper, q0, T, 8, 0.05, 1.0, 1.0, True)
    assert len(b) == 3 and np.array_equal(a.q, b[0]) and np.array_equal(a.position_error, b[1])
    assert np.array_equal(a.orientation_error, b[2]) and np.all(a.steps == 8)


def test_early_stop_agrees_with_the_full_run_in_fewer_steps():
    """With tolerances a sample stops at the first step within them: its trajectory up to there, its q and its
    errors are those of the full run stopped at that step; samples that never get within them are unchanged."""
    c, q0, T = early_stop_case()
    steps, tp, to = 12, 1e-6, 1e-5
    full = c.polish(q0, T, steps=steps)
    early = c.polish(q0, T, steps=steps, pos_tol=tp, rot_tol=to)
    met = (full.position_error < tp) & (full.orientation_error < to)
    first = np.where(met.any(axis=1), met.argmax(axis=1), steps)
    assert np.array_equal(early.steps, first)
    converged = met.any(axis=1)
    assert 0 < converged.sum() < len(q0) and early.steps[converged].mean() < steps
    for b in range(len(q0)):
        k = first[b]
        assert np.array_equal(early.position_error[b, :k + 1], full.position_error[b, :k + 1])
        assert np.all(early.position_error[b, k:] == early.position_error[b, k])  # final errors repeated
        assert np.all(early.orientation_error[b, k:] == early.orientation_error[b, k])
    # q of a stopped sample is the full run's q after that many steps; unconverged samples equal the full run
    for k in np.unique(first):
        rows = first == k
        assert np.array_equal(early.q[rows], c.polish(q0[rows], T[rows], steps=int(k)).q)
    assert np.array_equal(early.q[~converged], full.q[~converged])
    ep, eo = c.pose_error(early.q, T)
    assert np.allclose(ep, early.position_error[:, -1], rtol=0, atol=1e-15)
    assert np.all(ep[converged] < tp) and np.all(eo[converged] < to)
    assert np.all(full.position_error[converged, -1] < tp) and np.all(full.orientation_error[converged, -1] < to)


def test_position_only_target_ignores_orientation_in_step_and_convergence():
    """rot_weight=0: the step follows the position error alone, and a sample stops once its position is within
    pos_tol whatever its orientation error."""
    c, q0, T = early_stop_case(seed=12)
    full = c.polish(q0, T, steps=15, rot_weight=0.0)
    early = c.polish(q0, T, steps=15, rot_weight=0.0, pos_tol=1e-6)
    met = full.position_error < 1e-6
    first = np.where(met.any(axis=1), met.argmax(axis=1), 15)
    assert np.array_equal(early.steps, first) and np.all(early.position_error[met.any(axis=1), -1] < 1e-6)
    # orientation is not driven to the target: most position-converged samples keep a real orientation error
    assert np.median(early.orientation_error[met.any(axis=1), -1]) > 1e-3
    # the orientation part of the target does not matter at all
    T2 = T.copy()
    T2[:, :3, :3] = np.eye(3)
    again = c.polish(q0, T2, steps=15, rot_weight=0.0, pos_tol=1e-6)
    assert np.array_equal(again.q, early.q) and np.array_equal(again.steps, early.steps)


def test_early_stop_never_accepts_a_start_outside_the_limits():
    """A start already on the target but outside the limits is clamped by one step, not returned as it is."""
    c, _, _ = early_stop_case()
    q = c.upper + 0.3
    T = Chain(c.w, c.p, c.lower - 5, c.upper + 5, c.M).fk(q)
    r = c.polish(q, T, steps=4, pos_tol=1e-3, rot_tol=1e-3)
    assert r.steps[0] >= 1 and np.all(c.within_limits(r.q, tol=0))


def test_early_stop_packed_equals_single_chain():
    """dls_packed with tolerances and return_steps gives the single-chain results."""
    rng = np.random.default_rng(13)
    chains = [random_chain(rng, n=n) for n in (6, 7, 8, 9)]
    P = pack(chains)
    q0, targets = np.zeros((4, 9)), np.zeros((4, 4, 4))
    for i, c in enumerate(chains):
        q = c.random_q(1, rng)
        q0[i, :c.n], targets[i] = np.clip(q + 0.05 * rng.normal(size=q.shape), c.lower, c.upper), c.fk(q)[0]
    qd, ep, eo, taken = _core.dls_packed(P.w, P.p, P.M, P.dof, P.lower, P.upper, q0, targets, 10,
                                         pos_tol=1e-6, rot_tol=1e-6, return_steps=True)
    for i, c in enumerate(chains):
        r = c.polish(q0[i:i + 1, :c.n], targets[i:i + 1], steps=10, pos_tol=1e-6, rot_tol=1e-6)
        assert np.array_equal(r.q[0], qd[i, :c.n]) and r.steps[0] == taken[i]
        assert np.array_equal(r.position_error[0], ep[i]) and np.array_equal(r.orientation_error[0], eo[i])
    assert np.any(taken < 10)


@pytest.mark.parametrize("kw", [dict(pos_tol=-1.0), dict(rot_tol=np.nan), dict(pos_weight=-1.0),
                                dict(rot_weight=np.nan), dict(damping=-0.1)])
def test_dls_rejects_bad_options(kw):
    c, q0, T = early_stop_case(B=4)
    with pytest.raises(ValueError, match=next(iter(kw))):
        c.polish(q0, T, **kw)


def coal_capsule_distance(a0, a1, ra, b0, b1, rb):
    def placed(x0, x1, r):
        d = x1 - x0
        L = np.linalg.norm(d)
        z = d / L
        x = np.cross(z, [1.0, 0, 0])
        if np.linalg.norm(x) < 1e-6:
            x = np.cross(z, [0, 1.0, 0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z], 1)
        return coal.Capsule(r, L), coal.Transform3s(R, (x0 + x1) / 2)

    (ga, Ta), (gb, Tb) = placed(a0, a1, ra), placed(b0, b1, rb)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    return coal.distance(ga, Ta, gb, Tb, req, res)


def test_capsule_distance_matches_coal():
    """Capsule surface distances (segment distance minus radii) match coal.distance to 1e-9."""
    rng = np.random.default_rng(5)
    worst, compared = 0.0, 0
    for _ in range(300):
        a0, a1, b0, b1 = (rng.normal(size=3) * 2 for _ in range(4))
        if rng.random() < 0.2:  # parallel segments, a known hard case
            b1 = b0 + (a1 - a0) * rng.uniform(0.2, 2)
        ra, rb = rng.uniform(0.01, 0.2, 2)
        ours = _core.segment_distance(a0, a1, b0, b1) - ra - rb
        ref = coal_capsule_distance(a0, a1, ra, b0, b1, rb)
        if ref > 0:  # coal reports penetration depth differently; compare separated pairs
            worst = max(worst, abs(ours - ref))
            compared += 1
    assert worst < 1e-9 and compared > 100


def test_self_collision_min_distance_matches_coal_on_chain():
    """The chain's minimum capsule distance equals the minimum of coal distances over its checked pairs."""
    rng = np.random.default_rng(6)
    c = random_chain(rng, n=7, scale=0.3)
    q = c.random_q(20, rng)
    radii = np.full(c.n, 0.02)
    _, dist = c.self_collision(q, radii=radii)
    pts = c.link_points(q)
    compared = 0
    for b in range(len(q)):
        ref = np.inf
        lens = np.linalg.norm(np.diff(pts[b], axis=0), axis=1)
        for i in range(c.n):
            for j in range(i + 2, c.n):
                if lens[i + 1:j].sum() < radii[i] + radii[j]:
                    continue
                d = coal_capsule_distance(pts[b, i], pts[b, i + 1], radii[i], pts[b, j], pts[b, j + 1], radii[j])
                ref = min(ref, d)
        if np.isfinite(ref) and ref > 0:
            assert abs(dist[b] - ref) < 1e-9
            compared += 1
    assert compared >= 5


def test_self_collision_detects_folded_chain():
    """A planar chain folded back onto itself collides; stretched out it does not."""
    n = 6
    w = np.tile([0, 0, 1.0], (n, 1))
    p = np.stack([np.arange(n) * 0.2, np.zeros(n), np.zeros(n)], 1)
    M = np.eye(4)
    M[0, 3] = n * 0.2
    c = Chain(w, p, -np.pi * np.ones(n), np.pi * np.ones(n), M, radii=np.full(n, 0.03))
    hit, d = c.self_collision(np.array([np.zeros(n), [0, np.pi * 0.95, np.pi * 0.95, 0, 0, 0]]))
    assert not hit[0] and d[0] > 0 and hit[1] and d[1] < 0


def test_packed_calls_match_single_chain_calls():
    """fk/dls/self-collision of packed chains equal the single-chain calls, padding included."""
    rng = np.random.default_rng(7)
    chains = [random_chain(rng, n=n) for n in (6, 7, 8, 9)]
    P = pack(chains)
    q = np.zeros((4, 9))
    for i, c in enumerate(chains):
        q[i, :c.n] = c.random_q(1, rng)[0]
    T = _core.fk_packed(P.w, P.p, P.M, P.dof, q)
    targets = np.stack([c.fk(c.random_q(1, rng))[0] for c in chains])
    qd, ep, _ = _core.dls_packed(P.w, P.p, P.M, P.dof, P.lower, P.upper, q, targets, 3)
    _, dist = _core.self_collision_packed(P.w, P.p, P.M, P.dof, q, P.radii)
    for i, c in enumerate(chains):
        assert np.abs(T[i] - c.fk(q[i, :c.n])[0]).max() < 1e-14
        r = c.polish(q[i:i + 1, :c.n], targets[i:i + 1], steps=3)
        assert np.abs(r.q[0] - qd[i, :c.n]).max() < 1e-12 and abs(r.position_error[0, -1] - ep[i, -1]) < 1e-12
        assert abs(c.self_collision(q[i, :c.n])[1][0] - dist[i]) < 1e-14


# canonical form ------------------------------------------------------------------------------------
chain_seeds = st.integers(min_value=0, max_value=2**31 - 1)


@settings(max_examples=60, deadline=None)
@given(chain_seeds)
def test_canonical_invariant_under_rigid_base_transform(seed):
    """The canonical parameters do not change when the robot's base is moved by a rigid transform."""
    rng = np.random.default_rng(seed)
    c = random_chain(rng, n=int(rng.integers(6, 10)))
    assert np.abs(canon_vec(c) - canon_vec(transformed(c, random_rigid(rng)))).max() < 1e-8


@settings(max_examples=60, deadline=None)
@given(chain_seeds)
def test_canonical_invariant_under_axis_flips_slides_and_scale(seed):
    """Flipping any axis (limits negated and swapped), sliding axis points and uniform scaling change nothing."""
    rng = np.random.default_rng(seed)
    c = random_chain(rng, n=int(rng.integers(6, 10)))
    flip = rng.random(c.n) < 0.5
    flip[0] = rng.random() < 0.5  # the first-axis reversal too
    s = np.where(flip, -1.0, 1.0)
    w = c.w * s[:, None]
    p = c.p + c.w * rng.normal(size=(c.n, 1))
    lo = np.where(flip, -c.upper, c.lower)
    hi = np.where(flip, -c.lower, c.upper)
    k = rng.uniform(0.1, 10)
    M = c.M.copy()
    M[:3, 3] *= k
    d = Chain(w, p * k, lo, hi, M)
    assert np.abs(canon_vec(c) - canon_vec(d)).max() < 1e-8
    assert c.fingerprint() == d.fingerprint()


@settings(max_examples=40, deadline=None)
@given(chain_seeds)
def test_canonical_maps_back_to_original_fk(seed):
    """FK of the canonical chain, mapped back through base, scale, flips and offsets, equals the original FK."""
    rng = np.random.default_rng(seed)
    c = random_chain(rng, n=int(rng.integers(6, 10)))
    cc = c.canonical()
    q = c.random_q(20, rng)
    T = cc.to_original_pose(cc.chain.fk(cc.to_canonical_q(q)))
    assert np.abs(T - c.fk(q)).max() < 1e-10
    assert np.abs(cc.to_original_q(cc.to_canonical_q(q)) - q).max() < 1e-12
    assert np.abs(cc.to_canonical_pose(c.fk(q)) - cc.chain.fk(cc.to_canonical_q(q))).max() < 1e-10


@settings(max_examples=40, deadline=None)
@given(chain_seeds)
def test_canonical_is_idempotent_and_normalised(seed):
    """Canonicalising twice changes nothing; the canonical chain has reach 1, first axis +z, symmetric limits."""
    rng = np.random.default_rng(seed)
    cc = random_chain(rng, n=int(rng.integers(6, 10))).canonical().chain
    again = cc.canonical()
    # nearly parallel neighbours make the closest-point solve ill-conditioned: equal to ~1e-11, not bit-exact
    assert np.abs(again.chain.parameter_vector() - cc.parameter_vector()).max() < 1e-9
    assert np.allclose(again.flips, 1) and np.allclose(again.offsets, 0) and abs(again.scale - 1) < 1e-9
    # reach is a sum of up to 10 segment lengths of a rescaled chain: 1 to a few ulps of 1e-12 (seed 62: 2.4e-12)
    assert abs(cc.reach - 1) < 1e-11 and np.allclose(cc.w[0], [0, 0, 1]) and np.allclose(cc.p[0], 0)
    assert np.allclose(cc.lower, -cc.upper)


def degenerate_chains():
    """Hand-made chains with parallel, intersecting and coincident axes, zero links, all-parallel axes, tool on axis."""
    z, x, y = np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    lim = np.full(6, 2.0)
    M = np.eye(4)
    M[:3, 3] = [0.3, 0.1, 0.9]
    out = {
        # UR-like: axes 2, 3, 4 parallel
        "parallel": Chain([z, y, y, y, z, y], [[0, 0, 0], [0, 0, 0.1], [0.4, 0, 0.1], [0.8, 0, 0.1], [0.8, 0.1, 0], [0.8, 0.1, 0.2]], -lim, lim, M),
        # spherical wrist: last three axes meet in one point (zero-length links)
        "intersecting": Chain([z, y, y, z, y, z], [[0, 0, 0], [0, 0, 0.3], [0, 0, 0.7], [0.2, 0, 1.0], [0.2, 0, 1.0], [0.2, 0, 1.0]], -lim, lim, M),
        # axis 1 coincides with axis 0
        "coincident": Chain([z, z, y, x, y, z], [[0, 0, 0], [0, 0, 0.5], [0, 0, 0.5], [0.3, 0, 0.5], [0.3, 0, 0.5], [0.5, 0, 0.5]], -lim, lim, M),
        "all_parallel": Chain([z] * 6, [[0.2 * k, 0.05 * k, 0] for k in range(6)], -lim, lim, M),
    }
    Mt = np.eye(4)
    Mt[:3, 3] = [0.2, 0, 1.3]  # tool on the last (z) axis
    out["tool_on_last_axis"] = Chain([z, y, y, z, y, z], [[0, 0, 0], [0, 0, 0.3], [0, 0, 0.7], [0.2, 0, 1.0], [0.2, 0, 1.0], [0.2, 0, 1.0]], -lim, lim, Mt)
    return out


@pytest.mark.parametrize("name", list(degenerate_chains()))
def test_canonical_degenerate_chains(name):
    """Degenerate chains canonicalise invariantly (base transform, flips), map back, and keep exact relations."""
    rng = np.random.default_rng(8)
    c = degenerate_chains()[name]
    cc = c.canonical()
    q = c.random_q(10, rng)
    assert np.abs(cc.to_original_pose(cc.chain.fk(cc.to_canonical_q(q))) - c.fk(q)).max() < 1e-10
    for _ in range(5):
        G = random_rigid(rng)
        flip = np.where(rng.random(c.n) < 0.5, -1.0, 1.0)
        d = transformed(Chain(c.w * flip[:, None], c.p, c.lower, c.upper, c.M), G)
        assert np.abs(canon_vec(c) - canon_vec(d)).max() < 1e-8
    dots = np.abs(np.sum(cc.chain.w[1:] * cc.chain.w[:-1], axis=1))
    assert np.allclose(dots, np.abs(np.sum(c.w[1:] * c.w[:-1], axis=1)), atol=1e-12)


def test_canonical_rejects_zero_length_chain():
    """A chain whose axes, points and tool all coincide has no canonical scale: ValueError."""
    z = np.array([0, 0, 1.0])
    with pytest.raises(ValueError, match="zero total length"):
        Chain([z] * 6, np.zeros((6, 3)), -np.ones(6), np.ones(6), np.eye(4)).canonical()


# bad input -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_configurations_and_poses_raise(bad):
    """NaN or inf in configurations, starts or target poses raises ValueError."""
    rng = np.random.default_rng(9)
    c = random_chain(rng)
    q = c.random_q(2, rng)
    T = c.fk(q)
    qb = q.copy()
    qb[1, 3] = bad
    Tb = T.copy()
    Tb[0, 1, 3] = bad
    for call in (lambda: c.fk(qb), lambda: c.jacobian(qb), lambda: c.polish(qb, T), lambda: c.polish(q, Tb),
                 lambda: c.self_collision(qb), lambda: _core.fk(c.w, c.p, c.M, qb)):
        with pytest.raises(ValueError, match="NaN or inf"):
            call()


def test_wrong_shapes_raise():
    """A configuration of the wrong width raises ValueError naming the expected shape."""
    c = random_chain(np.random.default_rng(10))
    with pytest.raises(ValueError, match=r"\(B, 7\)"):
        c.fk(np.zeros((2, 6)))
    with pytest.raises(ValueError):
        _core.fk(c.w, c.p, c.M, np.zeros((2, 6)))


def binding_calls():
    """Valid arguments of every array-taking `_core` binding, as {name: (function, kwargs)}."""
    rng = np.random.default_rng(14)
    c = random_chain(rng)
    P = pack([c, random_chain(rng, n=6)])
    q, q9 = c.random_q(2, rng), np.zeros((2, 9))
    T = c.fk(q)
    one = dict(w=c.w, p=c.p, M=c.M)
    packed = dict(w=P.w, p=P.p, M=P.M, dof=P.dof)
    solver_args = dict(w=c.w, p=c.p, lower=c.lower, upper=c.upper, M=c.M, nq=c.n, idx_q=np.arange(c.n),
                       continuous=np.zeros(c.n, bool), q_ref=np.zeros(c.n), joint_names=[f"j{i}" for i in range(c.n)],
                       name="random", base="", tip="tool", seeds="uniform")
    uniform, model = _core.Solver(**solver_args), _core.Solver(**dict(solver_args, seeds="model"))
    return {
        "fk": (_core.fk, dict(one, q=q)),
        "fk_jacobian": (_core.fk_jacobian, dict(one, q=q)),
        "link_points": (_core.link_points, dict(one, q=q)),
        "dls": (_core.dls, dict(one, lower=c.lower, upper=c.upper, q0=q, targets=T)),
        "self_collision": (_core.self_collision, dict(one, q=q, radii=c.radii)),
        "segment_distance": (_core.segment_distance, dict(a0=np.zeros(3), a1=np.ones(3), b0=np.ones(3), b1=np.zeros(3))),
        "canonicalize": (_core.canonicalize, dict(one, lower=c.lower, upper=c.upper)),
        "reach": (_core.reach, one),
        "fk_packed": (_core.fk_packed, dict(packed, q=q9)),
        "dls_packed": (_core.dls_packed, dict(packed, lower=P.lower, upper=P.upper, q0=q9, targets=T)),
        "self_collision_packed": (_core.self_collision_packed, dict(packed, q=q9, radii=P.radii)),
        "pose_defects": (_core.pose_defects, dict(T=T, rot_tol=1e-6, bottom_tol=1e-9)),
        "flip_triples": (_core.flip_triples, dict(w=c.w, p=c.p)),
        "triples_meet": (_core.triples_meet, dict(w=c.w, p=c.p, tol=1e-9)),
        "spread_symmetries": (_core.spread_symmetries, dict(
            theta=q, lower=c.lower, upper=c.upper, turn_cols=np.array([0, 2]), flip_first=np.array([1, 4]),
            flip_mirror=np.array([0.0, np.pi]), seed=3)),
        "solve_candidates": (_core.solve_candidates, dict(
            one, lower=c.lower, upper=c.upper, theta=np.stack([q, q, q], axis=1), targets=T, polish_steps=2,
            damping=0.05, pos_weight=1.0, rot_weight=1.0, pos_spec=1e-3, rot_spec=0.0175, early_stop=True,
            refine_steps=3, refine_candidates=2, restarts=2, restart_rounds=1, restart_steps=3, final_steps=2)),
        "Solver": (_core.Solver, solver_args),
        "Solver.solve": (uniform.solve, dict(targets=T, seeds=np.stack([q, q, q], axis=1), q_init=q, closest_to=q)),
        "Solver.model_seeds": (model.model_seeds, dict(Tc=model.to_canonical(T), z=np.zeros((2, 3, 9), np.float32))),
        "Solver.to_canonical": (model.to_canonical, dict(T=T)),
    }


def wrong_shapes(a, rows_free=False):
    """Arrays of the wrong shape for an argument of shape a.shape: one entry short, flattened, one more axis, and
    (unless any number of rows is valid) one row short."""
    a = np.asarray(a)
    out = [a.reshape(-1)[:-1] if a.ndim == 1 else a[..., :-1], a.reshape(-1)[None, :], a[None]]
    if a.ndim >= 2:
        out.append(a.reshape(-1))
        if not rows_free:
            out.append(a[:-1] if a.shape[0] > 1 else np.concatenate([a, a]))
    return out


# n (or B and N) come from w, and B of dls from q0: a wrong one is reported through the arrays that disagree
SIZE_DEFINING = {(name, "w") for name in ("fk", "fk_jacobian", "link_points", "dls", "self_collision", "canonicalize",
                                          "reach", "fk_packed", "dls_packed", "self_collision_packed",
                                          "solve_candidates", "Solver")} | {("dls", "q0"), ("solve_candidates", "theta")} | \
    {("spread_symmetries", "lower"), ("spread_symmetries", "flip_first"), ("flip_triples", "w"), ("triples_meet", "w"),
     ("Solver.solve", "targets"),
     ("Solver.model_seeds", "Tc")}
ROWS_FREE = {("fk", "q"), ("fk_jacobian", "q"), ("link_points", "q"), ("self_collision", "q"), ("pose_defects", "T"),
             ("spread_symmetries", "theta"), ("Solver.solve", "q_init"), ("Solver.solve", "closest_to"),
             ("Solver.to_canonical", "T")}
# 1-D arguments of any length: only their rank is checked (one entry short is valid)
LENGTH_FREE = {("spread_symmetries", "turn_cols")}
NOT_ARRAYS = {("Solver", "joint_names")}  # a list of names (its length is checked: InvalidArgument)


def test_every_binding_is_covered_by_the_shape_tests():
    """Every function of `_core` that takes arrays is in binding_calls (a new binding must be added there)."""
    scalar_only = {"set_num_threads", "get_num_threads", "solver_defaults"}
    names = {n for n in dir(_core) if not n.startswith("_") and callable(getattr(_core, n))}
    assert names - scalar_only == {k.split(".")[0] for k in binding_calls()}


@pytest.mark.parametrize("name", list(binding_calls()))
def test_every_binding_rejects_wrong_shapes(name):
    """Each array argument of each binding, given the wrong shape, raises ValueError naming it and the expected
    shape (never reads past its input); the valid call works."""
    fn, kwargs = binding_calls()[name]
    fn(**kwargs)
    for arg, value in kwargs.items():
        if np.ndim(value) == 0 or (name, arg) in NOT_ARRAYS:  # scalar options
            continue
        pattern = r"must have shape \(|joints|joint slots" if (name, arg) in SIZE_DEFINING else rf"^{arg} must have shape \("
        bads = wrong_shapes(value, rows_free=(name, arg) in ROWS_FREE)
        if (name, arg) in LENGTH_FREE:
            bads = bads[1:]
        for bad in bads:
            with pytest.raises(ValueError, match=pattern):
                fn(**dict(kwargs, **{arg: bad}))


def test_shape_error_messages_name_the_expected_shape():
    """Messages say which argument, the expected shape with its named sizes, and the shape received."""
    fn, kw = binding_calls()["segment_distance"]
    with pytest.raises(ValueError, match=r"^a1 must have shape \(3,\), got \(2,\)$"):
        fn(**dict(kw, a1=np.zeros(2)))
    fn, kw = binding_calls()["fk"]
    with pytest.raises(ValueError, match=r"^q must have shape \(B, n=7\), got \(2, 6\)$"):
        fn(**dict(kw, q=np.zeros((2, 6))))
    fn, kw = binding_calls()["dls_packed"]
    with pytest.raises(ValueError, match=r"^targets must have shape \(B=2, 4, 4\), got \(1, 4, 4\)$"):
        fn(**dict(kw, targets=kw["targets"][:1]))
    with pytest.raises(ValueError, match=r"joint slots"):
        _core.fk_packed(np.zeros((1, 40, 3)), np.zeros((1, 40, 3)), np.zeros((1, 4, 4)), np.array([33]), np.zeros((1, 40)))


def test_limits_must_be_ordered_and_not_nan():
    """dls and canonicalize reject lower > upper and NaN limits (infinite limits are allowed in dls)."""
    fn, kw = binding_calls()["dls"]
    lo, hi = kw["lower"].copy(), kw["upper"].copy()
    lo[2] = hi[2] + 1
    with pytest.raises(ValueError, match="lower must not exceed upper"):
        fn(**dict(kw, lower=lo))
    with pytest.raises(ValueError, match="NaN"):
        fn(**dict(kw, upper=np.where(np.arange(len(hi)) == 1, np.nan, hi)))
    fn(**dict(kw, lower=np.full(len(lo), -np.inf), upper=np.full(len(lo), np.inf)))
    fn, kw = binding_calls()["canonicalize"]
    with pytest.raises(ValueError, match="lower must not exceed upper"):
        fn(**dict(kw, lower=lo))


def _runtime_signature(fn):
    """(positional names, keyword-only names, {name: default}) from a pybind11 docstring's signature line."""
    line = fn.__doc__.splitlines()[0]
    inner = line[line.index("(") + 1:line.rindex(") ->")]
    parts, depth, cur = [], 0, ""
    for ch in inner:
        depth += (ch in "[(") - (ch in "])")
        if ch == "," and depth == 0:
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    if cur.strip():
        parts.append(cur.strip())
    pos, kw, defaults, star = [], [], {}, False
    for part in parts:
        if part == "*":
            star = True
            continue
        name = part.split(":")[0].strip()
        (kw if star else pos).append(name)
        if "=" in part:
            defaults[name] = ast.literal_eval(part.rsplit("=", 1)[1].strip())
    return pos, kw, defaults


def test_stub_describes_every_binding_with_its_signature():
    """_core.pyi has one function per binding, with the same parameters, keyword-only markers and defaults;
    py.typed ships beside it."""
    pkg = pathlib.Path(morphik.__file__).parent
    tree = ast.parse((pkg / "_core.pyi").read_text())
    stub, classes = {}, set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            stub[node.name] = node  # the last definition (the implementation after any overloads)
        elif isinstance(node, ast.ClassDef):
            classes.add(node.name)
    names = {n for n in dir(_core) if not n.startswith("_") and callable(getattr(_core, n))}
    assert set(stub) | (classes & names) == names
    for name, node in stub.items():
        pos, kw, defaults = _runtime_signature(getattr(_core, name))
        a = node.args
        assert [x.arg for x in a.args] == pos and [x.arg for x in a.kwonlyargs] == kw, name
        stub_defaults = dict(zip([x.arg for x in a.args][len(a.args) - len(a.defaults):],
                                 [ast.literal_eval(d) for d in a.defaults]))
        stub_defaults.update({x.arg: ast.literal_eval(d) for x, d in zip(a.kwonlyargs, a.kw_defaults) if d is not None})
        assert stub_defaults == defaults, name
        assert node.returns is not None and all(x.annotation is not None for x in a.args + a.kwonlyargs), name
    assert (pkg / "py.typed").is_file()


def test_pose_error_of_identity_and_known_rotation():
    """pose_error gives 0 for equal poses and the rotation angle for a known rotation."""
    T = np.eye(4)[None]
    R = np.eye(4)[None].copy()
    a = 0.7
    R[0, :2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    R[0, 0, 3] = 0.5
    ep, eo = pose_error(T, R)
    assert abs(ep[0] - 0.5) < 1e-15 and abs(eo[0] - a) < 1e-12
