"""Length units: names, factors to metres, and parsing of lengths with units.

scatterkit works in SI inside (metres, radians); units are converted only at the edges (files,
command line). This module is the one place that knows unit names.
"""

from __future__ import annotations

import math
import re

from .errors import ScatterkitValueError

__all__ = ["LENGTH_UNITS_M", "length_unit_factor", "parse_length", "parse_length_pair"]

#: Factor from each accepted length-unit name to metres.
LENGTH_UNITS_M: dict[str, float] = {
    "m": 1.0,
    "dm": 1e-1,
    "cm": 1e-2,
    "mm": 1e-3,
    "um": 1e-6,
    "µm": 1e-6,  # MICRO SIGN
    "μm": 1e-6,  # GREEK SMALL LETTER MU
    "micron": 1e-6,
    "microns": 1e-6,
    "micrometre": 1e-6,
    "micrometer": 1e-6,
    "nm": 1e-9,
    "nanometre": 1e-9,
    "nanometer": 1e-9,
    "pm": 1e-12,
    "a": 1e-10,
    "å": 1e-10,
    "angstrom": 1e-10,
    "km": 1e3,
    "in": 0.0254,
    "inch": 0.0254,
    "mil": 25.4e-6,
    "meter": 1.0,
    "metre": 1.0,
    "millimetre": 1e-3,
    "millimeter": 1e-3,
}

_NUMBER_UNIT = re.compile(
    r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*([^\d\s].*?)?\s*$"
)


def length_unit_factor(unit: str) -> float:
    """Return the factor that converts a length in ``unit`` to metres.

    Parameters
    ----------
    unit : str
        Unit name such as ``"m"``, ``"mm"``, ``"um"``, ``"µm"``, ``"nm"`` (case-insensitive
        except that ``"A"`` and ``"Å"`` are ångström).

    Returns
    -------
    float
        Metres per ``unit``.

    Raises
    ------
    ScatterkitValueError
        If the unit is not a known length unit.

    Examples
    --------
    >>> length_unit_factor("nm")
    1e-09
    """
    key = str(unit).strip()
    factor = LENGTH_UNITS_M.get(key, LENGTH_UNITS_M.get(key.lower()))
    if factor is None:
        known = ", ".join(sorted({"m", "cm", "mm", "um", "nm", "pm", "A", "in"}))
        raise ScatterkitValueError(
            f"unknown length unit {unit!r}; expected one of {known} (or a spelled-out name)"
        )
    return factor


def parse_length(text: str | float, *, default_unit: str | None = None) -> float:
    """Parse a length with a unit (``"0.25um"``, ``"250 nm"``, ``"8mm"``) into metres.

    Parameters
    ----------
    text : str or float
        The length. A bare number is accepted only when ``default_unit`` is given.
    default_unit : str, optional
        Unit assumed for a bare number. ``None`` (default) makes a bare number an error, so that
        no unit is ever guessed.

    Returns
    -------
    float
        The length in metres.

    Raises
    ------
    ScatterkitValueError
        If the text is not a number followed by a known length unit, or is not finite.

    Examples
    --------
    >>> parse_length("0.25um")
    2.5e-07
    >>> parse_length("30cm")
    0.3
    """
    if isinstance(text, int | float):
        if default_unit is None:
            raise ScatterkitValueError(
                f"length {text!r} has no unit; write it with one, e.g. '{text}um' or '{text}nm'"
            )
        value, unit = float(text), default_unit
    else:
        match = _NUMBER_UNIT.match(str(text))
        if match is None:
            raise ScatterkitValueError(
                f"cannot read {text!r} as a length; expected a number and a unit such as '0.25um'"
            )
        value = float(match.group(1))
        unit = match.group(2)
        if unit is None:
            if default_unit is None:
                raise ScatterkitValueError(
                    f"length {text!r} has no unit; write it with one, e.g. '{text}um'"
                )
            unit = default_unit
    metres = value * length_unit_factor(unit)
    if not math.isfinite(metres):
        raise ScatterkitValueError(f"length {text!r} is not finite")
    return metres


def parse_length_pair(text: str) -> tuple[float, float]:
    """Parse ``"DX"`` or ``"DX,DY"`` (each with a unit) into ``(dx_m, dy_m)`` in metres.

    A single value is used for both axes.

    Examples
    --------
    >>> parse_length_pair("0.25um,0.5um")
    (2.5e-07, 5e-07)
    """
    parts = [p for p in str(text).split(",")]
    if len(parts) == 1:
        v = parse_length(parts[0])
        return v, v
    if len(parts) == 2:
        return parse_length(parts[0]), parse_length(parts[1])
    raise ScatterkitValueError(f"expected 'DX' or 'DX,DY' with units, got {text!r}")
