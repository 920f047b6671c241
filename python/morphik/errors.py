"""The exception hierarchy: every error morphik raises on purpose derives from `MorphikError`."""

__all__ = [
    "MorphikError",
    "UnsupportedJoint",
    "UnknownFrame",
    "InvalidChain",
    "InvalidTarget",
    "CheckpointError",
]


class MorphikError(Exception):
    """Root of morphik's errors."""


class UnsupportedJoint(MorphikError):
    """A joint inside the base->tip chain that is not revolute or continuous (prismatic, planar, mimic, ...)."""


class UnknownFrame(MorphikError, KeyError):
    """A tip or base frame name that the model does not have."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class InvalidChain(MorphikError, ValueError):
    """A chain morphik cannot work with: no joints, too many or too few, base not an ancestor of the tip."""


class InvalidTarget(MorphikError, ValueError):
    """A target pose that is not a finite rigid transform."""


class CheckpointError(MorphikError):
    """A checkpoint file that is missing, unreadable or of an incompatible version."""
