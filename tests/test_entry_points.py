"""Every entry point a user starts from, `Solver(path)`, `Solver(pinocchio.Model)` and `morphik solve`, raises the
import layer's errors: mimic joints tied to the chain, a missing URDF, swapped limits, unknown frames,
unsupported joints and a DoF outside 6-9. These hold once `Solver.__init__` builds its model and chain with
`morphik.robot.importers.import_chain` and `morphik solve` hands the URDF path to `Solver`."""
import pinocchio as pin
import pytest
import torch

from morphik import InvalidChain, MorphikError, UnknownFrame, UnsupportedJoint
from morphik.robots import real as robots
from morphik.errors import URDFNotFound
from urdf_samples import FINE, LEADER_ON_CHAIN, ON_CHAIN, mimic_arm_urdf, serial_urdf


@pytest.fixture(scope="module")
def net():
    from morphik.learn.model import ModelConfig, MorphIK

    torch.manual_seed(0)
    return MorphIK(ModelConfig.tiny()).eval()


@pytest.fixture(scope="module")
def mimic_urdf(tmp_path_factory):
    path = tmp_path_factory.mktemp("entry") / "mimic_arm.urdf"
    path.write_text(mimic_arm_urdf())
    return str(path)


def solver(source, net, **kw):
    from morphik import Solver

    return Solver(source, checkpoint=net, **kw)


@pytest.mark.parametrize("case, culprit", [(ON_CHAIN, "'j2' \\(mimic of 'j1'\\)"),
                                           (LEADER_ON_CHAIN, "'probe_joint' mimics chain joint 'j9'")])
def test_solver_rejects_mimic_joints(mimic_urdf, net, case, culprit):
    """Solver(path) and Solver(mimic=True model) raise UnsupportedJoint; a path used to be solved as free joints."""
    for source in (mimic_urdf, pin.buildModelFromUrdf(mimic_urdf, mimic=True)):
        with pytest.raises(UnsupportedJoint, match=culprit):
            solver(source, net, **case)


def test_solver_accepts_mimic_joints_off_the_chain(mimic_urdf, net):
    """The 6-joint chain with every mimic joint off it works from the path and from a mimic=True model."""
    for source in (mimic_urdf, pin.buildModelFromUrdf(mimic_urdf, mimic=True)):
        assert solver(source, net, **FINE).chain.joint_names == [f"j{k}" for k in range(3, 9)]
    e = robots.get("panda")  # its finger mimic joint is off the arm
    assert solver(e.urdf, net, tip=e.tip, base=e.base).chain.n == 7


def test_solver_missing_urdf(tmp_path, net):
    """A missing path is URDFNotFound (a FileNotFoundError) naming it, not "not a valid URDF model"."""
    missing = str(tmp_path / "no_such_robot.urdf")
    with pytest.raises(URDFNotFound, match="no_such_robot.urdf.*does not exist") as exc:
        solver(missing, net, tip="tool0")
    assert isinstance(exc.value, FileNotFoundError)


@pytest.mark.parametrize("how", ["path", "model"])
def test_solver_import_errors(tmp_path, net, how):
    """Swapped limits, a prismatic chain joint, an unknown tip and a DoF outside 6-9: one morphik error each."""
    def src(text, name):
        p = tmp_path / f"{name}.urdf"
        p.write_text(text)
        return str(p) if how == "path" else pin.buildModelFromUrdf(str(p))

    cases = [
        (src(serial_urdf(7, limits={3: (1.0, -1.0)}), "swapped"), "tool", InvalidChain, "joint 'j4'.*lower limit"),
        (src(serial_urdf(7, joint_type="prismatic"), "prismatic"), "tool", UnsupportedJoint, "'j3' \\(prismatic"),
        (src(serial_urdf(7), "seven"), "tol", UnknownFrame, "tip frame 'tol'.*closest frame names: tool"),
        (src(serial_urdf(5), "five"), "tool", InvalidChain, "has 5 joints"),
        (src(serial_urdf(10), "ten"), "tool", InvalidChain, "has 10 joints"),
    ]
    for source, tip, err, match in cases:
        with pytest.raises(err, match=match) as exc:
            solver(source, net, tip=tip)
        assert isinstance(exc.value, MorphikError) and "\n" not in str(exc.value)
    assert solver(src(serial_urdf(7), "ok"), net, tip="tool").chain.n == 7


def _solve_argv(urdf, tip, base=None):
    return (["solve", "--urdf", urdf, "--tip", tip] + (["--base", base] if base else []) +
            ["--xyz", "0.1", "0.1", "0.8", "--quat", "0", "0", "0", "1", "--samples", "2", "--explore", "2",
             "--seed", "0"])


@pytest.mark.parametrize("case, culprit", [(ON_CHAIN, "'j2'"), (LEADER_ON_CHAIN, "'probe_joint'")])
def test_cli_solve_rejects_mimic_joints(mimic_urdf, capsys, case, culprit):
    """`morphik solve` on a chain tied to a mimic joint prints one UnsupportedJoint line and exits 2."""
    from morphik import cli

    assert cli.main(_solve_argv(mimic_urdf, case["tip"], case["base"])) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("morphik: error")]
    assert len(err) == 1 and "UnsupportedJoint" in err[0] and culprit in err[0]


def test_cli_solve_swapped_limits(tmp_path, capsys):
    """`morphik solve` on a URDF with lower > upper prints one InvalidChain line naming the joint and exits 2."""
    from morphik import cli

    path = tmp_path / "swapped.urdf"
    path.write_text(serial_urdf(7, limits={3: (1.0, -1.0)}))
    assert cli.main(_solve_argv(str(path), "tool")) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("morphik: error")]
    assert len(err) == 1 and "InvalidChain" in err[0] and "'j4'" in err[0]


def test_solver_rejects_a_bad_bottom_row(net):
    """Solver.solve and Solver.sample validate targets with morphik.robot.poses.as_poses: a bottom row [0 0 0 2]
    (once solved and reported converged 0.33 m off) is InvalidTarget."""
    from morphik import InvalidTarget

    e = robots.get("panda")
    s = solver(e.urdf, net, tip=e.tip, base=e.base)
    T = s.chain.fk(s.chain.mid)
    T[0, 3, 3] = 2.0
    with pytest.raises(InvalidTarget, match="bottom row"):
        s.solve(T, samples=2)
    with pytest.raises(InvalidTarget, match="bottom row"):
        s.sample(T, n=2)
