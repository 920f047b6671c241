"""The `morphik` command: `solve` prints solutions; bad input is one line on stderr, exit status 2."""
import json

import numpy as np
import pytest

from morphik import cli
from morphik.robots import real as robots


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


REPO = __import__("pathlib").Path(__file__).resolve().parent.parent


def _script_commands() -> dict:
    """scripts/<name>.py -> the `morphik` subcommand that runs the same package module (None: none does)."""
    import re

    from morphik.commands import COMMANDS

    by_module = {module: name for name, (module, _) in COMMANDS.items()}
    out = {}
    for path in sorted((REPO / "scripts").glob("*.py")):
        m = re.search(r"^from (morphik[\w.]*) import main$", path.read_text(), re.M)
        out[path.stem] = by_module.get(m.group(1)) if m else None
    return out


SCRIPTS = _script_commands()


DEV_TOOLS = {"mutate", "speed_order", "single_target", "batch_ratio", "lazy_steps", "active_set_ab"}
"""Scripts that are tools of the checkout, not package features (scripts/mutate.py edits a copy of the source
tree; scripts/speed_order.py, single_target.py, batch_ratio.py, lazy_steps.py and active_set_ab.py time or count
the acceptance check's own calls): exempt from being thin, still barred from sys.path."""


def test_every_script_is_a_thin_entry_point():
    """Every script in scripts/ only calls the `main` of a package module that is also a `morphik` subcommand
    (the checkout's own tools in DEV_TOOLS aside), and never edits sys.path (that shadows the installed package:
    ImportError `_core`)."""
    assert {"train", "evaluate", "compare", "bench_core", "bench", "finetune", "dataset_table"} <= set(SCRIPTS)
    for name, command in SCRIPTS.items():
        text = (REPO / "scripts" / f"{name}.py").read_text()
        assert "sys.path" not in text, name
        if name in DEV_TOOLS:
            continue
        assert command is not None, f"scripts/{name}.py runs no morphik subcommand's module"
        assert "\ndef " not in text and "\nclass " not in text, name


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_script_help_runs_outside_the_checkout(script, tmp_path):
    """`python scripts/X.py --help` exits 0 with its usage, run from another folder (the package is installed)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, str(REPO / "scripts" / f"{script}.py"), "--help"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: ") and out.stderr == ""


@pytest.mark.parametrize("command", sorted(c for c in SCRIPTS.values() if c))
def test_subcommand_help_is_package_code(command, capsys, monkeypatch, tmp_path):
    """`morphik X --help` exits 0 with the subcommand's own usage, from package code (no scripts/ folder needed)."""
    monkeypatch.chdir(tmp_path)
    assert cli.main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: morphik {command}")


@pytest.mark.parametrize("argv, message", [
    (["train", "--steps", "0"], "morphik train: error: argument --steps: expected an integer >= 1, got 0"),
    (["evaluate", "--tables", "3,9"], "morphik evaluate: error: --tables: unknown ['9']"),
    (["bench", "--no-such-flag"], "morphik bench: error: unrecognized arguments: --no-such-flag"),
    (["solve", "--urdf", "x.urdf", "--tip", "t", "--xyz", "0", "0", "0", "--quat", "0", "0", "0", "1",
      "--samples", "0"], "morphik solve: error: argument --samples: expected an integer >= 1, got 0"),
    (["solve", "--urdf", "x.urdf"], "morphik solve: error: the following arguments are required: --xyz, --quat"),
    (["no-such-command"], "morphik: error: argument command: invalid choice: 'no-such-command'"),
])
def test_bad_arguments_are_one_line_exit_2(argv, message, capsys):
    """Bad arguments print one argparse-style line on stderr (no usage block, no traceback) and return 2."""
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines()[0].startswith(message) and len(captured.err.splitlines()) == 1
    assert captured.out == ""


def test_console_script_bad_samples_no_traceback(tmp_path):
    """The installed `morphik` command: `solve --samples 0` exits 2 with one line and no traceback."""
    import shutil
    import subprocess

    exe = shutil.which("morphik")
    if exe is None:
        pytest.skip("the morphik console script is not on PATH")
    out = subprocess.run([exe, "solve", "--urdf", "x.urdf", "--tip", "t", "--xyz", "0", "0", "0", "--quat", "0", "0",
                          "0", "1", "--samples", "0"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "Traceback" not in out.stderr


def test_bench_core_subcommand_runs(tmp_path, capsys):
    """`morphik bench` measures the C++ core from package code and writes its table where --out says."""
    out = tmp_path / "bench.md"
    assert cli.main(["bench", "--batches", "1", "--min-time", "0.01", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("# C++ core speed, panda (7-DoF)") and text.count("\n| 1 |") == 1


def test_demo_solves_and_is_judged_by_pinocchio(tmp_path, capsys):
    """`morphik demo` on one arm: every target solved within 1 mm / 1 deg by Pinocchio's own FK, and the PNG."""
    out = tmp_path / "demo.png"
    assert cli.main(["demo", "--robots", "ur5", "--targets", "8", "--single", "1", "--distinct-targets", "1",
                     "--out", str(out), "--threads", "1"]) == 0
    row = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("ur5 "))
    assert row.split()[2] == "100.0%" and out.stat().st_size > 0
