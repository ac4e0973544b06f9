"""The project's exception types.

Every error raised on purpose by robustik derives from :class:`RobustikError`, so a caller can catch
the whole family with one clause. Errors about bad values also derive from :class:`ValueError`, so code
written against plain Python conventions keeps working.
"""

from __future__ import annotations

__all__ = [
    "InvalidInput",
    "InvalidParameter",
    "MJCFError",
    "ModelError",
    "RobustikError",
    "SolverError",
    "URDFError",
    "UnknownLinkError",
]


class RobustikError(Exception):
    """Base class of every error raised by robustik."""


class InvalidInput(RobustikError, ValueError):
    """A run-time input is unusable: NaN or inf, a wrong shape, a matrix that is not a rotation."""


class InvalidParameter(RobustikError, ValueError):
    """A configuration value is out of its domain (a negative damping, lower > upper, ...)."""


class ModelError(RobustikError, ValueError):
    """A robot model cannot be built from what was given."""


class UnknownLinkError(ModelError):
    """A link name that the model does not contain; the message lists the links it does contain."""


class URDFError(ModelError):
    """A URDF document that cannot be turned into a serial chain.

    Attributes:
        source: The file path, or ``"<string>"`` for XML given as text.
        reason: What is wrong, in words a user can act on.
    """

    def __init__(self, source: str, reason: str) -> None:
        self.source = source
        self.reason = reason
        super().__init__(f"{source}: {reason}")


class MJCFError(ModelError):
    """An MJCF (MuJoCo XML) document that cannot be turned into a serial chain.

    Attributes:
        source: The file path, or ``"<string>"`` for XML given as text.
        reason: What is wrong, in words a user can act on (MuJoCo's own message where it refused).
    """

    def __init__(self, source: str, reason: str) -> None:
        self.source = source
        self.reason = reason
        super().__init__(f"{source}: {reason}")


class SolverError(RobustikError, ArithmeticError):
    """The linear solve failed although its inputs were valid (should not happen with damping > 0)."""
