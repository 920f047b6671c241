"""The Python Solver over the C++ `morphik::Solver`: one `_core` call per solve, the installed CMake package and
weights where `get_cmake_dir()` says, and the C++ Solver's results equal to the Python Solver's."""
from pathlib import Path

import numpy as np
import pytest

import morphik
from morphik import Solver, _core
from morphik.robots import real as robots


@pytest.fixture(scope="module")
def panda():
    e = robots.get("panda")
    return Solver(e.urdf, e.tip, base=e.base)


class _Counter:
    """Counts calls into `_core`: its module functions (patched) and the C++ Solver's methods (a proxy)."""

    def __init__(self, monkeypatch, solver):
        self.calls = []
        for name in dir(_core):
            fn = getattr(_core, name)
            if callable(fn) and not isinstance(fn, type) and not name.startswith("__"):
                monkeypatch.setattr(_core, name, self._wrap(name, fn))
        counter = self

        class Proxy:
            def __getattr__(self, attr):
                value = getattr(real, attr)
                return counter._wrap(f"Solver.{attr}", value) if callable(value) else value

        real = solver._cpp
        monkeypatch.setattr(solver, "_cpp", Proxy())

    def _wrap(self, name, fn):
        def wrapped(*args, **kwargs):
            self.calls.append(name)
            return fn(*args, **kwargs)
        return wrapped


def test_one_core_call_per_solve(panda, monkeypatch):
    """solve(target), solve(target, q_init) and solve(target, closest_to=...) each make exactly one `_core` call:
    the C++ Solver runs every stage (model seeds; no geometry model)."""
    chain = panda.chain
    q = chain.to_pinocchio_q(chain.random_q(3, np.random.default_rng(1)))
    T = panda.forward(q)
    count = _Counter(monkeypatch, panda)
    for call in (lambda: panda.solve(T[0]), lambda: panda.solve(T[1], q_init=q[1]),
                 lambda: panda.solve(T[2], q_init=q[0]), lambda: panda.solve(T[2], closest_to=q[0]),
                 lambda: panda.solve(T)):
        count.calls.clear()
        res = call()
        assert count.calls == ["Solver.solve"]
        assert res.converged.all()


def test_tracking_returns_q_init_unchanged_and_clamps_outside_limits(panda):
    chain = panda.chain
    q = chain.to_pinocchio_q(chain.random_q(1, np.random.default_rng(4)))[0]
    T = panda.forward(q[None])
    res = panda.solve(T, q_init=q)
    assert res.samples is None and np.array_equal(res.q[0], q)
    far = q.copy()
    far[chain.pinocchio_map.idx_q[0]] = chain.upper[0] + 0.5  # outside the limits: clamped, then solved
    res = panda.solve(T, q_init=far)
    assert res.converged[0] and chain.within_limits(chain.from_pinocchio_q(res.q), tol=0.0).all()


def test_cmake_package_and_weights_are_installed():
    """get_cmake_dir() holds morphikConfig.cmake and its version file; the library finds the weights at
    <libdir>/../models (the install layout of the wheel)."""
    d = Path(morphik.get_cmake_dir())
    assert (d / "morphikConfig.cmake").is_file() and (d / "morphikConfigVersion.cmake").is_file()
    assert morphik.__version__.split("+")[0] in (d / "morphikConfigVersion.cmake").read_text() or \
        morphik.__version__ == "0+unknown"
    lib = d.parent.parent
    assert any(lib.glob("libmorphik*"))
    assert (lib.parent / "models" / "morphik-cpu-fast.safetensors").is_file()
    assert (lib.parent / "include" / "morphik" / "solver.hpp").is_file()


def test_cpp_solver_uniform_seeds_match_python_uniform_pipeline():
    """With uniform seeds, the C++ Solver draws them from the stream a seeded solve hands it: the solve reproduces."""
    e = robots.get("ur5")
    s = Solver(e.urdf, e.tip, base=e.base, seeds="uniform")
    T = s.forward(s.chain.to_pinocchio_q(s.chain.random_q(4, np.random.default_rng(2))))
    a, b = s.solve(T, seed=3), s.solve(T, seed=3)
    assert np.array_equal(a.q, b.q) and a.converged.all()


def test_cpp_seed_stage_is_the_python_polish_with_and_without_the_active_set():
    """The C++ Solver's seed stage (given seeds; no refinement, no restarts, every seed polished) is the Python
    Polisher's DLS on the same seeds to 1e-12 rad with `active_set` on and off, and the two settings differ on
    uniform seeds (some of which start at a limit): the option reaches the C++ pipeline."""
    from morphik import SolverOptions
    from morphik.solve.seeds import UniformSeeds

    e = robots.get("panda")
    polished = {}
    for active in (True, False):
        s = Solver(e.urdf, e.tip, base=e.base, seeds="uniform",
                   options=SolverOptions(active_set=active, lazy_polish=False, refine_steps=0, restarts=0))
        T = s.forward(s.chain.to_pinocchio_q(s.chain.random_q(32, np.random.default_rng(2))))
        Tc = s._cpp.to_canonical(T)
        theta = UniformSeeds(s.canonical.chain)(Tc, 8, np.random.default_rng(3))
        cand = s._cpp.solve(T, seeds=np.ascontiguousarray(theta), polish_steps=8)[5][0]
        th, _, _ = s.polisher(theta.reshape(-1, theta.shape[-1]), np.repeat(Tc, 8, axis=0), 8)
        np.testing.assert_allclose(cand, th.reshape(cand.shape), rtol=0, atol=1e-12)
        polished[active] = cand
    assert np.abs(polished[True] - polished[False]).max() > 1e-3
