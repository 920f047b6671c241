"""Parity fixtures for the C++ tests (cpp/tests): what Python computes, written for ctest to check C++ against.

`test_write_cpp_fixtures` writes, per robot (Panda, UR5, xArm7 from example-robot-data; example-robot-data has no
iiwa), the Python import's chain and q map, its canonical form, the robot encoding and forward pass of the
shipped prior in torch, and Python `Solver.solve` results with the noise and restart stream they drew. ctest's
`cpp_fixtures` test runs this file with `MORPHIK_CPP_FIXTURES` set to its build folder; without the variable it
writes to a temporary folder and reads every file back (the format's round trip).

Format: one array per entry, `name ndim d0 d1 ...` on a line and its values (float64 repr, exact) on the next;
strings as `name s` and the string on the next line.
"""
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from morphik import Solver, SolverOptions
from morphik.solve.solver import POLISH_STEPS, call_stream
from morphik.robots import real as robots
from morphik.learn.checkpoint import default_checkpoint_path, load_checkpoint
from morphik.robot.chain import pack
from morphik.learn.tokens import chain_tensors
from morphik.learn.weights import weights_path_of

ROBOTS = ("panda", "ur5", "xarm7")


def write_fixture(path: Path, entries: dict) -> None:
    """Write `entries` ({name: array or str}) in the fixture format."""
    lines = []
    for name, v in entries.items():
        assert " " not in name
        if isinstance(v, str):
            assert "\n" not in v
            lines += [f"{name} s", v]
        else:
            a = np.asarray(v, dtype=np.float64)
            lines += [f"{name} {a.ndim} " + " ".join(str(d) for d in a.shape),
                      " ".join(repr(float(x)) for x in a.ravel())]
    path.write_text("\n".join(lines) + "\n")


def read_fixture(path: Path) -> dict:
    """Read a fixture file back (what cpp/tests/fixtures.hpp does in C++)."""
    lines, out = path.read_text().split("\n"), {}
    for i in range(0, len(lines) - 1, 2):
        head = lines[i].split()
        if head[1] == "s":
            out[head[0]] = lines[i + 1]
        else:
            shape = tuple(int(d) for d in head[2:2 + int(head[1])])
            vals = np.array([float(x) for x in lines[i + 1].split()], dtype=np.float64)
            out[head[0]] = vals.reshape(shape)
    return out


def robot_entries(name: str, net: torch.nn.Module) -> dict:
    """One robot's fixture: chain, map, canonical form, encoding, forward pass and solves."""
    r = robots.get(name)
    # the weights as stored (int8=False): a build without the int8 kernels (the sanitizer build's generic ones)
    # then reproduces the solves within rounding; the int8 pass has its own tests (tests/test_forward_int8.py)
    solver = Solver(r.urdf, r.tip, base=r.base, checkpoint=net, options=SolverOptions(int8=False))
    ch, m, can = solver.chain, solver.chain.pinocchio_map, solver.canonical
    e: dict = dict(urdf=str(r.urdf), tip=r.tip, base=r.base or "", name=ch.name, isa=solver._cpp.isa,
                   w=ch.w, p=ch.p, lower=ch.lower, upper=ch.upper, M=ch.M, nq=m.nq, idx_q=m.idx_q,
                   continuous=m.continuous, q_ref=m.q_ref,
                   can_w=can.chain.w, can_p=can.chain.p, can_lower=can.chain.lower, can_upper=can.chain.upper,
                   can_M=can.chain.M, can_base=can.base, can_flips=can.flips, can_offsets=can.offsets,
                   can_scale=can.scale)
    # the robot encoding and the forward pass in torch (float32), for 4 canonical targets and 16 noise draws
    rng = np.random.default_rng(11)
    cc = can.chain
    Tc = cc.fk(cc.random_q(4, rng))
    z = rng.standard_normal((4, 16, 9), dtype=np.float32)
    ct = chain_tensors(pack([cc]), dtype=torch.float32)
    with torch.inference_mode():
        cache = net.robot_cache(ct)
        ada, mask = net.encode_query(cache, torch.as_tensor(Tc, dtype=torch.float32))
        x = net.head(ada, mask, torch.from_numpy(z))
    e.update(enc_keys=np.stack([k[0].numpy() for k in cache.keys]), enc_values=np.stack([v[0].numpy() for v in cache.values]),
             enc_cond_part=cache.cond_part[0].numpy(), fwd_Tc=Tc, fwd_z=z, fwd_x=x.numpy())
    # Python solves: one call per target, with the stream Solver.solve hands C++ (its seeds are drawn there)
    q = ch.random_q(6, rng)
    T = ch.fk(q)
    e["targets"] = T
    for k in range(T.shape[0]):
        g = np.random.default_rng(100 + k)
        e[f"solve{k}_samples"] = np.array([float(solver.default_samples)])
        e[f"solve{k}_polish_steps"] = np.array([float(POLISH_STEPS)])  # solve()'s default, which C++ replays
        e[f"solve{k}_stream"] = str(call_stream(g))  # a decimal string: 62 bits do not fit a float64
        res = solver.solve(T[k], seed=100 + k)
        e[f"solve{k}_q"], e[f"solve{k}_ep"], e[f"solve{k}_eo"] = res.q[0], res.position_error, res.orientation_error
        e[f"solve{k}_ok"] = res.converged.astype(np.float64)
    # tracking: a q_init near the answer (the shortcut) and one far from it (a candidate beside the seeds)
    for k, step in enumerate((0.02, 0.8)):
        q_init = ch.to_pinocchio_q(np.clip(q[k] + step, ch.lower, ch.upper))[0]
        g = np.random.default_rng(200 + k)
        e[f"track{k}_q_init"] = q_init
        e[f"track{k}_samples"] = np.array([float(solver.default_samples)])
        e[f"track{k}_polish_steps"] = np.array([float(POLISH_STEPS)])
        e[f"track{k}_stream"] = str(call_stream(g))
        res = solver.solve(T[k], q_init=q_init, seed=200 + k)
        e[f"track{k}_q"], e[f"track{k}_ep"], e[f"track{k}_eo"] = res.q[0], res.position_error, res.orientation_error
        e[f"track{k}_shortcut"] = np.array([float(res.samples is None)])
    return e


def test_write_cpp_fixtures(tmp_path):
    """Fixtures for every robot, read back exactly; the weights file beside the shipped checkpoint exists."""
    out = Path(os.environ.get("MORPHIK_CPP_FIXTURES") or tmp_path)
    out.mkdir(parents=True, exist_ok=True)
    weights = weights_path_of(default_checkpoint_path())
    assert weights.exists(), f"{weights} missing: python -m morphik.learn.weights"
    net = load_checkpoint()
    torch.set_num_threads(1)
    for name in ROBOTS:
        e = robot_entries(name, net)
        e["weights"] = str(weights)
        write_fixture(out / f"{name}.txt", e)
        back = read_fixture(out / f"{name}.txt")
        assert set(back) == set(e)
        for k, v in e.items():
            if isinstance(v, str):
                assert back[k] == v
            else:
                np.testing.assert_array_equal(back[k], np.asarray(v, dtype=np.float64).reshape(back[k].shape))
        # the solves converge (the C++ test then checks it reproduces them exactly)
        assert all(e[f"solve{k}_ok"][0] == 1 for k in range(e["targets"].shape[0]))


@pytest.mark.parametrize("name", ["panda"])
def test_fixture_stream_is_what_solve_hands_cpp(name):
    """The stream a fixture records is the one `solve(seed=...)` hands the C++ Solver, which draws the model's
    noise from it (no noise crosses from Python)."""
    r = robots.get(name)
    solver = Solver(r.urdf, r.tip, base=r.base)
    T = solver.chain.fk(solver.chain.random_q(1, np.random.default_rng(0)))
    seen = {}
    real = solver._cpp.solve

    class Spy:
        def __getattr__(self, a):
            return getattr(solver._cpp_real, a)

        def solve(self, *args, **kw):
            seen.update(kw)
            return real(*args, **kw)

    solver._cpp_real, solver._cpp = solver._cpp, Spy()
    solver.solve(T, seed=7)
    g = np.random.default_rng(7)
    assert seen["stream"] == call_stream(g)
    assert seen["samples"] == solver.default_samples and "noise" not in seen and "seeds" not in seen
