"""The fused candidate stages (`_core.solve_candidates`, `Polisher.candidates`) against the step-by-step NumPy
reference (`pipeline_reference`: refine, restarts, the most accurate pick, the final polish), and their answers
against Pinocchio."""
import numpy as np
import pinocchio as pin
import pytest

from morphik import Solver, SolverOptions, _core
from morphik.robots import real as robots
from morphik.solve.polish import Polisher
from morphik.solve.seeds import UniformSeeds

import pipeline_reference as reference


@pytest.fixture(scope="module")
def panda():
    e = robots.get("panda")
    return e, Solver(e.pinocchio_model(), tip=e.tip, base=e.base, seeds="uniform", options=SolverOptions(seed=0))


def targets(solver, k, rng):
    """k reachable targets (FK of random in-limit configurations) in the base frame."""
    return solver.forward(solver.chain.to_pinocchio_q(solver.chain.random_q(k, rng)))


def stepwise(solver, theta, Tc, steps, rng):
    """The Python stages on candidates `theta (B,S,n)`: polish, refine (restarts from `rng`), select, final."""
    pol, o = solver.polisher, solver.options
    B, S, n = theta.shape
    th, ep, eo = pol(theta.reshape(B * S, n), np.repeat(Tc, S, axis=0), steps)
    th, ep, eo = th.reshape(B, S, n), ep.reshape(B, S), eo.reshape(B, S)
    reference.refine(solver, th, ep, eo, Tc, rng)
    ok = pol.in_spec(ep, eo)
    return th, ep, eo, ok, reference.select(solver, th, ep, eo, ok, Tc, steps)


def fused(solver, theta, Tc, steps, seed=0):
    o = solver.options
    return solver.polisher.candidates(theta, Tc, steps, refine_steps=o.refine_steps,
                                      refine_candidates=o.refine_candidates, restarts=o.restarts,
                                      restart_rounds=o.restart_rounds, restart_steps=o.restart_steps,
                                      final_steps=o.final_steps, seed=seed)


def test_fused_stages_match_the_python_stages_without_restarts(panda):
    """Polish, refine, select and final polish in one C++ call give the Python stages' answer (restarts off:
    their draws come from different generators)."""
    e, base = panda
    solver = Solver(e.pinocchio_model(), tip=e.tip, base=e.base, seeds="uniform",
                    options=SolverOptions(seed=0, restarts=0))
    rng = np.random.default_rng(0)
    _, Tc = solver.to_canonical(targets(solver, 24, rng))
    theta = UniformSeeds(solver.canonical.chain)(Tc, 6, rng)
    th, ep, eo, ok, res = stepwise(solver, theta.copy(), Tc, 2, rng)
    assert not ok.any(axis=1).all() and ok.any(), "the case must exercise both the refinement and plain targets"
    th_c, ep_c, eo_c, ok_c, pick, th_sel, ep_sel, eo_sel, ok_sel = fused(solver, theta, Tc, 2)
    np.testing.assert_allclose(th_c, th, atol=1e-12)
    np.testing.assert_allclose(ep_c, ep, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(eo_c, eo, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(ok_c, ok)
    np.testing.assert_array_equal(ok_sel, res[3])
    # the same candidate selected where the fused final polish took it (it may polish the next ones, or a
    # restart, where the first stops short of machine precision: then it is at least as accurate)
    first = pick == np.argmin(np.where(ok, solver.polisher.score(ep, eo), np.inf), axis=1)
    assert first[ok.any(axis=1)].mean() >= 0.75
    score_c, score_p = solver.polisher.score(ep_sel, eo_sel), solver.polisher.score(res[1], res[2])
    assert np.all(score_c[ok_sel] <= score_p[ok_sel] + 1e-9)
    assert np.all(ep_sel[ok_sel] < 1e-9) and np.all(eo_sel[ok_sel] < 1e-9)  # polished to machine precision
    same = first & ok_sel
    # from the same in-spec start, the two final polishes move < 0.05 rad (a 7-DoF arm: not to the same point)
    np.testing.assert_allclose(th_sel[same], res[0][same], atol=0.05)


def test_fused_restarts_solve_what_bad_seeds_miss_and_reproduce(panda):
    """Seeds at a joint limit corner reach no target in 1 step: the refinement and the uniform restarts
    (drawn in C++) find solutions that Pinocchio confirms, inside the limits; a seed reproduces them."""
    e, solver = panda
    rng = np.random.default_rng(1)
    T = targets(solver, 16, rng)
    _, Tc = solver.to_canonical(T)
    c = solver.canonical.chain
    theta = np.broadcast_to(c.lower + 1e-3, (16, 4, c.n)).copy()
    out = fused(solver, theta, Tc, 1, seed=7)
    again = fused(solver, theta, Tc, 1, seed=7)
    other = fused(solver, theta, Tc, 1, seed=8)
    for a, b in zip(out, again):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(out[0], other[0])
    th_sel, ep_sel, eo_sel, ok_sel = out[5], out[6], out[7], out[8]
    assert ok_sel.mean() >= 0.9
    assert np.all((out[0] >= c.lower) & (out[0] <= c.upper))
    model = e.pinocchio_model()
    data = model.createData()
    angles, q = solver.to_user(th_sel)
    for i in np.flatnonzero(ok_sel):
        pin.framesForwardKinematics(model, data, q[i])
        X = data.oMf[model.getFrameId(e.base)].actInv(data.oMf[model.getFrameId(e.tip)])
        e_p, e_o = np.linalg.norm(X.translation - T[i, :3, 3]), np.linalg.norm(pin.log3(X.rotation.T @ T[i, :3, :3]))
        assert e_p < 1e-3 and e_o < np.radians(1)
        assert abs(e_p - ep_sel[i]) < 1e-10 and abs(e_o - eo_sel[i]) < 1e-10


def test_fused_zero_steps_returns_raw_errors(panda):
    """polish_steps 0: the seeds' own errors, untouched seeds, the most accurate one selected."""
    _, solver = panda
    rng = np.random.default_rng(2)
    _, Tc = solver.to_canonical(targets(solver, 5, rng))
    theta = UniformSeeds(solver.canonical.chain)(Tc, 8, rng)
    th, ep, eo, ok, pick, th_sel, ep_sel, eo_sel, ok_sel = fused(solver, theta, Tc, 0)
    np.testing.assert_array_equal(th, theta)
    e_p, e_o = solver.polisher.errors(theta.reshape(-1, theta.shape[2]), np.repeat(Tc, 8, axis=0))
    np.testing.assert_allclose(ep, e_p.reshape(5, 8), rtol=1e-12)
    np.testing.assert_array_equal(pick, np.argmin(solver.polisher.score(ep, eo), axis=1))
    np.testing.assert_array_equal(th_sel, theta[np.arange(5), pick])


def test_solve_candidates_checks_shapes(panda):
    _, solver = panda
    pol: Polisher = solver.polisher
    _, Tc = solver.to_canonical(targets(solver, 2, np.random.default_rng(3)))
    n = solver.chain.n
    with pytest.raises(ValueError, match="theta must have shape"):
        pol.candidates(np.zeros((2, n)), Tc, 3, refine_steps=1, refine_candidates=1, restarts=0, restart_rounds=0,
                       restart_steps=0, final_steps=0)
    with pytest.raises(ValueError, match="targets must have shape"):
        pol.candidates(np.zeros((3, 2, n)), Tc, 3, refine_steps=1, refine_candidates=1, restarts=0,
                       restart_rounds=0, restart_steps=0, final_steps=0)
    with pytest.raises(ValueError, match="NaN"):
        pol.candidates(np.full((2, 2, n), np.nan), Tc, 3, refine_steps=1, refine_candidates=1, restarts=0,
                       restart_rounds=0, restart_steps=0, final_steps=0)
    assert "solve_candidates" in dir(_core)
