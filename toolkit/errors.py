"""Exception and warning families shared by the whole package.

Every error that scatterkit raises on purpose derives from :class:`ScatterkitError`, so a caller
(and the command line) can tell a defect in the input apart from a bug. Value errors also derive
from :class:`ValueError`, so generic code that catches ``ValueError`` keeps working.
"""

from __future__ import annotations

__all__ = [
    "SamplingWarning",
    "ScatterkitDeprecationWarning",
    "ScatterkitError",
    "ScatterkitValueError",
    "ScatterkitWarning",
]


class ScatterkitError(Exception):
    """Base class of every error raised deliberately by scatterkit."""


class ScatterkitValueError(ScatterkitError, ValueError):
    """An argument has a value outside what the physics or the numerics accept.

    The message names the argument, the value received and the range expected.
    """


class ScatterkitWarning(UserWarning):
    """Base class of scatterkit's warnings (results that are valid but need care)."""


class SamplingWarning(ScatterkitWarning):
    """The sampling of a surface or of the directions limits what a result can resolve."""


class ScatterkitDeprecationWarning(DeprecationWarning):
    """A name or argument that will be removed; the message names the replacement."""
