"""The C++ core through `Chain`: Jacobians, DLS, capsules against coal, canonical form, bad input."""
import coal
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from morphik import Chain, _core
from morphik.chain import pack, pose_error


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


def test_dls_zero_steps_reports_initial_error():
    """With steps=0 DLS returns the start and its error."""
    rng = np.random.default_rng(4)
    c = random_chain(rng)
    q, T = c.random_q(3, rng), c.fk(c.random_q(3, rng))
    res = c.polish(q, T, steps=0)
    ep, eo = c.pose_error(q, T)
    assert np.array_equal(res.q, q) and np.allclose(res.position_error[:, 0], ep) and np.allclose(res.orientation_error[:, 0], eo)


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
    assert abs(cc.reach - 1) < 1e-12 and np.allclose(cc.w[0], [0, 0, 1]) and np.allclose(cc.p[0], 0)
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


def test_pose_error_of_identity_and_known_rotation():
    """pose_error gives 0 for equal poses and the rotation angle for a known rotation."""
    T = np.eye(4)[None]
    R = np.eye(4)[None].copy()
    a = 0.7
    R[0, :2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    R[0, 0, 3] = 0.5
    ep, eo = pose_error(T, R)
    assert abs(ep[0] - 0.5) < 1e-15 and abs(eo[0] - a) < 1e-12
