"""NumPy ``.npy`` arrays and ``.npz`` archives, read without pickle.

A ``.npy`` file holds a bare 2-D array: the caller gives ``pitch`` and ``z_unit``. An ``.npz``
archive written by scatterkit holds ``heights_m`` (metres, NaN where not measured) and
``pitch_m`` = ``[dx, dy]`` (metres); an archive with other arrays is read like a ``.npy`` from
its member ``heights`` or its only array. Headers are checked against the allocation limit
before any data is read, and object arrays are refused (they would need pickle).
"""

from __future__ import annotations

import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np

from scatterkit.heightmap import HeightMap

from ._common import ReadOptions, check_points, finalize
from .errors import CorruptFileError, UnsupportedDataError

__all__ = ["read", "write"]


def _read_array(f: BinaryIO, path: Path, member: str = "") -> np.ndarray:
    fmt = np.lib.format
    where = f" (member {member})" if member else ""
    try:
        version = fmt.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(f)
        else:
            shape, fortran, dtype = fmt.read_array_header_2_0(f)
    except (ValueError, OSError, SyntaxError, TypeError, tokenize.TokenError) as exc:
        raise CorruptFileError(path, f"bad NumPy array header{where}: {exc}") from None
    if dtype.hasobject:
        raise UnsupportedDataError(path, f"object array{where} refused: it would need pickle")
    if dtype.kind == "c":
        raise UnsupportedDataError(path, f"complex array{where}: heights must be real")
    if dtype.kind not in "fiub" or dtype.fields is not None:
        raise UnsupportedDataError(path, f"array{where} of type {dtype} is not real numbers")
    if len(shape) == 1:
        shape = (1, shape[0])
        one_d = True
    else:
        one_d = False
    if len(shape) != 2:
        raise UnsupportedDataError(path, f"array{where} has shape {shape}; expected 2-D heights")
    check_points(path, shape[0], shape[1])
    n_bytes = shape[0] * shape[1] * dtype.itemsize
    data = f.read(n_bytes)
    if len(data) != n_bytes:
        raise CorruptFileError(path, f"array data{where} is truncated: expected {n_bytes} bytes, "
                               f"found {len(data)}")
    order = "F" if fortran else "C"
    arr = np.frombuffer(data, dtype=dtype)
    arr = arr.reshape(shape if not one_d else (shape[1],), order=order)
    return np.atleast_2d(arr).astype(np.float64)


def _read_npz(path: Path, opts: ReadOptions) -> HeightMap:
    try:
        zf = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise CorruptFileError(path, "not a valid .npz (zip) archive") from None
    with zf:
        names = {n.removesuffix(".npy"): n for n in zf.namelist() if n.endswith(".npy")}
        if not names:
            raise CorruptFileError(path, "the .npz archive holds no arrays")
        if "heights_m" in names:
            key, z_file = "heights_m", 1.0
        elif "heights" in names:
            key, z_file = "heights", None
        elif len(names) == 1:
            key, z_file = next(iter(names)), None
        else:
            raise UnsupportedDataError(
                path, f"the .npz archive holds {sorted(names)}; expected 'heights_m' "
                "(and 'pitch_m') as scatterkit writes them"
            )
        try:
            with zf.open(names[key]) as f:
                heights = _read_array(f, path, key)
            pitch = None
            if "pitch_m" in names:
                with zf.open(names["pitch_m"]) as f:
                    p = _read_array(f, path, "pitch_m").ravel()
                if p.size == 1:
                    p = np.repeat(p, 2)
                if p.size != 2:
                    raise CorruptFileError(path, f"pitch_m must hold 1 or 2 values, has {p.size}")
                pitch = (float(p[0]), float(p[1]))
        except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, zlib.error) as exc:
            raise CorruptFileError(path, f"damaged .npz member: {exc}") from None
    if z_file is None and pitch is not None:
        pass  # a pitch in metres alone does not say the height unit
    return finalize(path, heights, opts, fmt="npz", z_factor_file=z_file, pitch_file_m=pitch)


def read(path: Path, opts: ReadOptions) -> HeightMap:
    """Read ``.npy`` or ``.npz`` (see the module docstring)."""
    with open(path, "rb") as f:
        head = f.read(6)
        f.seek(0)
        if head == b"\x93NUMPY":
            heights = _read_array(f, path)
            return finalize(path, heights, opts, fmt="npy", z_factor_file=None,
                            pitch_file_m=None)
    return _read_npz(path, opts)


def write(hm: HeightMap, path: Path) -> None:
    """Write an ``.npz`` archive with ``heights_m`` (float64, metres) and ``pitch_m``."""
    np.savez_compressed(path, heights_m=hm.heights_m,
                        pitch_m=np.array([hm.pitch_x_m, hm.pitch_y_m]))
