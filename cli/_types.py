"""One argument parser per kind of value, shared by every sub-command.

Each is an argparse ``type=``: it returns SI values (metres, or degrees for angles, which the
commands convert where they call the library) and raises :class:`argparse.ArgumentTypeError`
with a message in the command line's words, which argparse prefixes with the option's name
(``argument --source-radius: 8 has no unit; write it with one, e.g. 8mm or 8cm``).

Kinds
-----
lengths (:func:`length`, with the units plausible for the quantity in the hint: mm/cm for a
source radius, cm/m for a distance, nm/um for heights, um/nm for a pitch), wavelengths
(:func:`wavelength`) and spectral samplings (:func:`wavelengths`: ``START:STOP:N`` bins,
``L1,L2,...`` or one wavelength; the default, when the option is not given, is the library's:
32 bins over 380-730 nm), angles in degrees with a range (:func:`angle`), grids of angles and of
lengths (:func:`angle_grid`, :func:`length_grid`: ``START:STOP:N``, ``START:STOP:N:log``,
``a,b,c`` or one value), counts (:func:`count`) and plain numbers with a range
(:func:`number`).
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable, Sequence
from typing import Any

__all__ = [
    "DEFAULT_WAVELENGTHS_TEXT",
    "LibraryChoices",
    "Typed",
    "angle",
    "angle_grid",
    "complex_index",
    "count",
    "length",
    "length_grid",
    "lengths",
    "number",
    "typed",
    "wavelength",
    "wavelengths",
]

#: The spectral sampling every command uses when none is given (the library's default,
#: :meth:`scatterkit.spectra.SpectralSampling.uniform`).
DEFAULT_WAVELENGTHS_TEXT = "32 bins over 380-730 nm"

#: Units suggested for a bare number, by quantity.
HINTS: dict[str, tuple[str, ...]] = {
    "source": ("mm", "cm"),
    "distance": ("cm", "m"),
    "height": ("nm", "um"),
    "pitch": ("um", "nm"),
    "lateral": ("um", "mm"),
    "wavelength": ("nm",),
    "offset": ("cm", "mm"),
    "length": ("um", "mm"),
}

_BARE_NUMBER = re.compile(r"^\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\s*$")


class Typed(float):
    """A float (SI units) that remembers how the user typed it (``Typed(0.008, "8mm")``)."""

    text: str

    def __new__(cls, value: float, text: str) -> Typed:
        obj = super().__new__(cls, value)
        obj.text = text.strip()
        return obj

    def __reduce__(self):  # pickles as the pair (for worker processes)
        return (Typed, (float(self), self.text))


def typed(value: float) -> str:
    """How the user typed ``value`` (or a plain rendering of it)."""
    return getattr(value, "text", None) or f"{float(value):g}"


def _fail(message: str) -> None:
    raise argparse.ArgumentTypeError(message)


def _parse_length(text: str, quantity: str) -> float:
    from scatterkit.errors import ScatterkitValueError
    from scatterkit.units import parse_length

    if _BARE_NUMBER.match(text):
        units = HINTS.get(quantity, HINTS["length"])
        example = " or ".join(f"{text.strip()}{u}" for u in units)
        _fail(f"{text.strip()} has no unit; write it with one, e.g. {example}")
    try:
        return parse_length(text)
    except ScatterkitValueError as exc:
        _fail(str(exc))
    raise AssertionError  # pragma: no cover


def length(quantity: str = "length", *, positive: bool = True, signed: bool = False
           ) -> Callable[[str], float]:
    """argparse type: a length with a unit (``8mm``), returned in metres.

    Parameters
    ----------
    quantity : str
        Key of :data:`HINTS`: which units a bare number is told to use.
    positive : bool
        Refuse zero and negative lengths.
    signed : bool
        Accept negative lengths (offsets); overrides ``positive``.
    """

    def convert(text: str) -> float:
        metres = _parse_length(text, quantity)
        if not signed and positive and not metres > 0:
            _fail(f"must be positive, got {text.strip()}")
        if not signed and not positive and metres < 0:
            _fail(f"must not be negative, got {text.strip()}")
        return Typed(metres, text)

    convert.__name__ = f"{quantity} length"
    return convert


def lengths(quantity: str = "offset") -> Callable[[str], list[float]]:
    """argparse type: comma-separated signed lengths (``0,10cm,-5mm``; a bare 0 is fine)."""

    def convert(text: str) -> list[float]:
        out = []
        for part in (p.strip() for p in text.split(",")):
            if not part:
                continue
            if _BARE_NUMBER.match(part) and float(part) == 0.0:
                out.append(0.0)
                continue
            out.append(_parse_length(part, quantity))
        if not out:
            _fail(f"expected comma-separated lengths, e.g. 0,10cm, got {text!r}")
        return out

    convert.__name__ = "lengths"
    return convert


def wavelength(text: str) -> float:
    """argparse type: one wavelength with a unit (``550nm``), metres."""
    metres = _parse_length(text, "wavelength")
    if not 1e-9 < metres < 1e-3:
        _fail(f"{text.strip()} is not an optical wavelength (expected e.g. 550nm)")
    return Typed(metres, text)


def wavelengths(text: str) -> Any:
    """argparse type: a spectral sampling (``400nm:700nm:16``, ``450nm,550nm,650nm``, ``550nm``).

    ``START:STOP:N`` gives N equal bins spanning START-STOP (their centres are the wavelengths);
    a list gives those wavelengths, each bin reaching half-way to its neighbours. Returns a
    :class:`scatterkit.spectra.SpectralSampling`.
    """
    from scatterkit.errors import ScatterkitValueError
    from scatterkit.flatland import parse_wavelengths

    try:
        sampling = parse_wavelengths(text)
    except ScatterkitValueError as exc:
        _fail(f"{exc}; write START:STOP:N (e.g. 400nm:700nm:16), a list (450nm,550nm,650nm) "
              "or one wavelength")
    wl = sampling.wavelengths_m
    if not (wl.min() > 1e-9 and wl.max() < 1e-3):
        _fail(f"{text!r} is not in the optical range (nm to um)")
    return sampling


def _degrees(text: str) -> float:
    t = text.strip().lower()
    scale = 1.0
    for suffix, f in (("deg", 1.0), ("°", 1.0), ("rad", 180.0 / math.pi)):
        if t.endswith(suffix):
            t, scale = t[: -len(suffix)].strip(), f
            break
    try:
        value = float(t) * scale
    except ValueError:
        _fail(f"expected an angle in degrees, e.g. 30, got {text!r}")
    if not math.isfinite(value):
        _fail(f"expected a finite angle, got {text!r}")
    return value


def _range_text(lo: float | None, hi: float | None, hi_open: bool) -> str:
    return f"[{lo:g}, {hi:g}{')' if hi_open else ']'}"


def angle(lo: float | None = None, hi: float | None = None, *, hi_open: bool = True
          ) -> Callable[[str], float]:
    """argparse type: an angle in degrees (``30``, ``30deg``; ``0.5rad`` is converted), degrees.

    ``lo``, ``hi`` bound it (``hi`` excluded unless ``hi_open=False``).
    """

    def convert(text: str) -> float:
        value = _degrees(text)
        if (lo is not None and value < lo) or (
                hi is not None and (value >= hi if hi_open else value > hi)):
            _fail(f"must lie in {_range_text(lo, hi, hi_open)} degrees, got {text.strip()}")
        return Typed(value, text)

    convert.__name__ = "angle"
    return convert


def _grid(text: str, parse: Callable[[str], float]) -> Any:
    from scatterkit.errors import ScatterkitValueError
    from scatterkit.tables import parse_grid

    try:
        return parse_grid(text, parse=parse)
    except argparse.ArgumentTypeError:
        raise
    except ScatterkitValueError as exc:
        _fail(str(exc))


def angle_grid(lo: float | None = 0.0, hi: float | None = 90.0, *, hi_open: bool = True
               ) -> Callable[[str], Any]:
    """argparse type: a grid of angles in degrees (``0:80:9``, ``0,30,60``), an ndarray."""
    import numpy as np

    def convert(text: str) -> Any:
        values = np.asarray(_grid(text, _degrees), dtype=float)
        bad = values[((values < lo) if lo is not None else False)
                     | ((values >= hi if hi_open else values > hi) if hi is not None
                        else False)]
        if bad.size:
            _fail(f"angles must lie in {_range_text(lo, hi, hi_open)} degrees, got "
                  f"{bad[0]:g} in {text!r}")
        if values.size > 1 and np.unique(values).size != values.size:
            _fail(f"the grid {text!r} repeats a value")
        return values

    convert.__name__ = "angle grid"
    return convert


def length_grid(quantity: str = "distance") -> Callable[[str], Any]:
    """argparse type: a grid of positive lengths (``1cm:10m:16:log``, ``5cm,10cm``), metres."""
    import numpy as np

    def convert(text: str) -> Any:
        values = np.asarray(_grid(text, lambda t: _parse_length(t, quantity)), dtype=float)
        if np.any(values <= 0):
            _fail(f"lengths must be positive, got {text!r}")
        return values

    convert.__name__ = "length grid"
    return convert


def count(minimum: int = 1, maximum: int | None = None) -> Callable[[str], int]:
    """argparse type: an integer of at least ``minimum`` (and at most ``maximum``)."""

    def convert(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            _fail(f"expected a whole number, got {text!r}")
        if n < minimum or (maximum is not None and n > maximum):
            bound = f"at least {minimum}" if maximum is None else f"{minimum}..{maximum}"
            _fail(f"must be {bound}, got {n}")
        return n

    convert.__name__ = "count"
    return convert


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           hi_open: bool = False) -> Callable[[str], float]:
    """argparse type: a finite float inside optional bounds."""

    def convert(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            _fail(f"expected a number, got {text!r}")
        if not math.isfinite(v):
            _fail(f"expected a finite number, got {text!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            _fail(f"must be {'above' if lo_open else 'at least'} {lo:g}, got {text}")
        if hi is not None and (v >= hi if hi_open else v > hi):
            _fail(f"must be {'below' if hi_open else 'at most'} {hi:g}, got {text}")
        return v

    convert.__name__ = "number"
    return convert


class LibraryChoices(Sequence):
    """The names of a library registry, as an argparse ``choices=``, read when first needed.

    The command line does not retype the library's method names: ``choices`` lists the keys of
    the registry ``attribute`` of ``module`` (a ``*_METHODS`` dict, or a tuple of names), plus
    ``extra`` names the command adds, minus ``exclude``. The module is imported only when the
    names are used (a value is checked, or the help is printed), so building the parser stays
    cheap for the sub-commands that do not need it.

    Examples
    --------
    >>> windows = LibraryChoices("scatterkit.heightmap", "WINDOW_METHODS")
    >>> "hann" in windows, "bartlett" in windows
    (True, False)
    """

    def __init__(self, module: str, attribute: str, *, extra: tuple[str, ...] = (),
                 exclude: tuple[str, ...] = ()) -> None:
        self._where = (module, attribute)
        self._extra = tuple(extra)
        self._exclude = frozenset(exclude)

    def _load(self) -> tuple[str, ...]:
        import importlib

        module, attribute = self._where  # read each time: a name registered later counts
        registry = getattr(importlib.import_module(module), attribute)
        names = [str(k) for k in registry] + [k for k in self._extra if k not in registry]
        return tuple(k for k in names if k not in self._exclude)

    def __getitem__(self, index: Any) -> Any:
        return self._load()[index]

    def __len__(self) -> int:
        return len(self._load())

    def __contains__(self, value: object) -> bool:
        return value in self._load()

    def __repr__(self) -> str:
        return repr(self._load())


#: The library's registries as the command line's choices (see :class:`LibraryChoices`).
FILL_CHOICES = LibraryChoices("scatterkit.heightmap", "FILL_METHODS")
WINDOW_CHOICES = LibraryChoices("scatterkit.heightmap", "WINDOW_METHODS")
TAPER_CHOICES = LibraryChoices("scatterkit.heightmap", "WINDOW_METHODS", exclude=("rectangular",))
KERNEL_CHOICES = LibraryChoices("scatterkit.source", "KERNELS")
MODEL_CHOICES = LibraryChoices("scatterkit.lobe", "MODELS")
BRDF_METHOD_CHOICES = LibraryChoices("scatterkit.lobe", "BRDF_METHODS", extra=("geometric",))
CURVATURE_CHOICES = LibraryChoices("scatterkit.curvature", "CURVATURE_MODES")


def complex_index(text: str) -> complex:
    """A complex refractive index ``n + i kappa``: ``1.5``, ``0.96+6.69j`` (``i`` also read)."""
    try:
        return complex(text.replace("i", "j").replace(" ", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--ior must be a number such as 1.5 or 0.96+6.69j, got {text!r}"
        ) from None
TREATMENT_CHOICES = LibraryChoices("scatterkit.treatment", "TREATMENTS")
SOURCE_MAPPING_CHOICES = LibraryChoices("scatterkit.flatland", "SOURCE_MAPPINGS")
