"""The int8 forward pass (`SolverOptions.int8`, the default): one target's seeds come from int8 weights with a
scale per output column. Over many single targets on real arms, its raw best-of-16 is as accurate as the
weights as stored; and the option reaches the compiled pass (the seeds differ)."""
import numpy as np
import pytest

import morphik._core as _core
from morphik import Solver, SolverOptions, robots

pytestmark = pytest.mark.skipif(_core._OneStepForward.available_isas()[-1] == "generic",
                                reason="int8 kernels need AVX2 (x86-64)")


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_int8_seeds_are_as_accurate_as_the_stored_weights(name):
    e = robots.get(name)
    exact = Solver(e.urdf, e.tip, base=e.base, options=SolverOptions(int8=False))
    fast = Solver(e.urdf, e.tip, base=e.base)
    assert fast.options.int8
    q = exact.chain.random_q(48, np.random.default_rng(3))
    T = exact.forward(exact.chain.to_pinocchio_q(q))
    err = {True: [], False: []}
    moved = 0
    for k in range(len(T)):  # one target per call: the small-batch kernels
        a = exact.solve(T[k], samples=16, polish_steps=0, seed=k)
        b = fast.solve(T[k], samples=16, polish_steps=0, seed=k)
        err[False].append(a.position_error[0] / exact.chain.reach)
        err[True].append(b.position_error[0] / exact.chain.reach)
        moved += not np.array_equal(a.samples.joint_angles, b.samples.joint_angles)
    assert moved == len(T)  # the option reaches the compiled pass: every target's seeds differ
    e8, e16 = np.mean(err[True]), np.mean(err[False])
    assert e16 < 0.2  # the prior works here at all
    assert abs(e8 - e16) < 0.1 * e16 + 0.002, (e8, e16)
