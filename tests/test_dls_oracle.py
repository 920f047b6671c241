"""One DLS step against an independent oracle: NumPy's solve of (J J^T + lambda^2 s I) y = W e on Pinocchio's
frame Jacobian and pose, to 1e-12 rad, with the weights, the damping and its adaptive scale s written out here
from the rule in cpp/include/morphik/dls.hpp; convergence judged by Pinocchio's FK.

The oracle never calls morphik's kinematics: J is `pin.getFrameJacobian(..., LOCAL_WORLD_ALIGNED)` of the tip
rotated into the base frame, the orientation error is the angular part of Pinocchio's `log6` of T^-1 T* moved
into the base frame, the position error is the base-frame difference of the tip positions (morphik's e,
cpp/src/kinematics.cpp `pose_error`; not log6's linear part, which mixes in the rotation)."""
import functools

import numpy as np
import pinocchio as pin
import pytest

from morphik import Solver, SolverOptions
from morphik.robots import real as robots

ADAPTIVE_REF = 0.1  # kAdaptiveRef: lambda^2 scaled by min(1, |W e| / 0.1)
TOL = 1e-12
# a 6-, 7-, 8- and 9-DoF chain; tiago's arm has continuous joints (cos/sin in Pinocchio's q)
NAMES = ["ur5", "panda", "tiago_arm", "icub_torso_yaw_left_arm", "talos_torso_left_arm"]


@functools.lru_cache(maxsize=None)
def loaded(name):
    e = robots.get(name)
    model = e.pinocchio_model()
    return e, model, model.createData(), e.chain(), model.getFrameId(e.base), model.getFrameId(e.tip)


def pin_pose_jacobian(name, angles):
    """Pinocchio's tip pose in the base frame (SE3) and its 6 x n Jacobian [v; omega] in the base frame."""
    e, model, data, chain, b, t = loaded(name)
    q = chain.to_pinocchio_q(angles)[0]
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    oMb, oMt = data.oMf[b], data.oMf[t]
    J = pin.getFrameJacobian(model, data, t, pin.LOCAL_WORLD_ALIGNED)[:, chain.pinocchio_map.idx_v]
    Rb = oMb.rotation
    return oMb.actInv(oMt), np.vstack([Rb.T @ J[:3], Rb.T @ J[3:]])


def oracle_error(P, X):
    """e = [t* - t; R log3(R^T R*)] of pose P (SE3) towards X (SE3), both in the base frame."""
    w_local = pin.log6(P.actInv(X)).angular  # log6's angular part is log3(R^T R*)
    return np.concatenate([X.translation - P.translation, P.rotation @ w_local])


def oracle_step(name, angles, X, damping, pos_weight=1.0, rot_weight=1.0, adaptive=True, active_set=False):
    """One damped least-squares step from `angles` (n,) towards X (SE3): (new angles clamped to the limits,
    position error, orientation error before the step). With `active_set`, the joints at a limit that the step
    pushes outwards are dropped from J and the step solved again on the others, until none is pushed out."""
    chain = loaded(name)[3]
    P, J = pin_pose_jacobian(name, angles)
    e = oracle_error(P, X)
    W = np.diag([pos_weight] * 3 + [rot_weight] * 3)
    Jw, ew = W @ J, W @ e
    s = min(1.0, np.linalg.norm(ew) / ADAPTIVE_REF) if adaptive else 1.0
    frozen = np.zeros(chain.n, dtype=bool)
    while True:
        Ja = np.where(frozen, 0.0, Jw)
        dq = Ja.T @ np.linalg.solve(Ja @ Ja.T + (damping ** 2 * s + 1e-18) * np.eye(6), ew)
        pushed_out = ((angles <= chain.lower) & (dq < 0)) | ((angles >= chain.upper) & (dq > 0))
        newly = pushed_out & ~frozen & (np.abs(Jw).sum(axis=0) > 0)
        if not active_set or not newly.any():
            break
        frozen |= newly
    new = np.clip(angles + dq, chain.lower, chain.upper)
    return new, np.linalg.norm(e[:3]), np.linalg.norm(pin.log3(P.rotation.T @ X.rotation))


def starts_and_targets(name, count, spread, seed, beyond=True):
    """Targets by Pinocchio FK of random in-limit configurations; starts `spread` rad away in every joint
    (clamped). With `beyond`, a quarter of the targets lie 0.05 rad beyond a limit in their first two joints,
    with starts at that limit, so that the step pushes through it and the clamp acts."""
    chain = loaded(name)[3]
    rng = np.random.default_rng(seed)
    goal = chain.random_q(count, rng)
    start = np.clip(goal + rng.uniform(-spread, spread, goal.shape), chain.lower, chain.upper)
    k = count // 4 if beyond else 0
    at_upper = rng.random((k, 2)) < 0.5
    goal[:k, :2] = np.where(at_upper, chain.upper[:2] + 0.05, chain.lower[:2] - 0.05)
    start[:k, :2] = np.where(at_upper, chain.upper[:2], chain.lower[:2])
    targets = [pin_pose_jacobian(name, g[None])[0] for g in goal]
    return start, targets


# (damping, pos_weight, rot_weight, adaptive, spread): the default, far and near starts (adaptive scale 1 and
# below 1), heavy damping, unequal weights, a position-only and an orientation-only step, no adaptation
CASES = [(0.05, 1.0, 1.0, True, 0.2), (0.05, 1.0, 1.0, True, 0.01), (0.05, 1.0, 1.0, True, 0.001),
         (0.3, 1.0, 1.0, True, 0.2), (0.05, 2.5, 0.4, True, 0.1), (0.05, 1.0, 0.0, True, 0.2),
         (0.05, 0.0, 1.0, True, 0.2), (0.1, 1.0, 1.0, False, 0.02)]


@pytest.mark.parametrize("name", NAMES)
def test_one_dls_step_equals_numpy_damped_least_squares_on_pinocchio(name):
    """Chain.polish(steps=1) lands on the oracle's step to 1e-12 rad for every case, and its errors before and
    after the step equal Pinocchio's; the adaptive scale is exercised above and below 1."""
    chain = loaded(name)[3]
    scales = []
    for k, (lam, pw, rw, adaptive, spread) in enumerate(CASES):
        start, targets = starts_and_targets(name, 8, spread, seed=k)
        T = np.stack([X.homogeneous for X in targets])
        r = chain.polish(start, T, steps=1, damping=lam, pos_weight=pw, rot_weight=rw, adaptive=adaptive)
        for i, X in enumerate(targets):
            want, ep, eo = oracle_step(name, start[i], X, lam, pw, rw, adaptive)
            np.testing.assert_allclose(r.q[i], want, rtol=0, atol=TOL, err_msg=f"case {k} row {i}")
            np.testing.assert_allclose([r.position_error[i, 0], r.orientation_error[i, 0]], [ep, eo], rtol=0, atol=TOL)
            P = pin_pose_jacobian(name, r.q[i][None])[0]
            np.testing.assert_allclose(r.position_error[i, 1], np.linalg.norm(P.translation - X.translation),
                                       rtol=0, atol=TOL)
            e = oracle_error(pin_pose_jacobian(name, start[i][None])[0], X)
            scales.append(np.linalg.norm(np.r_[pw * e[:3], rw * e[3:]]) / ADAPTIVE_REF)
        assert np.all((r.q >= chain.lower) & (r.q <= chain.upper))  # exact, no slack
    assert min(scales) < 0.1 and max(scales) > 1.0


@pytest.mark.parametrize("name", NAMES)
def test_one_active_set_step_equals_the_oracle(name):
    """With `active_set`, one step lands on the oracle's active-set step to 1e-12 rad in every case; on the starts
    at a limit with the target beyond it, that step differs from the plain clamped one (the set acted)."""
    chain = loaded(name)[3]
    acted = 0
    for k, (lam, pw, rw, adaptive, spread) in enumerate(CASES):
        start, targets = starts_and_targets(name, 8, spread, seed=k)
        T = np.stack([X.homogeneous for X in targets])
        r = chain.dls(start, T, 1, lam, pw, rw, adaptive, active_set=True)
        for i, X in enumerate(targets):
            want = oracle_step(name, start[i], X, lam, pw, rw, adaptive, active_set=True)[0]
            np.testing.assert_allclose(r.q[i], want, rtol=0, atol=TOL, err_msg=f"case {k} row {i}")
            acted += np.abs(want - oracle_step(name, start[i], X, lam, pw, rw, adaptive)[0]).max() > 1e-6
        assert np.all((r.q >= chain.lower) & (r.q <= chain.upper))
    assert acted >= len(CASES)  # about one row per case of the 2 at a limit


def starts_at_a_limit(name, count, seed):
    """Targets by Pinocchio FK of configurations with one joint exactly at a limit; starts 0.15 rad away in the
    other joints, that joint at its limit too (where a plain clamped step keeps counting on it)."""
    chain = loaded(name)[3]
    rng = np.random.default_rng(seed)
    goal = chain.random_q(count, rng)
    rows, j = np.arange(count), rng.integers(0, chain.n, count)
    goal[rows, j] = np.where(rng.random(count) < 0.5, chain.upper[j], chain.lower[j])
    start = np.clip(goal + rng.uniform(-0.15, 0.15, goal.shape), chain.lower, chain.upper)
    start[rows, j] = goal[rows, j]
    return start, [pin_pose_jacobian(name, g[None])[0] for g in goal]


@pytest.mark.parametrize("name", ["panda", "tiago_arm"])
def test_active_set_converges_where_a_joint_sits_at_its_limit(name):
    """Redundant arms, a joint at its limit in the solution and the start: 10 active-set steps reach 1e-9 m and
    rad by Pinocchio's FK on at least 85% of 64 targets, at least 25 points more than the plain clamped step
    (panda 92% against 53%, tiago 95% against 39% when written)."""
    chain = loaded(name)[3]
    start, targets = starts_at_a_limit(name, 64, seed=5)
    T = np.stack([X.homogeneous for X in targets])

    def reached(q):
        out = []
        for qi, X in zip(q, targets):
            P = pin_pose_jacobian(name, qi[None])[0]
            out.append(np.linalg.norm(P.translation - X.translation) < 1e-9
                       and np.linalg.norm(pin.log3(P.rotation.T @ X.rotation)) < 1e-9)
        return np.mean(out)

    active = reached(chain.dls(start, T, 10, 0.05, 1.0, 1.0, True, active_set=True).q)
    plain = reached(chain.dls(start, T, 10, 0.05, 1.0, 1.0, True, active_set=False).q)
    assert active >= 0.85 and active >= plain + 0.25, (active, plain)


@pytest.mark.parametrize("name", ["panda", "tiago_arm"])
def test_dls_steps_follow_the_oracle_and_converge_by_pinocchio_fk(name):
    """Ten steps of Chain.polish equal ten oracle steps (each to 1e-12 rad of the oracle's step from the same
    configuration), and the result reaches its target by Pinocchio's FK to 1e-9 m and 1e-9 rad."""
    chain = loaded(name)[3]
    start, targets = starts_and_targets(name, 6, 0.15, seed=11, beyond=False)
    T = np.stack([X.homogeneous for X in targets])
    q = start.copy()
    for _ in range(10):
        nxt = chain.polish(q, T, steps=1).q
        for i, X in enumerate(targets):
            np.testing.assert_allclose(nxt[i], oracle_step(name, q[i], X, 0.05)[0], rtol=0, atol=TOL)
        q = nxt
    np.testing.assert_array_equal(chain.polish(start, T, steps=10).q, q)  # the multi-step loop is these steps
    for i, X in enumerate(targets):
        P = pin_pose_jacobian(name, q[i][None])[0]
        assert np.linalg.norm(P.translation - X.translation) < 1e-9
        assert np.linalg.norm(pin.log3(P.rotation.T @ X.rotation)) < 1e-9


@pytest.mark.parametrize("name", ["ur5", "panda", "talos_torso_left_arm"])
def test_solver_polish_is_the_oracle_step_on_the_unit_length_chain(name):
    """Solver.polish runs DLS on the canonical chain (reach 1): one step equals the oracle's step in the robot's
    frame with the position rows scaled by the canonical scale and the solver's damping, to 1e-12 rad, with and
    without the active set; its errors equal Pinocchio's; the defaults are the ones SolverOptions documents."""
    e, model = loaded(name)[:2]
    for lam, pw, rw, active in ((SolverOptions().damping, 1.0, 1.0, True), (0.2, 3.0, 0.5, True),
                                (SolverOptions().damping, 1.0, 1.0, False)):
        s = Solver(model, tip=e.tip, base=e.base, seeds="uniform",
                   options=SolverOptions(damping=lam, position_weight=pw, orientation_weight=rw, early_stop=False,
                                         active_set=active))
        sc = s.canonical.scale
        start, targets = starts_and_targets(name, 8, 0.2, seed=3)
        res = s.polish(s.chain.to_pinocchio_q(start), np.stack([X.homogeneous for X in targets]), steps=1)
        for i, X in enumerate(targets):
            want = oracle_step(name, start[i], X, lam, pw * sc, rw, active_set=active)[0]
            np.testing.assert_allclose(res.joint_angles[i], want, rtol=0, atol=TOL)
            P = pin_pose_jacobian(name, res.joint_angles[i][None])[0]
            np.testing.assert_allclose(res.position_error[i], np.linalg.norm(P.translation - X.translation),
                                       rtol=0, atol=TOL)
            np.testing.assert_allclose(res.orientation_error[i], np.linalg.norm(pin.log3(P.rotation.T @ X.rotation)),
                                       rtol=0, atol=TOL)
    assert SolverOptions().damping == 0.05 and SolverOptions().active_set
