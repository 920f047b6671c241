"""`morphik.Solver` end to end on example-robot-data robots, judged with Pinocchio's own FK.

Uses the shipped checkpoint, and only it: a checkpoint that does not load (or loads untrained) fails every test
that needs it, rather than passing quietly on an untrained stand-in."""
import os
import tempfile

import numpy as np
import pinocchio as pin
import pytest

from morphik import InvalidChain, InvalidTarget, Solver, SolverOptions, UnknownFrame, UnsupportedJoint
from morphik.robots import real as robots
from morphik.solve.seeds import ConfigurationSeeds

ROBOTS = [("panda", 7), ("ur5", 6), ("talos_torso_left_arm", 9)]


def shipped_net():
    """The shipped checkpoint, loaded; a CheckpointError or an untrained network fails the caller."""
    from morphik.learn.checkpoint import load_checkpoint

    net = load_checkpoint()
    assert (net.metadata.get("progress") or {}).get("step", 0) > 0, "the shipped checkpoint holds no training"
    return net


@pytest.fixture(scope="module")
def net():
    return shipped_net()


@pytest.fixture(scope="module")
def solvers(net):
    out = {}
    for name, _ in ROBOTS:
        e = robots.get(name)
        out[name] = (e, Solver(e.pinocchio_model(), tip=e.tip, base=e.base, checkpoint=net, options=SolverOptions(seed=0)))
    return out


def pin_pose(model, data, q, base, tip):
    """Tip pose relative to base by Pinocchio's framesForwardKinematics on the full model."""
    pin.framesForwardKinematics(model, data, np.asarray(q, dtype=np.float64))
    return data.oMf[model.getFrameId(base)].actInv(data.oMf[model.getFrameId(tip)])


def pin_targets(e, model, k, rng):
    """k reachable targets: Pinocchio FK of random in-limit chain configurations (limits from the model)."""
    data = model.createData()
    chain = e.chain()
    q = chain.to_pinocchio_q(chain.random_q(k, rng))
    return np.stack([pin_pose(model, data, qq, e.base, e.tip).homogeneous for qq in q])


def in_model_limits(model, solver, q, tol=0.0):
    """Revolute chain joints within the model's position limits (exactly: the clamp is exact); continuous ones on
    the unit circle."""
    m = solver.chain.pinocchio_map
    rev, con = ~m.continuous, m.continuous
    iq = m.idx_q
    ok = np.all((q[iq[rev]] >= model.lowerPositionLimit[iq[rev]] - tol) & (q[iq[rev]] <= model.upperPositionLimit[iq[rev]] + tol))
    return ok and np.allclose(q[iq[con]] ** 2 + q[iq[con] + 1] ** 2, 1.0)


@pytest.mark.parametrize("name,dof", ROBOTS)
def test_converged_solutions_pass_pinocchio_fk_and_limits(solvers, name, dof):
    """Every converged solution reaches its target under Pinocchio's FK of the full model and lies within limits."""
    e, solver = solvers[name]
    assert solver.chain.n == dof
    model = e.pinocchio_model()
    data = model.createData()
    T = pin_targets(e, model, 24, np.random.default_rng(1))
    res = solver.solve(T, samples=16)
    assert res.q.shape == (24, model.nq)
    assert res.converged.mean() >= 0.75, f"only {res.converged.mean():.0%} converged"
    opt = solver.options
    for q, X, ok in zip(res.q, T, res.converged):
        if not ok:
            continue
        P = pin_pose(model, data, q, e.base, e.tip)
        assert np.linalg.norm(P.translation - X[:3, 3]) < opt.position_tolerance * 1.001
        assert np.linalg.norm(pin.log3(P.rotation.T @ X[:3, :3])) < opt.orientation_tolerance * 1.001
        assert in_model_limits(model, solver, q)


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_lazy_polish_converges_where_every_seed_polished_does_and_leaves_seeds_unpolished(net, name):
    """`lazy_polish` (the default) against every seed polished, on the same seeds (same `seed`): the same targets
    converge, each lazy answer reaches its target under Pinocchio's FK to machine precision, and where a target's
    best seed did it, the other seeds come back as seeded (the raw seeds of `polish_steps=0`), not polished.
    Where no candidate polishes exactly (one final step), the answer is exactly the eager one."""
    e = robots.get(name)
    model = e.pinocchio_model()
    data = model.createData()
    lazy = Solver(model, tip=e.tip, base=e.base, checkpoint=net, options=SolverOptions(seed=3))
    eager = Solver(model, tip=e.tip, base=e.base, checkpoint=net, options=SolverOptions(seed=3, lazy_polish=False))
    T = pin_targets(e, model, 24, np.random.default_rng(5))
    raw = lazy.solve(T, polish_steps=0)
    a, b = lazy.solve(T), eager.solve(T)
    assert a.converged.all() and b.converged.all()
    untouched = np.all(a.samples.joint_angles == raw.samples.joint_angles, axis=-1)  # (B, S): seeds left as drawn
    assert untouched.any(axis=1).sum() >= 4, "the best seed should settle some targets with the others unpolished"
    assert not np.all(b.samples.joint_angles == raw.samples.joint_angles, axis=-1).any(axis=1).all()
    for q, X in zip(a.q, T):
        P = pin_pose(model, data, q, e.base, e.tip)
        assert np.linalg.norm(P.translation - X[:3, 3]) < 1e-9
        assert np.linalg.norm(pin.log3(P.rotation.T @ X[:3, :3])) < 1e-9
        assert in_model_limits(model, lazy, q)
    # One final step seldom reaches machine precision: the lazy polish then stops early only where it did, and
    # elsewhere falls back to every seed polished, the answer exactly the eager one.
    short = dict(seed=3, final_steps=1)
    a = Solver(model, tip=e.tip, base=e.base, checkpoint=net, options=SolverOptions(**short)).solve(T)
    b = Solver(model, tip=e.tip, base=e.base, checkpoint=net, options=SolverOptions(**short, lazy_polish=False)).solve(T)
    untouched = np.all(a.samples.joint_angles == raw.samples.joint_angles, axis=-1).any(axis=1)
    assert (~untouched).sum() >= len(T) // 2  # mostly the fallback: the comparison below has substance
    for k in np.flatnonzero(untouched):
        P = pin_pose(model, data, a.q[k], e.base, e.tip)
        assert np.linalg.norm(P.translation - T[k][:3, 3]) < 1e-9, "stopped early on an inexact answer"
    np.testing.assert_array_equal(a.q[~untouched], b.q[~untouched])


def test_lazy_restarts_stop_at_the_first_exact_start_and_converge_where_every_start_polished_does(net):
    """With seeds that seldom reach their targets (one uniform seed, 1 DLS step, no refinement) most targets go to
    the restarts.
    Lazily, a round stops at its first start that polishes to machine precision: that start is the one
    candidate in spec, where every start polished puts several in spec. The same targets converge (both take the
    restarts from the same stream), and every lazy answer reaches its target under Pinocchio's FK."""
    e = robots.get("panda")
    model = e.pinocchio_model()
    data = model.createData()
    common = dict(seed=4, refine_steps=0, restarts=16, restart_rounds=3, restart_targets=64)
    make = lambda **kw: Solver(model, tip=e.tip, base=e.base, seeds="uniform", options=SolverOptions(**{**common, **kw}))  # noqa: E731
    lazy, eager = make(), make(lazy_polish=False)
    T = pin_targets(e, model, 32, np.random.default_rng(8))
    seeded = make(restarts=0).solve(T, samples=4, polish_steps=1).converged
    assert (~seeded).sum() >= 8  # the restarts run for most targets
    a, b = lazy.solve(T, samples=4, polish_steps=1), eager.solve(T, samples=4, polish_steps=1)
    np.testing.assert_array_equal(a.converged, b.converged)
    assert a.converged.sum() >= 30
    rescued = a.converged & ~seeded
    assert np.all(a.samples.converged[rescued].sum(axis=1) == 1)  # the first exact start, and no other
    assert (b.samples.converged[rescued].sum(axis=1) > 1).any()   # every start polished: several in spec
    for q, X, ok in zip(a.q, T, a.converged):
        if ok:
            P = pin_pose(model, data, q, e.base, e.tip)
            assert np.linalg.norm(P.translation - X[:3, 3]) < 1e-9
            assert np.linalg.norm(pin.log3(P.rotation.T @ X[:3, :3])) < 1e-9
            assert in_model_limits(model, lazy, q)
    # One final step seldom polishes a start to machine precision: a lazy round may stop early only on a start
    # that did, so wherever the lazy answer differs from the eager one it is exact, and elsewhere they are equal.
    a1 = make(final_steps=1).solve(T, samples=4, polish_steps=1)
    b1 = make(final_steps=1, lazy_polish=False).solve(T, samples=4, polish_steps=1)
    same = np.all(a1.q == b1.q, axis=1)
    assert (same & ~seeded).sum() >= 4  # rescued targets where the lazy rounds ran as the eager ones
    for k in np.flatnonzero(~same):
        P = pin_pose(model, data, a1.q[k], e.base, e.tip)
        assert np.linalg.norm(P.translation - T[k][:3, 3]) < 1e-9, "a lazy round stopped on an inexact start"


def test_closest_to_returns_nearest_converged_candidate(solvers):
    """With `closest_to`, solve() returns the converged candidate nearest that configuration: no converged
    sample of the same solve is nearer, and a reference that already solves the target comes back itself."""
    e, solver = solvers["panda"]
    model = e.pinocchio_model()
    X = pin_targets(e, model, 1, np.random.default_rng(2))
    far = [solver.chain.to_pinocchio_q(solver.chain.random_q(1, np.random.default_rng(s)))[0] for s in range(3)]
    for ref in far:
        res = solver.solve(X, samples=16, polish_steps=20, closest_to=ref, seed=5)
        ref_angles = solver.chain.from_pinocchio_q(ref)[0]
        s = res.samples
        ok = np.flatnonzero(s.converged[0])
        assert res.converged[0] and len(ok) >= 2
        d = np.linalg.norm(s.joint_angles[0][ok] - ref_angles, axis=1)
        # the final DLS steps move the pick by the last sub-millimetre of error: ~1e-4 rad
        assert np.linalg.norm(res.joint_angles[0] - ref_angles) <= d.min() + 1e-3
    best = solver.solve(X, samples=16, polish_steps=20, seed=5)
    assert best.converged[0]
    # a reference configuration that solves the target: continuity, it comes back (polished by final steps only)
    res = solver.solve(X, samples=16, closest_to=best.q[0], seed=6)
    np.testing.assert_allclose(res.joint_angles[0], best.joint_angles[0], atol=1e-5)
    assert res.position_error[0] < 1e-6  # the final polish takes the pick to machine precision



def test_wrapped_distance_compares_continuous_joints_modulo_a_turn():
    """Continuous joints are compared modulo 2 pi: -3.1 rad is 0.08 rad from +3.1 rad, not 6.2."""
    from morphik.solve.select import wrapped_distance

    d = wrapped_distance(np.array([3.1, 3.1]), np.array([-3.1, -3.1]), continuous=np.array([True, False]))
    np.testing.assert_allclose(d, [2 * np.pi - 6.2, 6.2], atol=1e-12)


def test_q_init_that_solves_comes_back_unchanged_without_seeds(solvers):
    """The tracking path: a q_init already in spec is returned bit for bit, and no seeds are drawn."""
    e, solver = solvers["panda"]
    chain = solver.chain
    q = chain.to_pinocchio_q(chain.random_q(5, np.random.default_rng(9)))
    T = solver.forward(q)
    calls = []

    def counting(Tc, k, rng):
        calls.append(k)
        return solver.uniform(Tc, k, rng)

    tracker = Solver(e.pinocchio_model(), tip=e.tip, base=e.base, seeds=counting)
    res = tracker.solve(T, q_init=q)
    assert res.converged.all() and not calls
    np.testing.assert_array_equal(res.q, q)
    # a nearby q_init is polished into spec, still without seeds
    res = tracker.solve(T, q_init=q + 0.01 * (np.arange(q.shape[1]) % 2))
    assert res.converged.all() and not calls
    # a far one joins the candidates
    res = tracker.solve(T[:1], q_init=pin_neutral_far(solver))
    assert calls and res.converged[0]


def pin_neutral_far(solver):
    return solver.chain.to_pinocchio_q(solver.chain.lower + 0.01)[0]


def test_uniform_seeds_are_a_public_baseline(solvers):
    """`seeds="uniform"` runs the same pipeline with seeds uniform within the limits (no network needed)."""
    e, _ = solvers["ur5"]
    s = Solver(e.pinocchio_model(), tip=e.tip, base=e.base, seeds="uniform")
    assert s._net is None
    T = s.forward(s.chain.to_pinocchio_q(s.chain.random_q(8, np.random.default_rng(4))))
    res = s.solve(T, seed=1)
    assert res.converged.mean() >= 0.75
    again = s.solve(T, seed=1)
    np.testing.assert_array_equal(res.q, again.q)
    raw = s.solve(T, polish_steps=0, seed=2).samples
    th = raw.joint_angles
    assert np.all((th >= s.chain.lower) & (th <= s.chain.upper))


def test_sample_shapes_and_limits_are_exact(solvers):
    """sample(): (S, nq) for one target, (B, S, nq) for B; every returned angle lies inside the limits exactly."""
    e, solver = solvers["panda"]
    T = solver.forward(solver.chain.to_pinocchio_q(solver.chain.random_q(3, np.random.default_rng(5))))
    one = solver.sample(T[0], n=32, seed=0)
    assert one.q.shape == (32, solver.pin_model.nq) and one.converged.shape == (32,)
    many = solver.sample(T, n=8, seed=0)
    assert many.q.shape == (3, 8, solver.pin_model.nq) and len(many.distinct()) == 3
    for s in (one, many):
        a = s.joint_angles
        assert np.all(a >= solver.chain.lower) and np.all(a <= solver.chain.upper)


def test_huge_sample_counts_run_in_bounded_memory(solvers):
    """100,000 samples for one target run in chunks (peak memory well under 1 GB)."""
    import resource
    import subprocess
    import sys

    e, _ = solvers["ur5"]
    code = ("import numpy as np, resource, morphik\n"
            "from morphik import robots\n"
            f"e = robots.get({e.name!r})\n"
            "s = morphik.Solver(e.pinocchio_model(), tip=e.tip, base=e.base)\n"
            "T = s.forward(s.chain.to_pinocchio_q(s.chain.mid))\n"
            "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "r = s.sample(T, n=100000, polish_steps=1, seed=0)\n"
            "assert r.q.shape[0] == 100000\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    grown_kb = int(out.stdout.strip().splitlines()[-1])
    assert grown_kb < 1_000_000, f"sample(n=100000) grew the process by {grown_kb / 1e6:.2f} GB"
    del resource


@pytest.fixture(scope="module")
def panda_geometry():
    e = robots.get("panda")
    model = e.pinocchio_model()
    share = robots.example_robot_data_dir().parent.parent
    geom = pin.buildGeomFromUrdf(model, e.urdf, pin.COLLISION, package_dirs=[str(share)])
    geom.addAllCollisionPairs()
    pin.removeCollisionPairs(model, geom, str(robots.example_robot_data_dir() / "panda_description" / "srdf" / "panda.srdf"))
    return e, model, geom


def test_collision_filter_drops_self_colliding_configuration(net, panda_geometry):
    """A target whose only candidate is in self-collision (Pinocchio/coal meshes) is unconverged with the
    geometry model and converged without it; every converged solution of the filtered solver is collision-free."""
    e, model, geom = panda_geometry
    data, gdata = model.createData(), geom.createData()
    assert not pin.computeCollisions(model, data, geom, gdata, pin.neutral(model), True)
    chain = e.chain()
    rng = np.random.default_rng(0)
    bad = next(th for th in chain.random_q(500, rng)
               if pin.computeCollisions(model, data, geom, gdata, chain.to_pinocchio_q(th)[0], True))
    T = chain.fk(bad)
    plain = Solver(model, tip=e.tip, base=e.base, checkpoint=net)
    aware = Solver(model, tip=e.tip, base=e.base, checkpoint=net, geometry_model=geom)
    theta = plain.canonical.to_canonical_q(bad)  # every seed is the colliding configuration itself
    plain = Solver(model, tip=e.tip, base=e.base, seeds=ConfigurationSeeds(theta))
    aware = Solver(model, tip=e.tip, base=e.base, geometry_model=geom, seeds=ConfigurationSeeds(theta),
                   options=SolverOptions(restarts=0))  # no rescue can leave the colliding branch
    assert plain.solve(T).converged[0]
    r = aware.solve(T)
    assert not r.converged[0]
    assert not aware.sample(T, n=8).converged.any()
    # tracking from the colliding solution: not returned as converged
    r = aware.solve(T, q_init=chain.to_pinocchio_q(bad)[0])
    assert not r.converged[0]
    # the real pipeline: converged solutions are collision-free
    aware = Solver(model, tip=e.tip, base=e.base, checkpoint=net, geometry_model=geom, options=SolverOptions(seed=0))
    targets = chain.fk(chain.random_q(16, np.random.default_rng(3)))
    res = aware.solve(targets)
    assert res.converged.any()
    for q in res.q[res.converged]:
        assert not pin.computeCollisions(model, data, geom, gdata, q, True)


@pytest.mark.parametrize("lazy", [True, False])
def test_collision_veto_sends_colliding_answers_to_the_rescue(panda_geometry, lazy):
    """The collision check is the C++ stages' veto, not a filter after them: where every seed lands on an exact
    but self-colliding solution, the uniform restarts run and find a collision-free one for some targets, which
    Pinocchio/coal confirm; without the geometry model the colliding solution comes back converged. Both with the
    lazy polish (a restart that settles is taken at once) and without it (restarts replace candidates by rank, so
    a vetoed candidate must rank behind every other)."""
    e, model, geom = panda_geometry
    data, gdata = model.createData(), geom.createData()
    chain = e.chain()
    rng = np.random.default_rng(0)
    bad = [th for th in chain.random_q(400, rng)
           if pin.computeCollisions(model, data, geom, gdata, chain.to_pinocchio_q(th)[0], True)][:8]
    rescued = 0
    for th in bad:
        T = chain.fk(th)
        theta = Solver(model, tip=e.tip, base=e.base).canonical.to_canonical_q(th)
        plain = Solver(model, tip=e.tip, base=e.base, seeds=ConfigurationSeeds(theta))
        r0 = plain.solve(T)
        assert r0.converged[0] and pin.computeCollisions(model, data, geom, gdata, r0.q[0], True)
        aware = Solver(model, tip=e.tip, base=e.base, geometry_model=geom, seeds=ConfigurationSeeds(theta),
                       options=SolverOptions(seed=0, lazy_polish=lazy))
        r = aware.solve(T)
        if r.converged[0]:
            rescued += 1
            assert not pin.computeCollisions(model, data, geom, gdata, r.q[0], True)
            assert r.position_error[0] < 1e-3 and r.orientation_error[0] < np.radians(1)
    assert rescued >= 2


def test_admissible_veto_in_the_core_call(solvers):
    """`_core.Solver.solve(admissible=...)`: a veto that accepts all changes nothing (bit for bit), one that
    refuses all leaves nothing converged, it is asked with Pinocchio configurations (nq,), and an exception it
    raises comes out of the call."""
    _, solver = solvers["panda"]
    core = solver._cpp
    T = solver.forward(solver.chain.to_pinocchio_q(solver.chain.random_q(6, np.random.default_rng(4))))
    seen = []

    def yes(q):
        seen.append(q.shape)
        return True

    a = core.solve(T, samples=4, stream=11)
    b = core.solve(T, samples=4, stream=11, admissible=yes)
    for x, y in zip(a[:5], b[:5]):
        np.testing.assert_array_equal(x, y)
    assert seen and set(seen) == {(solver.pin_model.nq,)}
    c = core.solve(T, samples=4, stream=11, admissible=lambda q: False)
    assert not c[4].any() and not c[5][3].any()
    with pytest.raises(ZeroDivisionError):
        core.solve(T, samples=4, stream=11, admissible=lambda q: 1 / 0)
    with pytest.raises(ValueError, match="callable"):
        core.solve(T, samples=4, stream=11, admissible=3)


def test_nan_or_inf_target_raises_invalid_target(solvers):
    """NaN or inf in a target raises InvalidTarget (and so does a non-rotation block)."""
    _, solver = solvers["ur5"]
    T = np.repeat(np.eye(4)[None], 2, 0)
    for bad in (np.nan, np.inf, -np.inf):
        X = T.copy()
        X[1, 0, 3] = bad
        with pytest.raises(InvalidTarget):
            solver.solve(X)
    X = T.copy()
    X[0, :3, :3] *= 2
    with pytest.raises(InvalidTarget):
        solver.solve(X)


def synthetic_urdf(n, prismatic_at=None):
    """A URDF string of a serial chain of n joints (revolute; one prismatic at index `prismatic_at`)."""
    links = "".join(f'<link name="l{i}"/>' for i in range(n + 1))
    joints = ""
    for i in range(n):
        kind = "prismatic" if i == prismatic_at else "revolute"
        axis = ["0 0 1", "0 1 0", "1 0 0"][i % 3]
        joints += (f'<joint name="j{i}" type="{kind}"><parent link="l{i}"/><child link="l{i + 1}"/>'
                   f'<origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="{axis}"/>'
                   f'<limit lower="-2" upper="2" effort="1" velocity="1"/></joint>')
    return f'<?xml version="1.0"?><robot name="synthetic{n}">{links}{joints}</robot>'


def model_of(text):
    with tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False) as fh:
        fh.write(text)
    try:
        return pin.buildModelFromUrdf(fh.name)
    finally:
        os.unlink(fh.name)


@pytest.mark.parametrize("n", [5, 10])
def test_chain_outside_6_to_9_dof_raises_invalid_chain(net, n):
    """A 5- or 10-joint chain raises InvalidChain at construction."""
    with pytest.raises(InvalidChain):
        Solver(model_of(synthetic_urdf(n)), tip=f"l{n}", checkpoint=net)


def test_real_5_dof_subchain_raises_invalid_chain(net):
    """Panda base -> link5 (5 joints) raises InvalidChain."""
    e = robots.get("panda")
    with pytest.raises(InvalidChain):
        Solver(e.pinocchio_model(), tip="panda_link5", base=e.base, checkpoint=net)


def test_prismatic_joint_in_chain_raises_unsupported_joint(net):
    """A prismatic joint on the base->tip path raises UnsupportedJoint."""
    with pytest.raises(UnsupportedJoint):
        Solver(model_of(synthetic_urdf(7, prismatic_at=3)), tip="l7", checkpoint=net)


def test_unknown_tip_raises_unknown_frame(net):
    """An unknown tip (or base) frame raises UnknownFrame."""
    e = robots.get("panda")
    with pytest.raises(UnknownFrame):
        Solver(e.pinocchio_model(), tip="no_such_frame", checkpoint=net)
    with pytest.raises(UnknownFrame):
        Solver(e.pinocchio_model(), tip=e.tip, base="no_such_base", checkpoint=net)


def test_unreachable_target_comes_back_unconverged(solvers):
    """A target far outside the workspace returns converged=False with a finite best effort, no exception."""
    e, solver = solvers["panda"]
    X = np.eye(4)
    X[:3, 3] = [5.0, 0.0, 0.5]
    reach = pin_targets(e, e.pinocchio_model(), 1, np.random.default_rng(4))[0]
    res = solver.solve(np.stack([X, reach]))
    assert not res.converged[0] and res.converged[1]
    assert np.isfinite(res.q).all() and res.position_error[0] > 3.0
    assert solver.chain.within_limits(res.joint_angles).all()


def test_vectorised_distinct_count_matches_sample_set_rule():
    """evaluation.distinct_counts (batched over poses) counts exactly what SampleSet.distinct keeps."""
    from morphik.bench import distinct_counts
    from morphik.solve.solver import distinct_solutions

    rng = np.random.default_rng(5)
    A = rng.normal(scale=0.3, size=(20, 32, 7))
    ok = rng.random((20, 32)) < 0.7
    want = [len(distinct_solutions(A[p][ok[p]], 0.25)) for p in range(20)]
    np.testing.assert_array_equal(distinct_counts(A, ok, 0.25), want)


def test_sample_explores_at_its_own_temperature(net):
    """`sample()` draws model seeds at `sample_noise_scale` (solve keeps `noise_scale`): with the same seed, a
    hotter setting spreads the raw samples wider in joint space; None gives solve's own temperature."""
    e = robots.get("panda")
    model = e.pinocchio_model()
    T = pin_targets(e, model, 1, np.random.default_rng(8))[0]

    def spread(scale):
        s = Solver(model, tip=e.tip, base=e.base, checkpoint=net,
                   options=SolverOptions(seed=0, sample_noise_scale=scale))
        a = s.sample(T, n=256, polish_steps=0, seed=3).joint_angles
        return float(np.mean(np.std(a, axis=0))), s

    cold, s_cold = spread(None)
    hot, s_hot = spread(3.0)
    assert s_cold.sample_seed_source is s_cold.seed_source
    assert s_hot.sample_seed_source.noise_scale == 3.0 and s_hot.seed_source.noise_scale == 1.25
    if getattr(s_hot.seed_source, "one_step", False):  # a flow model's ODE always starts from N(0, I)
        assert hot > 1.1 * cold


def test_sample_spreads_over_whole_turns_and_finds_more_distinct_solutions(solvers):
    """On UR5, `sample(turns=True)` with `sample_symmetries` (the default) returns the same share of converged
    samples as without, all still converged by Pinocchio's FK, and more distinct joint-space solutions (the
    paper's count): the wraps a prior's draws in one turn miss. The arm shapes stay the same."""
    e, solver = solvers["ur5"]
    model = solver.pin_model
    T = pin_targets(e, model, 4, np.random.default_rng(12))
    flat = Solver(model, tip=e.tip, base=e.base, checkpoint=solver.net, options=SolverOptions(seed=0, sample_symmetries=False))
    more = 0
    for X in T:
        a, b = flat.sample(X, n=64, seed=1, turns=True), solver.sample(X, n=64, seed=1, turns=True)
        np.testing.assert_array_equal(a.converged, b.converged)
        data = model.createData()
        for q in b.q[b.converged]:  # converged by Pinocchio's FK, not morphik's
            P = pin_pose(model, data, q, e.base, e.tip)
            assert np.linalg.norm(P.translation - X[:3, 3]) < 1e-3
            assert np.linalg.norm(pin.log3(P.rotation.T @ X[:3, :3])) < np.radians(1.0)
        more += len(b.distinct(turns=True)) - len(a.distinct(turns=True))
        assert len(b.distinct(turns=True)) >= len(a.distinct(turns=True))
        assert len(b.distinct()) == len(a.distinct())  # UR5 has no flip triple: the same arm shapes
    assert more > 0


def test_python_defaults_are_the_cpp_solvers():
    """`SolverOptions`' defaults and the module constants come from the C++ `morphik::SolverOptions`
    (`_core.solver_defaults()`): every shared field, and a Python and a C++ solve of the same seeds agree."""
    from morphik import _core
    from morphik.solve import solver as mod

    d = _core.solver_defaults()
    o = SolverOptions()
    shared = [k for k in d if hasattr(o, k)]
    assert len(shared) >= 20
    for k in shared:
        assert getattr(o, k) == d[k], k
    assert (mod.MODEL_SAMPLES, mod.UNIFORM_SAMPLES, mod.POLISH_STEPS, mod.SAMPLE_POLISH_STEPS) == (
        d["model_samples"], d["uniform_samples"], d["polish_steps"], d["sample_polish_steps"])
    assert 0 < d["restart_share"] < 1 and d["model_samples"] >= 1 and d["polish_steps"] >= 1
