"""Typed errors of the file readers and writers.

Every defect of an input file raises :class:`FormatError` or a subclass, with a message that
names the file and the defect and, where there is one, the fix.
"""

from __future__ import annotations

from os import PathLike

from scatterkit.errors import ScatterkitError, ScatterkitWarning

__all__ = [
    "CorruptFileError",
    "FormatError",
    "FormatWarning",
    "MissingDependencyError",
    "MissingUnitError",
    "SizeLimitError",
    "UnknownFormatError",
    "UnsafeFileError",
    "UnsupportedDataError",
]


class FormatError(ScatterkitError, ValueError):
    """A file cannot be read or written as a height map.

    Parameters
    ----------
    path : path-like or None
        The file concerned.
    message : str
        What is wrong and, where possible, how to fix it.
    """

    def __init__(self, path: str | PathLike[str] | None, message: str) -> None:
        self.path = None if path is None else str(path)
        self.defect = message
        super().__init__(f"{self.path}: {message}" if self.path else message)


class UnknownFormatError(FormatError):
    """Neither the suffix nor the leading bytes identify a supported format."""


class CorruptFileError(FormatError):
    """The file is truncated, or its header or structure is inconsistent."""


class UnsupportedDataError(FormatError):
    """The file is valid but holds data that is not a height map (complex, RGB, ...)."""


class MissingUnitError(FormatError):
    """The file does not state a unit (height or pitch) that the user must then give."""


class SizeLimitError(FormatError):
    """The file claims more data than it holds or than the allocation limit allows."""


class UnsafeFileError(FormatError):
    """The file uses a construct that is refused for safety (XML DTD, entities, ...)."""


class MissingDependencyError(FormatError):
    """The format needs an optional dependency that is not installed."""


class FormatWarning(ScatterkitWarning):
    """A file is readable but not quite as its specification says (e.g. checksum mismatch)."""
