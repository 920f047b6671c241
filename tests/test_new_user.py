"""What a new user meets first: the README's commands, the import, the counts, the accuracy of every solution,
unreachable batches and the messages of bad input (issue 16). Kinematic facts are judged by Pinocchio."""
import os
import re
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import morphik
from morphik import cli
from morphik.robots import real as robots
from morphik.errors import UnknownRobotOrFile
from morphik.solve.seeds import ConfigurationSeeds

ROOT = Path(__file__).resolve().parents[1]


def test_readme_test_command_is_one_line_under_its_heading_and_ci_runs_it_exactly():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Test", 1)[1]
    command = re.search(r"```bash\n(.*?)\n```", section, re.S).group(1)
    assert "\n" not in command and command.endswith("pytest"), command
    assert section.lstrip().split("\n", 1)[0].startswith("(one command)")
    ci = (ROOT / ".ci" / "run").read_text()
    assert command in ci.splitlines() or any(line.strip().endswith(command) for line in ci.splitlines()), ci


def test_unknown_robot_is_reported_without_the_viewer_extras(monkeypatch, capsys):
    """`morphik view not_a_robot` lists the catalogue whether or not viser is installed (here: hidden)."""
    monkeypatch.setitem(sys.modules, "viser", None)  # `import viser` raises ImportError
    assert cli.main(["view", "not_a_robot"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "catalogue:" in err and "UnknownRobotOrFile" in err


def test_solve_takes_catalogue_names_like_view(capsys):
    assert cli.main(["solve", "panda", "--xyz", "0.4", "0.1", "0.4", "--quat", "1", "0", "0", "0", "--seed", "0",
                     "--json"]) == 0
    with pytest.raises(UnknownRobotOrFile, match="closest: panda"):
        robots.resolve("pandaa")
    assert cli.main(["solve", "--urdf", "pandaa", "--xyz", "0", "0", "0", "--quat", "0", "0", "0", "1"]) == 2
    assert "catalogue:" in capsys.readouterr().err


def test_the_tests_cache_lives_in_a_temporary_folder():
    """conftest points MORPHIK_CACHE_DIR at a temporary folder: what the tests write (here a composite URDF)
    lands there, not in the user's cache."""
    cache = Path(os.environ["MORPHIK_CACHE_DIR"]).resolve()
    assert str(cache).startswith(str(Path(tempfile.gettempdir()).resolve()))
    assert Path(robots.get("panda_wrist2").urdf).resolve().is_relative_to(cache)


def test_import_and_a_uniform_solve_load_no_torch():
    code = ("import sys, numpy as np, morphik\n"
            "from morphik import robots\n"
            "e = robots.get('panda')\n"
            "s = morphik.Solver(e.pinocchio_model(), tip=e.tip, base=e.base, seeds='uniform')\n"
            "T = s.chain.fk(s.chain.random_q(4, np.random.default_rng(0)))\n"
            "assert s.solve(T, seed=0).converged.all()\n"
            "print('torch' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_public_face_is_small():
    assert len(morphik.__all__) <= 15 and all(hasattr(morphik, n) for n in morphik.__all__)
    assert morphik.__version__ != "0+unknown"
    assert morphik.Polisher is __import__("morphik.solve.polish", fromlist=["Polisher"]).Polisher  # moved, still reachable


def _ur5():
    e = robots.get("ur5")
    return morphik.Solver(e.pinocchio_model(), tip=e.tip, base=e.base, options=morphik.SolverOptions(seed=0))


def test_distinct_counts_arm_shapes_and_turns_on_request():
    solver = _ur5()
    q = solver.chain.random_q(1, np.random.default_rng(3))
    T = solver.chain.fk(q)[0]
    ss = solver.sample(T, n=128, turns=True, seed=1)
    shapes, joint_space = ss.distinct(), ss.distinct(turns=True)
    assert 0 < len(shapes) <= len(joint_space)
    a = ss.joint_angles[shapes]
    d = np.abs(a[:, None] - a[None])
    d = np.minimum(np.mod(d, 2 * np.pi), 2 * np.pi - np.mod(d, 2 * np.pi)).max(-1)
    assert (d[~np.eye(len(a), dtype=bool)] >= 0.25).all()  # shapes differ modulo whole turns
    # a whole turn apart in one joint: the same arm shape, two joint-space solutions
    base = ss.joint_angles[shapes[0]]
    k = int(np.argmax(solver.chain.upper - solver.chain.lower))
    other = base.copy()
    other[k] += 2 * np.pi if base[k] + 2 * np.pi <= solver.chain.upper[k] else -2 * np.pi
    pair = morphik.SampleSet(solver.canonical.to_canonical_q(np.stack([base, other])), np.zeros(2), np.zeros(2),
                             np.ones(2, bool), solver.to_user, solver._continuous)
    assert len(pair.distinct()) == 1 and len(pair.distinct(turns=True)) == 2


def test_default_sample_keeps_each_joint_where_it_polished_without_whole_turns():
    """Without `turns=True` no joint is moved by a whole turn: every sample lies where its seed's branch put it."""
    solver = _ur5()
    T = solver.chain.fk(solver.chain.random_q(1, np.random.default_rng(4)))[0]
    plain = solver.sample(T, n=64, seed=2)
    spread = solver.sample(T, n=64, seed=2, turns=True)
    assert np.any(np.abs(spread.joint_angles - plain.joint_angles) > np.pi)  # whole turns moved some joints
    np.testing.assert_allclose(np.mod(spread.joint_angles - plain.joint_angles + np.pi, 2 * np.pi) - np.pi, 0,
                               atol=1e-9)


def test_cli_alternatives_hold_no_copy_of_the_best(capsys):
    import json

    assert cli.main(["solve", "panda", "--xyz", "0.45", "0.0", "0.35", "--quat", "1", "0", "0", "0", "--seed", "3",
                     "--json", "--max-solutions", "20"]) == 0
    sols = json.loads(capsys.readouterr().out)["solutions"]
    best = np.array(sols[0]["joint_angles"])
    for s in sols[1:]:
        d = np.abs(np.array(s["joint_angles"]) - best)
        d = np.minimum(np.mod(d, 2 * np.pi), 2 * np.pi - np.mod(d, 2 * np.pi))
        assert d.max() >= 0.25


def _pinocchio_errors(solver, q, T):
    m, d = solver.pin_model, solver.pin_model.createData()
    tip, base = m.getFrameId(solver.tip), m.getFrameId(solver.base)
    ep, eo = np.empty(len(q)), np.empty(len(q))
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(m, d, qk)
        X = d.oMf[base].actInv(d.oMf[tip])
        ep[k] = np.linalg.norm(X.translation - T[k][:3, 3])
        eo[k] = np.linalg.norm(pin.log3(X.rotation.T @ T[k][:3, :3]))
    return ep, eo


@pytest.mark.parametrize("name", ["tiago_arm", "baxter_left_arm"])
def test_returned_solutions_are_exact_not_just_inside_the_tolerance(name):
    """300 reachable targets: the error distribution, by Pinocchio, not only its median. Arms with limits and
    near-singular targets, where a clamped or damped polish used to stop at the tolerance (1.4-4.8%)."""
    e = robots.get(name)
    solver = morphik.Solver(e.pinocchio_model(), tip=e.tip, base=e.base)
    T = solver.chain.fk(solver.chain.random_q(300, np.random.default_rng(11)))
    r = solver.solve(T, seed=5)
    ep, eo = _pinocchio_errors(solver, r.q, T)
    assert np.mean((ep < 1e-9) & (eo < 1e-9)) >= 0.99
    o = solver.options
    assert np.all(ep[r.converged] < o.position_tolerance) and np.all(eo[r.converged] < o.orientation_tolerance)
    np.testing.assert_allclose(ep, r.position_error, atol=1e-9)
    np.testing.assert_allclose(eo, r.orientation_error, atol=1e-9)
    assert solver.chain.within_limits(r.joint_angles, 0.0).all()


def test_restarts_go_to_the_target_nearest_to_spec_first():
    """Restarts per batch come in chunks, nearest to spec first: a reachable target whose seeds all failed still
    gets solved among unreachable ones, and the unreachable ones stop after the first fruitless chunk."""
    e = robots.get("panda")
    model = e.pinocchio_model()
    probe = morphik.Solver(model, tip=e.tip, base=e.base, seeds="uniform")
    rng = np.random.default_rng(2)
    q = probe.chain.random_q(2, rng)
    T = probe.chain.fk(q[:1])
    far = np.repeat(T, 6, axis=0)
    far[:, :3, 3] = [[3.0, 0, 0], [0, 3.0, 0], [0, 0, 3.0], [-3.0, 0, 0], [0, -3.0, 0], [2.0, 2.0, 2.0]]
    bad_seed = probe.canonical.to_canonical_q(q[1:])  # another configuration: one DLS step cannot reach T from it
    opts = morphik.SolverOptions(refine_steps=0, restarts=8, restart_targets=1, restart_share=0.0, restart_yield=1.0)
    solver = morphik.Solver(model, tip=e.tip, base=e.base, seeds=ConfigurationSeeds(bad_seed), options=opts)
    targets = np.concatenate([far[:3], T, far[3:]])
    r = solver.solve(targets, samples=2, polish_steps=1, seed=0)
    assert r.converged.tolist() == [False, False, False, True, False, False, False]
    # which targets got restarts: their candidates differ from a solve without restarts
    none = morphik.Solver(model, tip=e.tip, base=e.base, seeds=ConfigurationSeeds(bad_seed),
                          options=morphik.SolverOptions(refine_steps=0, restarts=0))
    r0 = none.solve(targets, samples=2, polish_steps=1, seed=0)
    restarted = np.any(r.samples.q != r0.samples.q, axis=(1, 2))
    assert restarted[3] and restarted.sum() == 2  # the reachable one, then one chunk of unreachable ones: no more
    again = solver.solve(targets, samples=2, polish_steps=1, seed=0)
    np.testing.assert_array_equal(r.q, again.q)  # a count, not a time: the same seed, the same result


@pytest.mark.parametrize("closest", [False, True])
def test_a_best_effort_far_from_spec_takes_at_most_five_final_steps(closest):
    """A target no candidate reached, far from spec (beyond reach), gets at most 5 of the final polish's steps
    (which bounds what a batch of unreachable targets costs: `results/precision.md`), whatever `final_steps`
    says; a reachable one still ends at machine precision. Both selections (the most accurate, and the one
    nearest `closest_to`) follow the rule."""
    e = robots.get("panda")
    model = e.pinocchio_model()
    probe = morphik.Solver(model, tip=e.tip, base=e.base, seeds="uniform")
    rng = np.random.default_rng(3)
    q = probe.chain.random_q(2, rng)
    T = probe.chain.fk(q)
    far = T.copy()
    far[:, :3, 3] = [[2.5, 0.0, 0.4], [0.0, -2.5, 0.8]]
    near = T.copy()
    near[:, :3, 3] += 0.004  # 4 mm off a reachable pose, from the configuration that reached it
    seeds = ConfigurationSeeds(probe.canonical.to_canonical_q(q))

    def solve(final_steps, X):
        o = morphik.SolverOptions(refine_steps=0, restarts=0, final_steps=final_steps, lazy_polish=False)
        s = morphik.Solver(model, tip=e.tip, base=e.base, seeds=seeds, options=o)
        ref = dict(closest_to=probe.chain.to_pinocchio_q(q)) if closest else {}
        return s.solve(X, samples=1, polish_steps=1, seed=0, **ref)

    f5, f20, f40 = solve(5, far), solve(20, far), solve(40, far)
    assert not f20.converged.any()
    np.testing.assert_array_equal(f20.q, f5.q)  # the same 5 steps, whatever final_steps says
    np.testing.assert_array_equal(f40.q, f5.q)
    n20 = solve(20, near)
    assert n20.converged.all() and n20.position_error.max() < 1e-9


def test_chain_messages_say_what_is_wrong():
    model = robots.get("panda").pinocchio_model()
    with pytest.raises(morphik.InvalidChain, match="same frame") as e:
        morphik.Solver(model, tip="panda_link0", base="panda_link0", seeds="uniform")
    assert not str(e.value).rstrip().endswith(":")
    with pytest.raises(morphik.InvalidChain, match="below tip frame.*swap") as e:
        morphik.Solver(model, tip="panda_link0", base="panda_hand_tcp", seeds="uniform")
    assert not str(e.value).rstrip().endswith(":")


def test_a_skewed_rotation_reports_its_orthogonality_error():
    from morphik.robot.poses import as_poses

    T = np.eye(4)
    T[0, 1] = 0.3  # det 1, not orthonormal
    with pytest.raises(morphik.InvalidTarget, match=r"\|R R\^T - I\| = 0\.3"):
        as_poses(T)
    with pytest.raises(morphik.InvalidTarget, match="det R = -1"):
        as_poses(np.diag([-1.0, 1.0, 1.0, 1.0]))


def test_solve_names_the_default_base_as_pinocchio_does(capsys):
    e = robots.get("panda")
    assert cli.main(["solve", e.urdf, "--tip", e.tip, "--xyz", "0.4", "0.1", "0.4", "--quat", "1", "0", "0", "0",
                     "--seed", "0"]) in (0, 1)
    assert capsys.readouterr().out.startswith("7-DoF chain universe -> panda_hand_tcp")


def test_a_port_left_in_time_wait_is_free():
    """A port whose last connection is in TIME-WAIT (the server closed first) is free for a new server."""
    from morphik.viewer.app import free_port

    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    port = srv.getsockname()[1]
    cl = socket.create_connection(("127.0.0.1", port))
    conn, _ = srv.accept()
    conn.close()  # the server side closes first: its end of the connection enters TIME-WAIT
    cl.close()
    srv.close()
    assert free_port("127.0.0.1", port) == port
