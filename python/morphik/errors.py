"""The exception hierarchy: every error morphik raises on purpose derives from `MorphikError`.

Each subclass also derives from the builtin a caller would catch without knowing morphik, and every message
is one line that names the culprit (a joint, a frame, a path, the offending targets) and what would be valid::

    MorphikError
    ├── UnsupportedJoint   (ValueError)         a chain joint that is not revolute/continuous, or is a mimic joint
    ├── InvalidChain       (ValueError)         no joints, a DoF outside 6-9, base not above the tip, bad limits
    ├── InvalidTarget      (ValueError)         a target that is not a finite rigid transform
    ├── InvalidArgument    (ValueError)         any other bad argument value: a count, a mode, a shape (names it)
    ├── UnknownFrame       (KeyError)           a tip or base frame the model lacks (lists close names)
    ├── UnknownRobot       (KeyError)           a name the real-robot catalogue lacks (lists close names)
    ├── UnknownRobotOrFile (KeyError)           a ROBOT argument that is neither a URDF file nor a catalogue name
    ├── URDFNotFound       (FileNotFoundError)  a URDF path that does not exist
    ├── InvalidURDF        (ValueError)         a URDF file that Pinocchio cannot read
    ├── RobotDataNotFound  (FileNotFoundError)  example-robot-data's robot folder is missing
    ├── CheckpointError    (RuntimeError)       a checkpoint that is missing, unreadable or of another version
    ├── UsageError         (ValueError)         a bad command-line argument (`prog`: the command it was given to)
    ├── ViewerNotInstalled (ImportError)        the `viewer` extra (viser) is missing
    └── BrowserNotFound    (FileNotFoundError)  no headless Chromium (or no playwright) for a screenshot

The C++ library throws the same names (`morphik::Error` and its subclasses, cpp/include/morphik/errors.hpp);
the bindings raise these classes with the C++ fields set as attributes (`UnsupportedJoint.joint`, `.kind`;
`UnknownFrame.frame`, `.role`; `CheckpointError.path`).

`morphik`'s command line prints a `MorphikError` as one line and exits with status 2.
"""

from __future__ import annotations

__all__ = [
    "MorphikError",
    "UnsupportedJoint",
    "InvalidChain",
    "InvalidTarget",
    "InvalidArgument",
    "UnknownFrame",
    "UnknownRobot",
    "UnknownRobotOrFile",
    "URDFNotFound",
    "InvalidURDF",
    "RobotDataNotFound",
    "CheckpointError",
    "UsageError",
    "ViewerNotInstalled",
    "BrowserNotFound",
]


class MorphikError(Exception):
    """Root of morphik's errors."""


class _KeyErrorMessage:
    """`KeyError.__str__` quotes its argument; morphik's key errors print their message as written."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class UnsupportedJoint(MorphikError, ValueError):
    """A joint on the base->tip chain that is not revolute or continuous (prismatic, planar, helical, ...), or a
    mimic joint on the chain or mimicking a chain joint (its angle is not free)."""


class InvalidChain(MorphikError, ValueError):
    """A chain morphik cannot work with: no joints, too many or too few for the model, a base that is not an
    ancestor of the tip, a zero axis, NaN/inf geometry, or a joint whose lower limit exceeds its upper one."""


class InvalidTarget(MorphikError, ValueError):
    """A target pose that is not a finite rigid transform (shape, NaN/inf, rotation block, bottom row), or an
    empty batch of them."""


class InvalidArgument(MorphikError, ValueError):
    """A bad argument value that no more specific error covers: a count below its minimum, an unknown mode, an
    array of the wrong shape or with NaN (`morphik::InvalidArgument` in C++, e.g. a q_init of the wrong size). `argument` names the parameter when the raiser knows it."""

    def __init__(self, message: str, argument: str | None = None):
        super().__init__(message)
        self.argument = argument


class UnknownFrame(_KeyErrorMessage, MorphikError, KeyError):
    """A tip or base frame name that the model does not have."""


class UnknownRobot(_KeyErrorMessage, MorphikError, KeyError):
    """A robot name that the real-robot catalogue (`morphik.robots.real`) does not have."""


class UnknownRobotOrFile(UnknownRobot):
    """A command-line ROBOT that is neither an existing URDF file nor a catalogue name (lists the catalogue)."""


class URDFNotFound(MorphikError, FileNotFoundError):
    """A URDF path that does not exist (or is not a file)."""


class InvalidURDF(MorphikError, ValueError):
    """A URDF file that exists but that Pinocchio cannot parse."""


class RobotDataNotFound(MorphikError, FileNotFoundError):
    """example-robot-data's robot folder could not be located."""


class CheckpointError(MorphikError, RuntimeError):
    """A checkpoint file that is missing, unreadable or of an incompatible version."""


class UsageError(MorphikError, ValueError):
    """A bad command-line argument, reported as argparse does (`prog: error: message`) on one line, exit 2."""

    def __init__(self, message: str, prog: str = "morphik"):
        super().__init__(message)
        self.prog = prog


class ViewerNotInstalled(MorphikError, ImportError):
    """The `viewer` extra (viser) is missing."""


class BrowserNotFound(MorphikError, FileNotFoundError):
    """No headless browser (or no playwright) for --screenshot."""
