"""The `morphik` command: `solve` prints solutions; bad input is one line on stderr, exit status 2."""
import json

import numpy as np
import pytest

from morphik import cli, robots


@pytest.fixture(scope="module")
def panda_target():
    e = robots.get("panda")
    c = e.chain()
    T = c.fk(c.random_q(1, np.random.default_rng(1)))[0]
    x, y, z, w = _quat(T[:3, :3])
    return e, list(T[:3, 3]), [x, y, z, w]


def _quat(R):
    import pinocchio as pin

    q = pin.Quaternion(R)
    return q.x, q.y, q.z, q.w


def _args(e, xyz, quat, *extra):
    return ["solve", "--urdf", e.urdf, "--tip", e.tip, "--base", e.base, "--xyz", *map(str, xyz),
            "--quat", *map(str, quat), "--samples", "16", "--explore", "32", "--seed", "0", *extra]


def test_solve_prints_solutions(panda_target, capsys):
    """`morphik solve` on the Panda URDF prints a converged best solution with its 7 joint angles."""
    e, xyz, quat = panda_target
    rc = cli.main(_args(e, xyz, quat))
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "7-DoF chain panda_link0 -> panda_hand_tcp" in out
    assert ": converged" in out
    line = next(ln for ln in out.splitlines() if "joint angles" in ln)
    assert line.count(",") == 6


def test_solve_json_solutions_reach_the_target(panda_target, capsys):
    """`--json` solutions reach the target under the chain's FK."""
    e, xyz, quat = panda_target
    assert cli.main(_args(e, xyz, quat, "--json")) == 0
    d = json.loads(capsys.readouterr().out)
    T = cli.pose_from_xyz_quat(xyz, quat)
    assert d["solutions"][0]["converged"]
    for s in d["solutions"]:
        ep, eo = e.chain().pose_error(np.array(s["joint_angles"]), T)
        assert ep[0] < 1e-3 and eo[0] < np.radians(1)


def test_solve_errors_are_one_line(panda_target, capsys):
    """An unknown tip, a missing URDF and a zero quaternion each print one error line and exit 2."""
    e, xyz, quat = panda_target
    for argv in (_args(e, xyz, quat)[:4] + ["no_such_frame"] + _args(e, xyz, quat)[5:],
                 ["solve", "--urdf", "/no/such.urdf", "--tip", "x", "--xyz", "0", "0", "0", "--quat", "0", "0", "0", "1"],
                 _args(e, xyz, [0, 0, 0, 0])):
        assert cli.main(argv) == 2
        err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("morphik: error")]
        assert len(err) == 1
