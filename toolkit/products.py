"""Reading scatterkit's own netCDF products back: one loader, one set of errors.

Every result scatterkit writes as netCDF-4 (h5netcdf engine) is one of these kinds:

``lobe``
    :func:`scatterkit.brdf` / ``scatterkit brdf``: ``brdf`` (wavelength, v, u) in 1/sr, or
    (wavelength, direction) for explicit directions, with the incidence attributes.
``table``
    :func:`scatterkit.tables.brdf_table` / ``scatterkit table``: ``brdf`` (theta_i,
    source_ratio, wavelength, v, u). :func:`table_entry` turns one (incidence, source) entry
    into a lobe.
``flatland``
    ``scatterkit flatland`` (``brdf`` over wavelength, theta_o, 1/rad) and ``scatterkit
    validate flatland`` (``brdf_method`` and ``brdf_ground_truth``).
``posterior``
    ``scatterkit fit``: ArviZ InferenceData; :func:`load` returns its ``posterior`` group.
``render``
    ``scatterkit render -o image.nc``: ``radiance`` (y, x, wavelength), ``XYZ``,
    ``sRGB_linear``.

:func:`load` reads a file, tells which kind it is and checks it against the kind wanted; every
failure is a :class:`ProductError` naming the file and what would fix it. Files are untrusted:
the size of what would be read into memory is checked against the machine's available memory
before reading.

A lobe also records what is needed to draw its surface patch without the original file
(:func:`patch_preview`, read back by :func:`patch_from_lobe`): a block-averaged copy of the
heights (at most 128 x 128, float32) with the pitch, the units' provenance and the shape of
the map the lobe was computed from (after any pre-processing).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .errors import ScatterkitValueError

__all__ = [
    "KINDS",
    "PREVIEW_MAX_SIDE",
    "Product",
    "ProductError",
    "check_fits",
    "identify",
    "load",
    "patch_from_lobe",
    "patch_preview",
    "table_entry",
]

#: Product kinds, with what makes each (for messages).
KINDS: dict[str, str] = {
    "lobe": "a BRDF lobe (scatterkit brdf)",
    "table": "a BRDF table (scatterkit table)",
    "flatland": "a flatland result (scatterkit flatland or validate flatland)",
    "posterior": "a source posterior (scatterkit fit)",
    "render": "a rendered image (scatterkit render)",
}

#: Largest side of the height preview stored in a lobe (samples).
PREVIEW_MAX_SIDE = 128

_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_SURFACE_SUFFIXES = (".x3p", ".sdf", ".tif", ".tiff", ".sur", ".gwy", ".npy", ".npz", ".csv",
                     ".txt", ".xyz", ".asc", ".dat", ".datx", ".plu", ".plux", ".al3d", ".opd",
                     ".opdx", ".mnt", ".nms", ".frt", ".tmd", ".ibw", ".vk4", ".lext")


class ProductError(ScatterkitValueError):
    """A file is not the scatterkit product expected (missing, not netCDF, other kind).

    Attributes
    ----------
    path : str
        The file.
    kind : str or None
        The kind it holds, when recognised.
    expected : tuple of str
        The kinds that were wanted.
    """

    def __init__(self, message: str, *, path: Any = None, kind: str | None = None,
                 expected: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.path = None if path is None else str(path)
        self.kind = kind
        self.expected = expected


class Product(NamedTuple):
    """What :func:`load` returns: ``dataset, kind = scatterkit.load(path)``."""

    dataset: Any
    kind: str


def identify(ds: Any) -> str | None:
    """The product kind of an opened Dataset, or None if it is none of :data:`KINDS`."""
    data_vars = getattr(ds, "data_vars", {})
    if "brdf" in data_vars:
        dims = tuple(ds["brdf"].dims)
        if dims == ("theta_i", "source_ratio", "wavelength", "v", "u"):
            return "table"
        if dims in (("wavelength", "v", "u"), ("wavelength", "direction")):
            return "lobe" if "theta_i_rad" in ds.attrs else None
        if dims == ("wavelength", "theta_o"):
            return "flatland"
        return None
    if "brdf_method" in data_vars and "theta_o" in ds.dims:
        return "flatland"
    if "radiance" in data_vars and {"y", "x"} <= set(ds.dims):
        return "render"
    if {"source_radius_m", "source_distance_m"} <= set(data_vars) and "draw" in ds.dims:
        return "posterior"
    return None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _is_hdf5(path: Path) -> bool:
    """HDF5 signature at offset 0, 512, 1024, ... (a user block may precede it)."""
    try:
        with open(path, "rb") as fh:
            for offset in (0, 512, 1024, 2048, 4096):
                fh.seek(offset)
                if fh.read(8) == _HDF5_SIGNATURE:
                    return True
    except OSError:
        return False
    return False


def _groups(path: Path) -> list[str]:
    import h5netcdf

    with h5netcdf.File(path, "r") as f:
        return list(f.groups)


def _open(path: Path, group: str | None) -> Any:
    import xarray as xr

    return xr.open_dataset(path, engine="h5netcdf", group=group)


def load(path: str | os.PathLike[str], kind: str | tuple[str, ...] | None = None, *,
         lazy: bool = False) -> Product:
    """Read a scatterkit netCDF product and tell its kind.

    Parameters
    ----------
    path : path-like
        A file written by scatterkit (``.nc``).
    kind : str or tuple of str, optional
        The kind(s) accepted (:data:`KINDS`); default any.
    lazy : bool
        Leave the data in the file (the Dataset stays open: close it, e.g. ``with
        load(p, lazy=True).dataset as ds: ...``); default: read it into memory and close
        the file, after checking that it fits in the available memory.

    Returns
    -------
    Product
        ``(dataset, kind)``; for a posterior the ``posterior`` group of the InferenceData.

    Raises
    ------
    ProductError
        No such file, a folder, not a netCDF-4 file (a height map, say), locked by a program
        writing it, none of the kinds, another kind than wanted, or too large for memory.

    Examples
    --------
    >>> import scatterkit                                         # doctest: +SKIP
    >>> ds, kind = scatterkit.load("lobe.nc")                     # doctest: +SKIP
    """
    wanted: tuple[str, ...] = () if kind is None else ((kind,) if isinstance(kind, str)
                                                        else tuple(kind))
    for w in wanted:
        if w not in KINDS:
            raise ScatterkitValueError(f"unknown product kind {w!r}; expected one of "
                                       f"{', '.join(KINDS)}")
    p = Path(path)
    what = " or ".join(KINDS[w] for w in wanted) if wanted else "a scatterkit result"
    if not p.exists():
        raise ProductError(f"{path}: no such file", path=path, expected=wanted)
    if p.is_dir():
        raise ProductError(f"{path} is a folder, not {what}", path=path, expected=wanted)
    if not _is_hdf5(p):
        if p.suffix.lower() in _SURFACE_SUFFIXES:
            hint = (f"; compute a lobe from it first, e.g. `scatterkit brdf {path} ... -o "
                    "lobe.nc`" if "lobe" in wanted or not wanted else "")
            raise ProductError(f"{path} looks like a height map, not {what}{hint}",
                               path=path, expected=wanted)
        raise ProductError(f"{path} is not a netCDF-4 file, so not {what}", path=path,
                           expected=wanted)
    try:
        groups = _groups(p)
        group = "posterior" if "posterior" in groups else None
        ds = _open(p, group)
    except (BlockingIOError, PermissionError) as exc:
        from .output import reason

        raise ProductError(f"{path}: cannot read it: {reason(exc)}; wait until the program "
                           "writing it has finished", path=path, expected=wanted) from None
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise ProductError(f"{path} is not a readable netCDF-4 file ({_first_line(exc)}), so "
                           f"not {what}", path=path, expected=wanted) from None
    try:
        got = identify(ds)
        if group == "posterior" and got is None and "source_radius_m" in ds.data_vars:
            got = "posterior"
        if got is None:
            names = ", ".join(list(ds.data_vars)[:6]) or "none"
            raise ProductError(f"{path} is a netCDF file but not {what} (its variables: "
                               f"{names})", path=path, expected=wanted)
        if wanted and got not in wanted:
            raise ProductError(f"{path} is {KINDS[got]}, not {what}", path=path, kind=got,
                               expected=wanted)
        if not lazy:
            check_fits(ds, path)
            ds = ds.load()
    except BaseException:
        ds.close()
        raise
    if not lazy:
        ds.close()
    return Product(ds, got)


def check_fits(ds: Any, path: Any) -> None:
    """Refuse to read ``ds`` (lazy) into memory when it needs over 80 % of what is available."""
    from .output import format_bytes
    from .workload import available_memory_bytes

    need = float(ds.nbytes)
    have = available_memory_bytes()
    if need > 0.8 * have:
        raise ProductError(f"{path}: reading it needs {format_bytes(need)} of memory but this "
                           f"machine has {format_bytes(have)} available", path=path)


# -- tables -----------------------------------------------------------------------------------
def table_entry(ds: Any, *, theta_i_rad: float | None = None, source_index: int | None = None,
                name: str = "the table") -> Any:
    """One (incidence, source) entry of a table as a lobe Dataset.

    Parameters
    ----------
    ds : xarray.Dataset
        A table (lazy or loaded).
    theta_i_rad : float, optional
        The incidence, rad: it must be one of the table's (to 0.01 deg); optional when the
        table has one incidence.
    source_index : int, optional
        Index along ``source_ratio``; optional when the table has one source.
    name : str
        The table's name in messages (a file name).

    Returns
    -------
    xarray.Dataset
        A lobe (:func:`identify` says ``"lobe"``), loaded: ``brdf`` (wavelength, v, u),
        ``brdf_luminance``, ``albedo``, ``albedo_specular``, ``XYZ`` and ``sRGB`` under the
        table's illuminant, ``n``, ``kappa``; the attributes of the table plus
        ``theta_i_rad``, ``source_ratio``, ``table_file`` and, when the table was made over
        distances, ``source_radius_m`` and ``source_distance_m``.

    Raises
    ------
    ProductError
        No incidence or source chosen where the table has several, or one it does not hold.
    """
    th = np.asarray(ds["theta_i"].values, dtype=float)
    deg = np.degrees(th)
    listed = ", ".join(f"{d:.4g}" for d in deg)
    if theta_i_rad is None:
        if th.size != 1:
            raise ProductError(f"{name} holds {th.size} incidences ({listed} deg); choose one "
                               "with theta_i_rad=", path=name, kind="table")
        i = 0
    else:
        i = int(np.argmin(np.abs(th - float(theta_i_rad))))
        if abs(deg[i] - math.degrees(float(theta_i_rad))) > 0.01:
            raise ProductError(
                f"{name} has no incidence at theta_i = {math.degrees(float(theta_i_rad)):.4g} "
                f"deg; it holds {listed} deg: choose one with theta_i_rad=", path=name,
                kind="table")
    n_src = int(ds.sizes["source_ratio"])
    ratios = np.asarray(ds["source_ratio"].values, dtype=float)
    if source_index is None:
        if n_src != 1:
            desc = _sources_text(ds)
            raise ProductError(f"{name} holds {n_src} sources ({desc}); choose one with "
                               f"source_index= (0..{n_src - 1})", path=name, kind="table")
        source_index = 0
    if not 0 <= int(source_index) < n_src:
        raise ProductError(f"source_index= {source_index} is outside {name}'s {n_src} sources "
                           f"(0..{n_src - 1})", path=name, kind="table")
    j = int(source_index)
    entry = ds.isel(theta_i=i, source_ratio=j).load()
    keep = [v for v in ("brdf", "brdf_luminance", "albedo", "albedo_specular", "n", "kappa",
                        "wavelength_edges", "mueller") if v in entry.data_vars]
    out = entry[keep].drop_vars([c for c in ("theta_i", "source_ratio", "source_distance",
                                             "angular_radius") if c in entry.coords])
    attrs = dict(ds.attrs)
    attrs.pop("sweep_digest", None)
    attrs.update(theta_i_rad=float(th[i]), source_ratio=float(ratios[j]),
                 table_theta_index=i, table_source_index=j)
    radius = float(ds.attrs.get("source_radius_m", float("nan")))
    dist = float(entry["source_distance"]) if "source_distance" in entry.coords else math.nan
    if math.isfinite(radius) and math.isfinite(dist):
        attrs.update(source_radius_m=radius, source_distance_m=dist)
    illuminant = str(ds["brdf_luminance"].attrs.get("illuminant", "D65"))
    attrs.setdefault("spectrum", illuminant)
    out.attrs = attrs
    _add_colour(out, illuminant)
    return out


def _sources_text(ds: Any) -> str:
    ratios = np.asarray(ds["source_ratio"].values, dtype=float)
    if "source_distance" in ds.coords and np.isfinite(ds["source_distance"].values).all():
        d = np.asarray(ds["source_distance"].values, dtype=float)
        return f"distances {d[0]:.4g}..{d[-1]:.4g} m"
    return f"rho/s {ratios[0]:.4g}..{ratios[-1]:.4g}"


def _add_colour(lobe: Any, illuminant: str) -> None:
    """``XYZ`` and ``sRGB`` (v, u, channel) of a lobe made from a table entry (as brdf())."""
    from .measurement import brdf_to_xyz, xyz_to_srgb
    from .spectra import SpectralSampling, resolve_spectrum

    if "wavelength_edges" not in lobe.data_vars:  # pragma: no cover - every table has them
        return
    sampling = SpectralSampling(np.asarray(lobe["wavelength_edges"].values, float),
                                np.asarray(lobe["wavelength"].values, float))
    try:
        spectrum = resolve_spectrum(illuminant)
    except (ScatterkitValueError, OSError):
        spectrum = resolve_spectrum("D65")
    values = np.moveaxis(np.asarray(lobe["brdf"].values, dtype=float), 0, -1)  # (v, u, wl)
    xyz = brdf_to_xyz(values, sampling, spectrum)
    peak = np.nanmax(xyz[..., 1]) if np.isfinite(xyz[..., 1]).any() else 1.0
    srgb = xyz_to_srgb(xyz / (peak if peak > 0 else 1.0), encode=True, clip=True)
    lobe["XYZ"] = (("v", "u", "channel"), xyz,
                   {"units": "1", "long_name": "relative CIE 1931 XYZ (white Lambertian Y=1)"})
    lobe["sRGB"] = (("v", "u", "channel"), srgb,
                    {"units": "1", "long_name": "encoded sRGB, brightest direction Y = 1"})
    lobe.coords["channel"] = ["R", "G", "B"]


# -- the surface patch of a lobe --------------------------------------------------------------
def patch_preview(hm: Any, *, max_side: int = PREVIEW_MAX_SIDE) -> dict[str, Any]:
    """A small copy of a height map to store in a lobe, so that its patch can be drawn.

    Blocks of ``k x k`` samples (``k`` the smallest integer that brings the longer side to at
    most ``max_side``) are averaged, ignoring missing points; a block with none stays NaN.

    Parameters
    ----------
    hm : HeightMap
        The map the lobe was computed from (after pre-processing).
    max_side : int
        Largest side of the preview, samples.

    Returns
    -------
    dict
        ``{"surface_preview": xarray.Variable}``: heights in metres, float32, dims
        (``preview_y``, ``preview_x``), attributes ``pitch_x_m`` and ``pitch_y_m`` of the
        preview grid, ``block`` (k), ``source_shape`` (rows, cols), ``source_pitch_x_m``,
        ``source_pitch_y_m``, ``z_unit_source``, ``pitch_source``, ``source_format``. Empty
        when ``hm`` is not a height map (nothing to attach).
    """
    import xarray as xr

    h = getattr(hm, "heights_m", None)
    if h is None or np.ndim(h) != 2:
        return {}
    h = np.asarray(h, dtype=float)
    rows, cols = h.shape
    k = max(1, math.ceil(max(rows, cols) / int(max_side)))
    r, c = -(-rows // k), -(-cols // k)
    padded = np.full((r * k, c * k), np.nan)
    padded[:rows, :cols] = h
    blocks = padded.reshape(r, k, c, k)
    finite = np.isfinite(blocks)
    count = finite.sum(axis=(1, 3))
    total = np.where(finite, blocks, 0.0).sum(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        small = np.where(count > 0, total / np.maximum(count, 1), np.nan).astype(np.float32)
    attrs = {
        "units": "m",
        "long_name": "heights of the patch, block-averaged (for drawing it)",
        "pitch_x_m": float(hm.pitch_x_m) * k,
        "pitch_y_m": float(hm.pitch_y_m) * k,
        "block": int(k),
        "source_shape": [int(rows), int(cols)],
        "source_pitch_x_m": float(hm.pitch_x_m),
        "source_pitch_y_m": float(hm.pitch_y_m),
        "z_unit_source": str(getattr(hm, "z_unit_source", "")),
        "pitch_source": str(getattr(hm, "pitch_source", "")),
        "source_format": str(getattr(hm, "format", "") or ""),
    }
    return {"surface_preview": xr.Variable(("preview_y", "preview_x"), small, attrs)}


def patch_from_lobe(ds: Any) -> Any:
    """The height preview a lobe carries, as a HeightMap (None when it has none)."""
    from .heightmap import HeightMap

    if "surface_preview" not in getattr(ds, "data_vars", {}):
        return None
    var = ds["surface_preview"]
    try:
        return HeightMap(np.asarray(var.values, dtype=float), float(var.attrs["pitch_x_m"]),
                         float(var.attrs["pitch_y_m"]),
                         source=str(ds.attrs.get("surface_file", "")) or None,
                         format="preview")
    except (KeyError, ValueError, TypeError):
        return None
