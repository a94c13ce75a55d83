"""ASCII height data: point lists (x y z per line) and plain matrices of heights.

A file with three numeric columns whose first two columns form a regular grid is read as a
point list: the grid is rebuilt from the distinct x and y values (pitch = range / (n - 1)),
absent grid points and non-numeric heights (``nan``, ``NaN``, ``BAD``) become NaN. Any other
numeric table is a height matrix (rows along y). Delimiters may be commas, semicolons, tabs or
spaces; lines starting with ``#`` or ``%`` are comments. A first line with column names may state
units, e.g. ``x [um], y [um], z [nm]`` or ``x(mm) y(mm) z(um)``; without them the caller gives
``xy_unit`` / ``pitch`` and ``z_unit``.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from scatterkit.heightmap import HeightMap

from ._common import ReadOptions, check_points, finalize, max_points
from .errors import CorruptFileError, SizeLimitError, UnsupportedDataError

__all__ = ["read"]

_UNIT_IN_NAME = re.compile(r"[\[(]\s*([^\])]+?)\s*[\])]")
_MISSING_WORDS = re.compile(rb"\b(?:BAD|bad|NA|N/A|nan|NaN|NAN|-?inf|-?Inf|-?INF)\b")


def _header_units(line: str) -> list[str | None] | None:
    names = [n for n in re.split(r"[,;\t]|\s{2,}|\s(?=[A-Za-z])", line.strip()) if n.strip()]
    units = []
    for n in names:
        m = _UNIT_IN_NAME.search(n)
        units.append(m.group(1) if m else None)
    return units if any(u is not None for u in units) else None


def _unit_factor(unit: str | None) -> float | None:
    from scatterkit.units import LENGTH_UNITS_M

    if unit is None:
        return None
    return LENGTH_UNITS_M.get(unit, LENGTH_UNITS_M.get(unit.lower()))


def _load(path: Path) -> tuple[np.ndarray, list[str | None] | None]:
    size = path.stat().st_size
    # each number takes at least 2 bytes ("0,"): bound the allocation before parsing
    if size // 2 > 3 * max_points():
        raise SizeLimitError(path, f"text file of {size} bytes exceeds the allocation limit")
    raw = path.read_bytes()
    if b"\x00" in raw[:4096]:
        raise UnsupportedDataError(path, "file contains binary data; it is not a text height map")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    lines = text.splitlines()
    header_units = None
    body: list[str] = []
    for line in lines:
        stripped = line.strip()
        if not stripped or stripped[0] in "#%":
            continue
        if not body and re.match(r"^[A-Za-z\"']", stripped) and not _is_numeric_row(stripped):
            header_units = _header_units(stripped.replace('"', "").replace("'", ""))
            continue
        body.append(stripped)
    if not body:
        raise CorruptFileError(path, "text file holds no numeric data")
    sample = body[0]
    if "," in sample:
        delim = ","
    elif ";" in sample:
        delim = ";"
    elif "\t" in sample:
        delim = "\t"
    else:
        delim = None
    joined = "\n".join(body).encode()
    joined = _MISSING_WORDS.sub(b"nan", joined)
    try:
        data = np.loadtxt(io.BytesIO(joined), delimiter=delim, dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise CorruptFileError(path, f"cannot parse the numeric table: {exc}") from None
    return data, header_units


def _is_numeric_row(line: str) -> bool:
    try:
        [float(v) for v in re.split(r"[,;\s]+", line) if v]
    except ValueError:
        return False
    return True


def _grid_axis(values: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Distinct coordinates and the index of each point; None if not a regular grid."""
    vmin, vmax = float(values.min()), float(values.max())
    if vmax == vmin:
        return np.array([vmin]), np.zeros(values.size, dtype=np.intp)
    uniq = np.unique(values)
    steps = np.diff(uniq)
    step = float(np.median(steps))
    tol = 1e-3 * step
    n = round((vmax - vmin) / step) + 1
    if n > values.size or n < 2:
        return None
    index = np.rint((values - vmin) / step)
    if np.max(np.abs(values - (vmin + index * step))) > max(tol, 1e-9 * abs(vmax)):
        return None
    return vmin + np.arange(n) * (vmax - vmin) / (n - 1), index.astype(np.intp)


def read(path: Path, opts: ReadOptions) -> HeightMap:
    """Read an ASCII point list or height matrix; see the module docstring."""
    data, units = _load(path)
    rows, cols = data.shape
    # a three-column table is certainly a point list when the user gave the unit of its x, y
    # coordinates, its header names x and y lengths, or its suffix is .xyz
    points_hint = cols == 3 and (
        opts.xy_factor_m is not None or path.suffix.lower() == ".xyz"
        or (units is not None and len(units) == 3 and _unit_factor(units[0]) is not None
            and _unit_factor(units[1]) is not None)
    )
    if cols == 3 and (rows > 3 or points_hint):
        gx = _grid_axis(data[:, 0])
        gy = _grid_axis(data[:, 1])
        if gx is not None and gy is not None and len(gx[0]) * len(gy[0]) >= rows * 0.5:
            return _read_points(path, data, gx, gy, units, opts)
        if points_hint:
            raise UnsupportedDataError(
                path, f"the {rows} points' x, y coordinates do not lie on a regular grid; "
                "scatterkit reads gridded point lists only (resample scattered points onto a "
                "grid first)"
            )
    check_points(path, rows, cols)
    z_factor_file = None
    if units and len(set(units)) == 1:  # one unit named for every column
        z_factor_file = _unit_factor(units[0])
    return finalize(path, data, opts, fmt="ascii-matrix", z_factor_file=z_factor_file,
                    pitch_file_m=None)


def _read_points(path: Path, data: np.ndarray, gx: tuple, gy: tuple,
                 units: list[str | None] | None, opts: ReadOptions) -> HeightMap:
    xs, ix = gx
    ys, iy = gy
    check_points(path, len(ys), len(xs))
    grid = np.full((len(ys), len(xs)), np.nan)
    if len(np.unique(iy * len(xs) + ix)) != data.shape[0]:
        raise CorruptFileError(path, "point list holds the same (x, y) grid point twice")
    grid[iy, ix] = data[:, 2]
    xy_file = z_file = None
    if units and len(units) >= 3:
        fx, fy = _unit_factor(units[0]), _unit_factor(units[1])
        if fx is not None and fy is not None and fx == fy:
            xy_file = fx
        z_file = _unit_factor(units[2])
    xy_factor = opts.xy_factor_m if opts.xy_factor_m is not None else xy_file
    pitch_file = None
    pitch_source = "file" if opts.xy_factor_m is None else "user"
    if xy_factor is not None:
        px = (xs[-1] - xs[0]) / (len(xs) - 1) * xy_factor if len(xs) > 1 else None
        py = (ys[-1] - ys[0]) / (len(ys) - 1) * xy_factor if len(ys) > 1 else None
        px = px or py
        py = py or px
        pitch_file = (px, py) if px else None
    if pitch_file is None and opts.pitch_m is None:
        from .errors import MissingUnitError

        raise MissingUnitError(
            path,
            "the point list's x, y coordinates carry no unit; give it with xy_unit= "
            "(command line: --xy-unit um) or give the pitch",
        )
    hm = finalize(path, grid, opts, fmt="ascii-xyz", z_factor_file=z_file,
                  pitch_file_m=pitch_file, pitch_source=pitch_source,
                  metadata={"points": int(data.shape[0])})
    return hm
