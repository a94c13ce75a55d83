"""Readers and writers of surface height maps: ``scatterkit.data_formats``.

:func:`read` picks the reader from the file's leading bytes ("magic") and its suffix, never by
trying every reader in turn, and returns a :class:`scatterkit.HeightMap` in metres. :func:`write`
writes X3P, SDF, float32 TIFF and NPZ.

Native readers (small, written from the specifications, NumPy only): ISO 5436-2 X3P, ISO
25178-71 SDF (binary and ASCII), TIFF (through tifffile), Digital Surf SUR, Gwyddion GWY (through
gwyfile), ASCII XYZ / CSV point lists and plain text matrices, NumPy NPY / NPZ (never pickle).
The proprietary formats of other vendors are read through the optional extra
``scatterkit[formats]`` (SurfaceTopography, MIT), wrapped to return the same ``HeightMap``.
"""

from __future__ import annotations

import importlib
import os
import struct
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

from scatterkit.heightmap import HeightMap

from ._common import ReadOptions, captured_log, z_factor
from .errors import (
    CorruptFileError,
    FormatError,
    FormatWarning,
    MissingDependencyError,
    MissingUnitError,
    SizeLimitError,
    UnknownFormatError,
    UnsafeFileError,
    UnsupportedDataError,
)

__all__ = [
    "FORMATS",
    "CorruptFileError",
    "FormatError",
    "FormatInfo",
    "FormatWarning",
    "MissingDependencyError",
    "MissingUnitError",
    "SizeLimitError",
    "UnknownFormatError",
    "UnsafeFileError",
    "UnsupportedDataError",
    "detect_format",
    "read",
    "write",
]


@dataclass(frozen=True)
class FormatInfo:
    """One entry of the format registry.

    Attributes
    ----------
    name : str
        Short name (``"x3p"``).
    description : str
        Human-readable name.
    suffixes : tuple of str
        File suffixes, lower case with the dot.
    magic : tuple of bytes
        Possible leading bytes; empty for formats without a signature (text).
    module : str
        Module under ``scatterkit.data_formats`` with ``read(path, opts)`` and, if
        ``writable``, ``write(hm, path, **options)``.
    native : bool
        False for formats read through the optional SurfaceTopography extra.
    writable : bool
        Whether scatterkit writes the format.
    """

    name: str
    description: str
    suffixes: tuple[str, ...]
    magic: tuple[bytes, ...]
    module: str
    native: bool = True
    writable: bool = False


_TIFF_MAGIC = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
_ZIP_MAGIC = (b"PK\x03\x04",)

#: The registry, in detection order.
FORMATS: dict[str, FormatInfo] = {
    f.name: f
    for f in [
        FormatInfo("x3p", "ISO 5436-2 / ISO 25178-72 XML 3D surface profile", (".x3p",),
                   _ZIP_MAGIC, "x3p", writable=True),
        FormatInfo("npz", "NumPy .npz archive (heights_m, pitch_m)", (".npz",), _ZIP_MAGIC,
                   "numpy", writable=True),
        FormatInfo("sdf", "ISO 25178-71 surface data file (ASCII or binary)", (".sdf",),
                   (b"aISO-1.0", b"bISO-1.0", b"aBCR-1.0", b"bBCR-1.0"), "sdf", writable=True),
        FormatInfo("tiff", "TIFF image of heights", (".tif", ".tiff"), _TIFF_MAGIC, "tiff",
                   writable=True),
        FormatInfo("sur", "Digital Surf SUR", (".sur",), (b"DIGITAL SURF", b"DSCOMPRESSED"),
                   "sur"),
        FormatInfo("gwy", "Gwyddion native", (".gwy",), (b"GWYP",), "gwy"),
        FormatInfo("npy", "NumPy .npy array", (".npy",), (b"\x93NUMPY",), "numpy"),
        FormatInfo("xyz", "ASCII point list (x y z) or height matrix",
                   (".xyz", ".csv", ".txt", ".asc"), (), "text"),
        # --- through the optional extra (SurfaceTopography) -------------------------------
        FormatInfo("datx", "Zygo Mx DATX (HDF5)", (".datx",), (b"\x89HDF\r\n\x1a\n",), "extra",
                   native=False),
        FormatInfo("metropro", "Zygo MetroPro DAT", (".dat",),
                   (b"\x88\x1b\x03\x6f", b"\x88\x1b\x03\x70", b"\x88\x1b\x03\x71"), "extra",
                   native=False),
        FormatInfo("plu", "Sensofar PLU", (".plu", ".apx"), (), "extra", native=False),
        FormatInfo("plux", "Sensofar PLUX", (".plux",), (), "extra", native=False),
        FormatInfo("al3d", "Alicona AL3D", (".al3d",), (b"AliconaImaging",), "extra",
                   native=False),
        FormatInfo("opd", "Bruker / Wyko OPD", (".opd",), (), "extra", native=False),
        FormatInfo("opdx", "Bruker Dektak OPDx", (".opdx",), (b"VCA DATA",), "extra",
                   native=False),
        FormatInfo("mnt", "Digital Surf MountainsMap MNT", (".mnt",), (), "extra", native=False),
        FormatInfo("nms", "NanoFocus NMS", (".nms",), (), "extra", native=False),
        FormatInfo("frt", "FRT MicroProf", (".frt",), (b"FRTM_",), "extra", native=False),
        FormatInfo("di", "Bruker Nanoscope", (".di", ".spm", ".001", ".002", ".003"),
                   (b"\\*File list",), "extra", native=False),
        FormatInfo("tmd", "TrueMap / GelSight TMD", (".tmd",), (b"Binary TrueMap Data File",),
                   "extra", native=False),
        FormatInfo("ibw", "Igor binary wave (Asylum AFM)", (".ibw",), (), "extra",
                   native=False),
        FormatInfo("vk", "Keyence VK3/VK4/VK6/VK7", (".vk3", ".vk4", ".vk6", ".vk7"), (),
                   "extra", native=False),
        FormatInfo("lext", "Olympus LEXT", (".lext",), (), "extra", native=False),
        FormatInfo("zon", "Keyence ZON", (".zon",), (), "extra", native=False),
        FormatInfo("os3d", "Olympus OS3D", (".os3d",), (), "extra", native=False),
        FormatInfo("mi", "Molecular Imaging MI", (".mi",), (), "extra", native=False),
        FormatInfo("mdt", "NT-MDT MDT", (".mdt",), (), "extra", native=False),
        FormatInfo("ezd", "Nanosurf EZD / NID", (".ezd", ".nid"), (), "extra", native=False),
        FormatInfo("park-tiff", "Park Systems TIFF (AFM)", (), (), "extra", native=False),
    ]
}

_SUFFIX_INDEX: dict[str, list[str]] = {}
for _info in FORMATS.values():
    for _suffix in _info.suffixes:
        _SUFFIX_INDEX.setdefault(_suffix, []).append(_info.name)


def _head(path: Path, n: int = 64) -> bytes:
    with open(path, "rb") as f:
        return f.read(n)


def _is_park_tiff(path: Path) -> bool:
    """Park Systems AFM TIFFs store the heights in private tag 50434 (the image is a preview)."""
    try:
        import tifffile

        with captured_log("tifffile"), tifffile.TiffFile(path) as tif:
            return 50434 in tif.pages[0].tags and 50432 in tif.pages[0].tags
    except Exception:  # not a readable TIFF: the TIFF reader reports the defect
        return False


def detect_format(path: str | PathLike[str]) -> str:
    """Name of the registered format of ``path``, from its leading bytes and its suffix.

    A signature that identifies a single format decides; otherwise the suffix does. A file
    whose suffix belongs to a format with a signature that the file lacks is not guessed.

    Raises
    ------
    UnknownFormatError
        If neither identifies a supported format.
    """
    p = Path(path)
    head = _head(p)
    if not head:
        raise CorruptFileError(p, "file is empty (0 bytes)")
    suffix = p.suffix.lower()
    by_magic = [f.name for f in FORMATS.values() if any(head.startswith(m) for m in f.magic)]
    by_suffix = _SUFFIX_INDEX.get(suffix, [])
    both = [n for n in by_magic if n in by_suffix]
    if both:
        name = both[0]
    elif len(by_magic) == 1:
        name = by_magic[0]
    elif by_magic and by_magic[0] in ("x3p", "npz"):  # zip: look for main.xml
        try:
            with zipfile.ZipFile(p) as zf:
                names = zf.namelist()
        except (zipfile.BadZipFile, NotImplementedError, struct.error, ValueError, OSError):
            raise CorruptFileError(p, "file starts like a zip archive but is not one") from None
        name = "x3p" if any(n.rsplit("/", 1)[-1] == "main.xml" for n in names) else "npz"
    else:
        candidates = [n for n in by_suffix if not FORMATS[n].magic]
        if not candidates:
            known = ", ".join(sorted({s for f in FORMATS.values() for s in f.suffixes}))
            if by_suffix:
                raise UnknownFormatError(
                    p, f"the suffix {suffix!r} says {by_suffix[0]} but the file does not start "
                    "with that format's signature; the file is corrupt or mislabelled"
                )
            raise UnknownFormatError(
                p, f"unknown height-map format (suffix {suffix!r}); supported suffixes: {known}"
            )
        name = candidates[0]
    if name == "tiff" and _is_park_tiff(p):
        name = "park-tiff"
    return name


def _pitch_option(pitch: float | str | tuple | None) -> tuple[float, float] | None:
    from scatterkit.units import parse_length, parse_length_pair

    if pitch is None:
        return None
    if isinstance(pitch, str):
        return parse_length_pair(pitch)
    if isinstance(pitch, int | float):
        return (float(pitch), float(pitch))
    items = tuple(pitch)
    if len(items) != 2:
        raise ValueError(f"pitch must be one value or (dx, dy) in metres, got {pitch!r}")
    return tuple(parse_length(v) if isinstance(v, str) else float(v) for v in items)  # type: ignore[return-value]


def read(
    path: str | PathLike[str],
    *,
    pitch: float | tuple[float, float] | str | None = None,
    z_unit: str | float | None = None,
    channel: str | int | None = None,
    xy_unit: str | float | None = None,
    format: str | None = None,
) -> HeightMap:
    """Read a height map from a file.

    Parameters
    ----------
    path : path-like
        The file.
    pitch : float or (dx, dy) or str, optional
        Pixel pitch in metres (or a string with units, ``"0.25um,0.5um"``). Overrides the file's
        value (with a warning if they differ); required for formats that do not store it.
    z_unit : str or float, optional
        Unit of the stored heights (``"nm"``, ``"um"``, ...) or metres per stored unit.
        Required where the file does not state it; overrides the file otherwise.
    channel : str or int, optional
        Channel to read from multi-channel files (name or index); default the height channel.
    xy_unit : str or float, optional
        Unit of the x, y coordinates of point lists that carry none.
    format : str, optional
        Force a registered format instead of detecting it.

    Returns
    -------
    HeightMap
        Heights in metres (NaN where not measured), pitch in metres, provenance of each unit.

    Raises
    ------
    FormatError
        Or one of its subclasses, naming the file and the defect.
    """
    p = Path(os.fspath(path))
    if not p.exists():
        raise FormatError(p, "no such file")
    if p.is_dir():
        raise FormatError(p, "is a directory, not a height-map file")
    try:
        opts = ReadOptions(
            pitch_m=_pitch_option(pitch),
            z_factor_m=None if z_unit is None else z_factor(z_unit),
            z_unit=None if z_unit is None else str(z_unit),
            xy_factor_m=None if xy_unit is None else z_factor(xy_unit),
            channel=channel,
        )
    except ValueError as exc:
        if isinstance(exc, FormatError):
            raise
        raise FormatError(p, str(exc)) from None
    name = format or detect_format(p)
    if name not in FORMATS:
        raise UnknownFormatError(p, f"unknown format {name!r}; known: {', '.join(FORMATS)}")
    info = FORMATS[name]
    module = importlib.import_module(f"{__name__}.{info.module}")
    reader: Callable[..., HeightMap] = module.read
    try:
        if info.native:
            return reader(p, opts)
        return reader(p, opts, format_name=name)
    except FormatError:
        raise
    except MemoryError:
        raise SizeLimitError(p, "not enough memory to read the file") from None
    except (OSError, EOFError, zlib.error, struct.error, zipfile.BadZipFile,
            NotImplementedError) as exc:
        # low-level decoding failures of damaged files that a reader did not name itself
        raise CorruptFileError(p, f"cannot decode the file: {exc}") from None


def write(hm: HeightMap, path: str | PathLike[str], *, format: str | None = None,
          **options: object) -> Path:
    """Write a height map; the format comes from ``format`` or the suffix.

    Writable formats: X3P (``.x3p``), SDF (``.sdf``, binary by default, ``ascii=True``),
    float32 TIFF with pitch metadata (``.tif``), NPZ (``.npz``). Returns the path written.
    """
    p = Path(os.fspath(path))
    if format is None:
        names = [n for n in _SUFFIX_INDEX.get(p.suffix.lower(), []) if FORMATS[n].writable]
        if not names:
            writable = ", ".join(s for f in FORMATS.values() if f.writable for s in f.suffixes)
            raise UnknownFormatError(p, f"cannot write suffix {p.suffix!r}; writable: {writable}")
        format = names[0]
    info = FORMATS.get(format)
    if info is None or not info.writable:
        raise UnknownFormatError(p, f"format {format!r} cannot be written")
    module = importlib.import_module(f"{__name__}.{info.module}")
    try:
        module.write(hm, p, **options)
    except FormatError:
        raise
    except OSError as exc:  # no such folder, no permission, disk full, a directory, ...
        raise FormatError(p, f"cannot write the file: {exc.strerror or exc}") from None
    return p
