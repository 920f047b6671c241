"""The error hierarchy: every morphik error is a MorphikError and the matching builtin, printed as one line."""
import pytest

import morphik
from morphik import errors
from morphik.robots import real as robots

BUILTIN = {
    "UnsupportedJoint": ValueError, "InvalidChain": ValueError, "InvalidTarget": ValueError,
    "UnknownFrame": KeyError, "UnknownRobot": KeyError, "URDFNotFound": FileNotFoundError,
    "InvalidURDF": ValueError, "RobotDataNotFound": FileNotFoundError, "CheckpointError": RuntimeError,
    "InvalidArgument": ValueError, "UnknownRobotOrFile": KeyError, "UsageError": ValueError,
    "ViewerNotInstalled": ImportError, "BrowserNotFound": FileNotFoundError,
}


def test_hierarchy_is_documented_and_complete():
    """errors.__all__ lists MorphikError and one subclass per builtin above, each documented in the module."""
    assert set(errors.__all__) == {"MorphikError", *BUILTIN}
    for name, builtin in BUILTIN.items():
        cls = getattr(errors, name)
        assert issubclass(cls, errors.MorphikError) and issubclass(cls, builtin), name
        assert cls.__doc__ and name in errors.__doc__, name


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_message_prints_as_written(name):
    """str() gives the message itself (KeyError would quote it)."""
    e = getattr(errors, name)("tip frame 'x' does not exist; closest frame names: y")
    assert str(e) == "tip frame 'x' does not exist; closest frame names: y"


def test_one_class_per_error():
    """The package, robots and errors name the same classes (no second definition drifts)."""
    assert robots.UnknownRobot is errors.UnknownRobot and robots.RobotDataNotFound is errors.RobotDataNotFound
    for name in ("MorphikError", "UnsupportedJoint", "UnknownFrame", "InvalidChain", "InvalidTarget", "CheckpointError"):
        assert getattr(morphik, name) is getattr(errors, name)


def test_cpp_errors_arrive_as_these_classes_with_their_fields():
    """morphik::Error subclasses thrown in C++ reach Python as morphik.errors' classes, with the C++ fields."""
    import numpy as np

    from morphik import _core

    e = robots.get("panda")
    solver = morphik.Solver(e.urdf, e.tip, base=e.base)
    with pytest.raises(errors.InvalidTarget, match=r"targets \[0\] contain NaN or inf"):
        solver._cpp.solve(np.full((1, 4, 4), np.nan), seeds=np.zeros((1, 2, 7)))
    with pytest.raises(errors.InvalidArgument, match="q_init"):
        solver.solve(np.eye(4), q_init=np.zeros(solver.pin_model.nq + 1))
    c = solver.chain
    args = (c.w, c.p, c.lower, c.upper, c.M, 9, np.arange(7), np.zeros(7, bool), np.zeros(9), ["j"] * 7, "x", "", "t")
    with pytest.raises(errors.CheckpointError) as info:
        _core.Solver(*args, weights="/no/such/weights.safetensors")
    assert info.value.path == "/no/such/weights.safetensors"
    lo = c.lower.copy()
    lo[2] = c.upper[2] + 1
    with pytest.raises(errors.InvalidChain, match="lower limit above upper limit"):
        _core.Solver(c.w, c.p, lo, c.upper, *args[4:], seeds="uniform")


def test_no_bare_value_error_is_raised():
    """Bad input raises a named error of `morphik.errors` (which may derive from ValueError), never a bare one."""
    import re
    from pathlib import Path

    root = Path(errors.__file__).parent
    bare = [f"{p.relative_to(root)}:{i + 1}" for p in root.rglob("*.py")
            for i, line in enumerate(p.read_text().splitlines()) if re.match(r"^\s*raise ValueError\b", line)]
    assert bare == []


def test_every_exception_class_lives_in_errors_py():
    """No module but `morphik.errors` defines an exception class (read from the source: any class whose bases
    name an Error, an Exception or a morphik error)."""
    import ast
    from pathlib import Path

    package = Path(errors.__file__).resolve().parent
    names = {n for n in dir(errors) if isinstance(getattr(errors, n), type)}
    found = []
    for path in sorted(package.rglob("*.py")):
        if path.name == "errors.py" and path.parent == package:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                bases = {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in node.bases}
                if any(b.endswith(("Error", "Exception")) or b in names for b in bases):
                    found.append(f"{path.relative_to(package)}: {node.name}")
    assert not found, found
