"""Export lobes and tables to exchange formats: Zemax tabular BSDF and plain CSV.

Zemax OpticStudio tabular BSDF (the Radiant "BSDF Data Interchange" format, ASCII)
----------------------------------------------------------------------------------
The file lists, after ``#`` comment lines, the keywords ``Source``, ``Symmetry``,
``SpectralContent``, ``ScatterType``, then ``SampleRotation``, ``AngleOfIncidence``,
``ScatterAzimuth`` and ``ScatterRadial``, each followed by its count and a line of values in
degrees; an empty line; the spectral indicator (``Monochrome``); ``DataBegin``; for every
rotation and every angle of incidence a line ``TIS value`` followed by one row per azimuth with
one BSDF value (1/sr) per radial angle; ``DataEnd``.

The scatter angles are relative to the specular direction, as the format defines them: radial
0 is the specular direction and grows outward; azimuth 0 points from the specular direction
toward the sample normal and grows counter-clockwise seen from above the sample (from the
normal side, as in the format's projected-hemisphere figures; equivalently, seen from the
end of the specular ray looking back at the sample). ``AngleOfIncidence`` is the specular
angle (our :math:`\\theta_i`). With
:math:`\\hat s` the specular direction, :math:`\\hat e_1 = (\\cos\\theta_i\\cos\\phi_i,
\\cos\\theta_i\\sin\\phi_i, \\sin\\theta_i)` (toward the normal) and :math:`\\hat e_2 = \\hat s
\\times \\hat e_1`, the direction of radial :math:`r` and azimuth :math:`a` is

.. math:: \\hat d = \\cos r\\,\\hat s + \\sin r(\\cos a\\,\\hat e_1 + \\sin a\\,\\hat e_2).

What is written: ``Symmetry Asymmetrical`` (measured surfaces are not mirror-symmetric; azimuth
0-350 degrees), ``ScatterType BRDF``, one ``SampleRotation`` of 0 (the data are in the frame
of the plane of incidence, so the map's azimuth ``phi_i`` is recorded in a comment),
``SpectralContent Monochrome``: either the BRDF at one wavelength (linear interpolation between
the two nearest bins) or the luminance-weighted BRDF under the lobe's illuminant. The BRDF is
the one of :func:`scatterkit.brdf`: natural (unpolarised) incident light and
polarisation-blind detection (the sum over both outgoing polarisations); no polarisation
state is written: a polarimetric lobe or table (``mueller``, ``brdf_stokes``;
docs/polarimetric.md) exports its ``brdf``, which is ``mueller[..., 0, 0]``, and the command
says that the rest is left out (the format has no place for it). Directions below the horizon
or outside the cone the surface pitch resolves are written as 0. ``TIS`` of each block is the
directional-hemispherical reflectance of that incidence (the lobe's ``albedo``, specular part
included, at the chosen wavelength; for the luminance channel the integral
:math:`\\int f\\cos\\theta_o\\,d\\Omega = \\int f\\,du\\,dv` over the direction grid). A table
is written for one source size (``source_index``); its incidences become the
``AngleOfIncidence`` list.

CSV
---
One row per (incidence, source, wavelength, direction) with a ``#`` header that states the units
and the polarisation (natural light, polarisation-blind: the Mueller matrices of a polarimetric
file are not written); columns ``theta_i_deg, source_ratio`` (tables only), ``wavelength_m, u,
v, theta_o_deg, phi_o_deg, brdf_per_sr``; only propagating directions (:math:`u^2+v^2<1`);
``nan`` where not resolvable.

References
----------
Rykowski, R., "BSDF Data Interchange File Format Specification", Radiant Imaging / Zemax
Knowledge Base (2008); Zemax, "Zemax Tabular BSDF data file format" (support article).
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScatterkitValueError

__all__ = [
    "DEFAULT_AZIMUTH_DEG",
    "default_radial_deg",
    "direction_to_zemax",
    "read_csv",
    "read_zemax",
    "write_csv",
    "write_zemax",
    "zemax_to_direction",
]

#: Azimuths written by default (degrees, relative to the specular direction).
DEFAULT_AZIMUTH_DEG = np.arange(0.0, 360.0, 10.0)


def default_radial_deg(max_aoi_deg: float) -> np.ndarray:
    """Radial angles (degrees): fine near the specular peak, 5-degree steps beyond 30; up to
    90 + the largest angle of incidence, which reaches the horizon on the side of the normal."""
    fine = [0, 0.25, 0.5, 0.75, 1, 1.5, 2, 2.5, 3, 4, 5, 6, 7, 8, 10, 12.5, 15, 17.5, 20, 25, 30]
    top = min(180.0, 5.0 * math.ceil((90.0 + max_aoi_deg) / 5.0))
    return np.unique(np.concatenate([fine, np.arange(35.0, top + 1e-9, 5.0)]))


# -- geometry ----------------------------------------------------------------------------------
def _frame(theta_i: float, phi_i: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ct, st, cp, sp = math.cos(theta_i), math.sin(theta_i), math.cos(phi_i), math.sin(phi_i)
    s = np.array([-st * cp, -st * sp, ct])
    e1 = np.array([ct * cp, ct * sp, st])
    return s, e1, np.cross(s, e1)


def zemax_to_direction(
    aoi_rad: float, radial_rad: Any, azimuth_rad: Any, *, phi_i_rad: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Direction cosines (u, v, w) in the map frame of Zemax scatter angles.

    Parameters
    ----------
    aoi_rad : float
        Specular angle (= incidence polar angle), rad.
    radial_rad, azimuth_rad : array_like
        Scatter angles relative to the specular direction (module docstring), rad; broadcast.
    phi_i_rad : float
        Azimuth of the direction toward the source in the map frame, rad.

    Returns
    -------
    u, v, w : ndarray
        :math:`e_x, e_y, e_z` of the outgoing direction (w < 0: below the horizon).
    """
    s, e1, e2 = _frame(aoi_rad, phi_i_rad)
    r = np.asarray(radial_rad, dtype=float)
    a = np.asarray(azimuth_rad, dtype=float)
    cr, sr, ca, sa = np.cos(r), np.sin(r), np.cos(a), np.sin(a)
    d = [cr * s[k] + sr * (ca * e1[k] + sa * e2[k]) for k in range(3)]
    return d[0], d[1], d[2]


def direction_to_zemax(
    aoi_rad: float, u: Any, v: Any, *, phi_i_rad: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Radial and azimuth scatter angles (rad, azimuth in [0, 2 pi)) of upper-hemisphere
    directions given by their direction cosines."""
    s, e1, e2 = _frame(aoi_rad, phi_i_rad)
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    w = np.sqrt(np.clip(1.0 - u * u - v * v, 0.0, None))
    ds = u * s[0] + v * s[1] + w * s[2]
    d1 = u * e1[0] + v * e1[1] + w * e1[2]
    d2 = u * e2[0] + v * e2[1] + w * e2[2]
    return np.arccos(np.clip(ds, -1.0, 1.0)), np.mod(np.arctan2(d2, d1), 2 * math.pi)


# -- selecting what is written ---------------------------------------------------------------
def _is_table(ds: Any) -> bool:
    return "theta_i" in ds.dims


def _pick_source(ds: Any, source_index: int | None) -> Any:
    if not _is_table(ds):
        return ds
    n = ds.sizes["source_ratio"]
    if source_index is None:
        if n != 1:
            raise ScatterkitValueError(
                f"the table holds {n} source sizes; choose one with source_index (0..{n - 1}); "
                "a Zemax file holds one scatter distribution per incidence")
        source_index = 0
    if not 0 <= source_index < n:
        raise ScatterkitValueError(f"source_index must lie in 0..{n - 1}, got {source_index}")
    return ds.isel(source_ratio=source_index)


def _channel(ds: Any, wavelength_m: float | None) -> tuple[np.ndarray, np.ndarray, str]:
    """(brdf (n_aoi, v, u), tis (n_aoi,), description) for one spectral channel."""
    if "v" not in ds.dims or "u" not in ds.dims:
        raise ScatterkitValueError(
            "this lobe lists explicit directions; the Zemax export needs a lobe on the "
            "direction-cosine grid (scatterkit brdf without --directions)")
    u = ds.u.values
    v = ds.v.values
    du, dv = float(u[1] - u[0]), float(v[1] - v[0])
    if wavelength_m is None:
        lum = ds.brdf_luminance.values.astype(float)
        lum = lum if _is_table(ds) else lum[None]
        tis = np.nansum(lum, axis=(-2, -1)) * du * dv
        label = "luminance-weighted BRDF (CIE Y) under " + str(
            ds.brdf_luminance.attrs.get("illuminant", ds.attrs.get("spectrum", "the source")))
        return lum, tis, label
    wl = ds.wavelength.values
    lam = float(wavelength_m)
    if not wl.min() * (1 - 1e-9) <= lam <= wl.max() * (1 + 1e-9):
        raise ScatterkitValueError(
            f"wavelength {lam * 1e9:.4g} nm is outside the data ({wl.min() * 1e9:.4g}-"
            f"{wl.max() * 1e9:.4g} nm)")
    brdf = ds.brdf.values.astype(float)
    albedo = ds.albedo.values.astype(float)
    if not _is_table(ds):
        brdf, albedo = brdf[None], albedo[None]
    j = int(np.clip(np.searchsorted(wl, lam), 1, max(wl.size - 1, 1)))
    if wl.size == 1:
        return brdf[:, 0], albedo[:, 0], f"BRDF at {wl[0] * 1e9:.6g} nm"
    t = float(np.clip((lam - wl[j - 1]) / (wl[j] - wl[j - 1]), 0.0, 1.0))
    out = (1 - t) * brdf[:, j - 1] + t * brdf[:, j]
    tis = (1 - t) * albedo[:, j - 1] + t * albedo[:, j]
    return out, tis, f"BRDF at {lam * 1e9:.6g} nm (linear between the nearest bins)"


def _sample(grid: np.ndarray, u: np.ndarray, v: np.ndarray, uq: np.ndarray,
            vq: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a (v, u) grid; NaN and outside -> 0."""
    from scipy.interpolate import RegularGridInterpolator

    interp = RegularGridInterpolator((v, u), np.nan_to_num(grid, nan=0.0), method="linear",
                                     bounds_error=False, fill_value=0.0)
    return interp(np.stack([vq.ravel(), uq.ravel()], axis=-1)).reshape(uq.shape)


def _atomic_text(path: str | os.PathLike, text: str) -> None:
    from .output import atomic_write, write_bytes

    atomic_write(Path(path), lambda fh: write_bytes(fh, text.encode("ascii")))


# -- Zemax -----------------------------------------------------------------------------------
def write_zemax(
    ds: Any,
    path: str | os.PathLike,
    *,
    wavelength_m: float | None = None,
    source_index: int | None = None,
    radial_deg: Any = None,
    azimuth_deg: Any = None,
) -> dict:
    """Write a lobe or a table as a Zemax tabular BSDF file (ASCII, Monochrome, BRDF).

    Parameters
    ----------
    ds : xarray.Dataset
        A lobe (:func:`scatterkit.brdf`) or a table (:func:`scatterkit.tables.brdf_table`).
    path : path
        Output file (``.bsdf``), written atomically.
    wavelength_m : float, optional
        Write the BRDF at this wavelength (metres); default: the luminance-weighted BRDF.
    source_index : int, optional
        Which source size of a table (index along ``source_ratio``).
    radial_deg, azimuth_deg : array_like, optional
        Scatter angles, degrees (defaults :func:`default_radial_deg`, 0-350 in 10).

    Returns
    -------
    dict
        ``aoi_deg``, ``radial_deg``, ``azimuth_deg``, ``tis`` and ``data``
        (n_aoi, n_azimuth, n_radial) as written.
    """
    ds = _pick_source(ds, source_index)
    aoi = np.atleast_1d(ds.theta_i.values if _is_table(ds) else ds.attrs["theta_i_rad"])
    phi_i = float(ds.attrs.get("phi_i_rad", 0.0))
    grids, tis, label = _channel(ds, wavelength_m)
    aoi_deg = np.degrees(aoi.astype(float))
    rad = np.asarray(default_radial_deg(float(aoi_deg.max())) if radial_deg is None
                     else radial_deg, dtype=float)
    az = np.asarray(DEFAULT_AZIMUTH_DEG if azimuth_deg is None else azimuth_deg, dtype=float)
    aa, rr = np.meshgrid(np.radians(az), np.radians(rad), indexing="ij")
    u, v = ds.u.values, ds.v.values
    data = np.empty((aoi.size, az.size, rad.size))
    for k, theta in enumerate(aoi):
        uq, vq, wq = zemax_to_direction(float(theta), rr, aa, phi_i_rad=phi_i)
        vals = _sample(grids[k], u, v, uq, vq)
        data[k] = np.where(wq > 0, vals, 0.0)
    out = io.StringIO()
    out.write("# scatterkit: coherence-dependent BRDF (Steinberg & Yan 2021, Eqs. 42-44)\n")
    out.write(f"# content: {label}; natural (unpolarised) incident light, "
              "polarisation-blind detection; 1/sr\n")
    out.write(f"# map azimuth of the plane of incidence phi_i = {math.degrees(phi_i):.6g} deg\n")
    if _is_table(ds):
        out.write(f"# source radius / distance rho/s = {float(ds.source_ratio):.6g}\n")
    elif "source_radius_m" in ds.attrs:
        out.write(f"# source radius {ds.attrs['source_radius_m']:.6g} m at distance "
                  f"{ds.attrs['source_distance_m']:.6g} m\n")
    out.write("# unresolved directions and directions below the horizon are written as 0\n")
    out.write("Source  Measured\nSymmetry  Asymmetrical\nSpectralContent  Monochrome\n"
              "ScatterType  BRDF\nSampleRotation  1\n0\n")
    for name, values in (("AngleOfIncidence", aoi_deg), ("ScatterAzimuth", az),
                         ("ScatterRadial", rad)):
        out.write(f"{name}  {values.size}\n")
        out.write("\t".join(f"{x:.6g}" for x in values) + "\n")
    out.write("\nMonochrome\nDataBegin\n")
    for k in range(aoi.size):
        out.write(f"TIS  {tis[k]:.6e}\n")
        for row in data[k]:
            out.write("\t".join(f"{x:.6e}" for x in row) + "\n")
    out.write("DataEnd\n")
    _atomic_text(path, out.getvalue())
    return {"aoi_deg": aoi_deg, "radial_deg": rad, "azimuth_deg": az, "tis": np.asarray(tis),
            "data": data}


def read_zemax(path: str | os.PathLike) -> dict:
    """Read a Zemax tabular BSDF file (written from the format's specification).

    Returns
    -------
    dict
        ``source``, ``symmetry``, ``spectral_content``, ``scatter_type``, ``comments`` (list),
        ``sample_rotation``, ``aoi_deg``, ``azimuth_deg``, ``radial_deg`` (1-D arrays) and
        ``blocks``: {indicator: {"tis": (n_rot, n_aoi), "data": (n_rot, n_aoi, n_az, n_rad)}}.

    Raises
    ------
    ScatterkitValueError
        If the file does not follow the format (the message names the line).
    """
    comments: list[str] = []
    tokens: list[tuple[int, str]] = []
    with open(path, encoding="ascii") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.lstrip().startswith("#"):
                comments.append(line.strip()[1:].strip())
                continue
            tokens.extend((lineno, t) for t in line.split())
    pos = 0

    def take() -> tuple[int, str]:
        nonlocal pos
        if pos >= len(tokens):
            raise ScatterkitValueError(f"{path}: the file ends early")
        pos += 1
        return tokens[pos - 1]

    def expect(word: str) -> None:
        lineno, tok = take()
        if tok.lower() != word.lower():
            raise ScatterkitValueError(f"{path}, line {lineno}: expected {word!r}, got {tok!r}")

    def numbers(n: int) -> np.ndarray:
        out = np.empty(n)
        for k in range(n):
            lineno, tok = take()
            try:
                out[k] = float(tok)
            except ValueError:
                raise ScatterkitValueError(
                    f"{path}, line {lineno}: expected a number, got {tok!r}") from None
        return out

    header = {}
    for key in ("Source", "Symmetry", "SpectralContent", "ScatterType"):
        expect(key)
        header[key] = take()[1]
    axes = {}
    for key in ("SampleRotation", "AngleOfIncidence", "ScatterAzimuth", "ScatterRadial"):
        expect(key)
        axes[key] = numbers(int(numbers(1)[0]))
    n_rot, n_aoi = axes["SampleRotation"].size, axes["AngleOfIncidence"].size
    n_az, n_rad = axes["ScatterAzimuth"].size, axes["ScatterRadial"].size
    blocks = {}
    while pos < len(tokens):
        indicator = take()[1]
        expect("DataBegin")
        tis = np.empty((n_rot, n_aoi))
        data = np.empty((n_rot, n_aoi, n_az, n_rad))
        for r in range(n_rot):
            for k in range(n_aoi):
                expect("TIS")
                tis[r, k] = numbers(1)[0]
                data[r, k] = numbers(n_az * n_rad).reshape(n_az, n_rad)
        expect("DataEnd")
        blocks[indicator] = {"tis": tis, "data": data}
    if not blocks:
        raise ScatterkitValueError(f"{path}: no data block (DataBegin ... DataEnd)")
    return {"source": header["Source"], "symmetry": header["Symmetry"],
            "spectral_content": header["SpectralContent"],
            "scatter_type": header["ScatterType"], "comments": comments,
            "sample_rotation": axes["SampleRotation"], "aoi_deg": axes["AngleOfIncidence"],
            "azimuth_deg": axes["ScatterAzimuth"], "radial_deg": axes["ScatterRadial"],
            "blocks": blocks}


# -- CSV -------------------------------------------------------------------------------------
CSV_COLUMNS_LOBE = ("wavelength_m", "u", "v", "theta_o_deg", "phi_o_deg", "brdf_per_sr")
CSV_COLUMNS_TABLE = ("theta_i_deg", "source_ratio", *CSV_COLUMNS_LOBE)


def write_csv(ds: Any, path: str | os.PathLike, *, progress: Any = None) -> int:
    """Write a lobe, a table or a flatland result as CSV, one row per direction and wavelength.

    Parameters
    ----------
    ds : xarray.Dataset
        A lobe or table on the direction grid, or a flatland result (``theta_o``).
    path : path
        Output file, written atomically.
    progress : callable, optional
        ``progress(done, total)`` after each block (incidence and source) of rows.

    Returns
    -------
    int
        Number of data rows.
    """
    if "theta_o" in ds.dims:
        return _write_flatland_csv(ds, path)
    if "v" not in ds.dims:
        raise ScatterkitValueError("CSV export needs a lobe or table on the direction grid")
    u, v = ds.u.values, ds.v.values
    uu, vv = np.meshgrid(u, v)
    prop = (uu * uu + vv * vv) < 1.0
    up, vp = uu[prop], vv[prop]
    theta_o = np.degrees(np.arcsin(np.sqrt(up * up + vp * vp)))
    phi_o = np.degrees(np.arctan2(vp, up))
    wl = ds.wavelength.values
    table = _is_table(ds)
    out = io.StringIO()
    out.write("# scatterkit BRDF export: natural (unpolarised) incident light, "
              "polarisation-blind detection\n")
    out.write("# units: wavelength m, direction cosines u: e_x, v: e_y (map frame), angles deg, "
              "BRDF 1/sr; nan = not resolvable by the surface pitch\n")
    out.write(f"# phi_i_deg = {math.degrees(float(ds.attrs.get('phi_i_rad', 0.0))):.9g}\n")
    if not table:
        out.write(f"# theta_i_deg = {math.degrees(float(ds.attrs['theta_i_rad'])):.9g}\n")
    out.write(",".join(CSV_COLUMNS_TABLE if table else CSV_COLUMNS_LOBE) + "\n")
    brdf = ds.brdf.values
    if not table:
        brdf = brdf[None, None]
        thetas, ratios = [math.nan], [math.nan]
    else:
        thetas, ratios = ds.theta_i.values, ds.source_ratio.values
    n = 0
    blocks = len(thetas) * len(ratios)
    for i, th in enumerate(thetas):
        for j, rs in enumerate(ratios):
            if progress is not None:
                progress(i * len(ratios) + j, blocks)
            for k, lam in enumerate(wl):
                vals = brdf[i, j, k][prop]
                cols = [np.full(vals.size, lam), up, vp, theta_o, phi_o, vals]
                if table:
                    cols = [np.full(vals.size, math.degrees(th)), np.full(vals.size, rs), *cols]
                np.savetxt(out, np.column_stack(cols), fmt="%.9g", delimiter=",")
                n += vals.size
    _atomic_text(path, out.getvalue())
    if progress is not None:
        progress(blocks, blocks)
    return n


#: Columns of the CSV export of a flatland result.
CSV_COLUMNS_FLATLAND = ("wavelength_m", "theta_o_deg", "brdf_per_rad")


def _write_flatland_csv(ds: Any, path: str | os.PathLike) -> int:
    """A flatland curve (``brdf`` or ``brdf_method``/``brdf_ground_truth``, 1/rad) as CSV."""
    names = [v for v in ("brdf", "brdf_method", "brdf_ground_truth") if v in ds.data_vars]
    if not names:
        raise ScatterkitValueError("CSV export of a flatland result needs its 'brdf' curve")
    theta = np.degrees(ds.theta_o.values.astype(float))
    wl = ds.wavelength.values.astype(float)
    out = io.StringIO()
    out.write("# scatterkit flatland BRDF export (x-z plane of incidence, s-polarised)\n")
    out.write("# units: wavelength m, signed outgoing angle theta_o deg (mirror direction at "
              "-theta_i), BRDF 1/rad\n")
    out.write(f"# theta_i_deg = {math.degrees(float(ds.attrs.get('theta_i_rad', 0.0))):.9g}\n")
    cols = ["wavelength_m", "theta_o_deg"] + (
        ["brdf_per_rad"] if names == ["brdf"] else [f"{v}_per_rad" for v in names])
    out.write(",".join(cols) + "\n")
    for k, lam in enumerate(wl):
        values = [ds[v].values[k].astype(float) for v in names]
        np.savetxt(out, np.column_stack([np.full(theta.size, lam), theta, *values]),
                   fmt="%.9g", delimiter=",")
    _atomic_text(path, out.getvalue())
    return int(wl.size * theta.size)


def read_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`write_csv`: {column name: (n,) array} plus ``"meta"``."""
    meta = {}
    with open(path, encoding="ascii") as fh:
        line = fh.readline()
        while line.startswith("#"):
            key, _, value = line[1:].partition("=")
            try:
                meta[key.strip()] = float(value)
            except ValueError:
                pass  # a comment, not a "# name = number" line
            line = fh.readline()
        names = line.strip().split(",")
        values = np.loadtxt(fh, delimiter=",", ndmin=2)
    if values.shape[1] != len(names):
        raise ScatterkitValueError(f"{path}: {values.shape[1]} columns, header names {names}")
    out: dict[str, Any] = {name: values[:, k] for k, name in enumerate(names)}
    out["meta"] = meta
    return out
