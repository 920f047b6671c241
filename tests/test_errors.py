"""The error hierarchy: every morphik error is a MorphikError and the matching builtin, printed as one line."""
import pytest

import morphik
from morphik import errors, robots

BUILTIN = {
    "UnsupportedJoint": ValueError, "InvalidChain": ValueError, "InvalidTarget": ValueError,
    "UnknownFrame": KeyError, "UnknownRobot": KeyError, "URDFNotFound": FileNotFoundError,
    "InvalidURDF": ValueError, "RobotDataNotFound": FileNotFoundError, "CheckpointError": RuntimeError,
    "InvalidArgument": ValueError, "UnknownRobotOrFile": KeyError,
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
