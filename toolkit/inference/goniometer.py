"""Goniometer scans of a computed lobe: scan directions, detector aperture, engine values.

A goniometer measures at directions of its own choosing, not at the samples of a direction
grid: an in-plane scan with a step in degrees (finer near the mirror direction, where the lobe
changes fastest), or an explicit list of angles; each reading averages the BRDF over the
detector's acceptance cone. :func:`scan_lobe` turns a lobe of :func:`scatterkit.brdf` into such
a noise-free :class:`~scatterkit.inference.data.MeasuredLobe`:

- with the surface at hand, the lobe engine itself is evaluated at the scan directions (with
  the lobe's source, band, material and settings, checked against the lobe at a few of its own
  grid samples), at quadrature nodes over each aperture; the engine's error bound
  (``brdf_rel_error``) comes along where the engine writes one, and otherwise the engine's
  values are compared with the forward model of the fit (an independent evaluation at the same
  directions) and that difference is recorded as the values' ``rel_error``;
- without it, the lobe grid is interpolated (cubic in the logarithm of the BRDF); the
  difference between the cubic and linear interpolants is recorded as the error.

Aperture quadrature: the cone of half-angle :math:`a` about a direction projects on the
direction-cosine plane onto an ellipse of semi-axes :math:`a\\cos\\theta` and :math:`a`; the
reading is the mean of the BRDF over it (uniform in direction cosines, since
:math:`\\cos\\theta\\,d\\Omega = d^2e_\\perp`), taken with a Gauss-Legendre rule in the squared
radius and equal angles, and its error estimated against the rule of half the order.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from scatterkit.errors import ScatterkitValueError, ScatterkitWarning

from .data import MeasuredLobe, _lobe_band, lobe_metadata, lobe_rel_error

__all__ = [
    "SurfaceMismatchError",
    "aperture_nodes",
    "check_lobe_surface",
    "in_plane_angles",
    "lobe_half_width",
    "scan_directions",
    "scan_lobe",
]


def lobe_half_width(ds: Any) -> float:
    """Half width at half maximum of the lobe along the plane of incidence (direction cosines).

    Measured on the lobe grid through its brightest sample (linear interpolation of the
    crossing), at least half a grid step.
    """
    _, _, band = _lobe_band(ds)
    if "direction" in ds.brdf.dims:
        raise ScatterkitValueError("the lobe holds explicit directions, not a grid: give the "
                                   "scan step (step_deg)")
    u = np.asarray(ds.u.values, float)
    v = np.asarray(ds.v.values, float)
    img = band.reshape(v.size, u.size)
    finite = np.isfinite(img)
    if not finite.any():
        raise ScatterkitValueError("the lobe has no finite value")
    iy, ix = np.unravel_index(int(np.nanargmax(np.where(finite, img, -np.inf))), img.shape)
    phi = float(ds.attrs.get("phi_i_rad", 0.0))
    row = img[iy] if abs(math.cos(phi)) >= abs(math.sin(phi)) else img[:, ix]
    axis = u if abs(math.cos(phi)) >= abs(math.sin(phi)) else v
    i0 = ix if axis is u else iy
    half = 0.5 * row[i0]
    step = float(abs(axis[1] - axis[0]))
    widths = []
    for direction in (1, -1):
        i = i0
        while 0 <= i + direction < row.size and np.isfinite(row[i + direction]) and (
                row[i + direction] > half):
            i += direction
        j = i + direction
        if 0 <= j < row.size and np.isfinite(row[j]):
            t = (row[i] - half) / max(row[i] - row[j], 1e-300)
            widths.append(abs(axis[i] - axis[i0]) + t * step)
        else:
            widths.append(abs(axis[i] - axis[i0]) + step)
    return max(0.5 * step, float(np.mean(widths)))


def in_plane_angles(theta_i_deg: float, *, step_deg: float, fine_range_deg: float,
                    max_step_deg: float = 2.0, growth: float = 1.3,
                    theta_max_deg: float = 85.0) -> np.ndarray:
    """Signed in-plane scan angles, finer near the mirror direction.

    The signed angle :math:`\\theta_s` runs in the plane of incidence, positive on the side of
    the mirror direction (:math:`\\theta_s = \\theta_i`) and negative toward the source. The
    step is ``step_deg`` within ``fine_range_deg`` of the mirror and then grows geometrically by
    ``growth`` per point up to ``max_step_deg``.

    Returns
    -------
    ndarray of float
        Sorted angles in degrees, inside ``(-theta_max_deg, theta_max_deg)``.
    """
    if not (step_deg > 0 and max_step_deg >= step_deg and growth >= 1 and fine_range_deg >= 0
            and 0 < theta_max_deg < 90):
        raise ScatterkitValueError(
            "in-plane scan: need step > 0, max step >= step, growth >= 1, fine range >= 0 "
            f"and 0 < theta max < 90 deg (got {step_deg}, {max_step_deg}, {growth}, "
            f"{fine_range_deg}, {theta_max_deg})")
    n_max = 200_000
    out = [float(theta_i_deg)]
    for sign in (1.0, -1.0):
        x, h = 0.0, float(step_deg)
        while len(out) < n_max:
            if x + h > fine_range_deg:
                h = min(max_step_deg, h * growth)
            x += h
            t = theta_i_deg + sign * x
            if abs(t) >= theta_max_deg:
                break
            out.append(t)
    if len(out) >= n_max:
        raise ScatterkitValueError(f"the in-plane scan would have more than {n_max} points")
    return np.array(sorted(out))


def scan_directions(theta_s_deg: Any, phi_i_rad: float, phi_s_deg: Any = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Direction cosines of scan angles.

    ``theta_s_deg`` alone: signed angles in the plane of incidence (positive toward the mirror
    direction, azimuth ``phi_i + 180``). With ``phi_s_deg`` (one value or one per angle):
    ``theta_s`` (>= 0) and azimuths from the map's +x axis, degrees.
    """
    th = np.atleast_1d(np.asarray(theta_s_deg, dtype=float))
    if phi_s_deg is None:
        ph = np.where(th >= 0, math.degrees(phi_i_rad) + 180.0, math.degrees(phi_i_rad))
        th = np.abs(th)
    else:
        ph = np.broadcast_to(np.asarray(phi_s_deg, dtype=float), th.shape)
        if np.any(th < 0):
            raise ScatterkitValueError("with explicit azimuths, theta_s must be >= 0")
    if np.any(~np.isfinite(th)) or np.any(th >= 90):
        raise ScatterkitValueError("scan angles must lie in the hemisphere (|theta_s| < 90)")
    t, p = np.radians(th), np.radians(ph)
    return np.sin(t) * np.cos(p), np.sin(t) * np.sin(p)


def aperture_nodes(u: np.ndarray, v: np.ndarray, half_angle_rad: float, *, n_rings: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quadrature nodes over each detector aperture, in direction cosines.

    Returns ``(uq, vq, w)`` of shape (n_dir, n_nodes): Gauss-Legendre in the squared radius
    (``n_rings``), ``4 n_rings`` equal angles, over the ellipse of semi-axes ``a cos theta``
    (radial) and ``a`` (azimuthal); weights sum to 1 per direction.
    """
    x, wx = np.polynomial.legendre.leggauss(n_rings)
    r = np.sqrt(0.5 * (x + 1.0))  # Gauss-Legendre in r^2 on [0, 1]
    n_ang = 4 * n_rings
    psi = (np.arange(n_ang) + 0.5) * 2 * math.pi / n_ang
    rr, pp = np.meshgrid(r, psi, indexing="ij")
    w = (np.repeat(wx / 2.0, n_ang) / n_ang)
    s = math.sin(half_angle_rad)
    ez = np.sqrt(np.clip(1.0 - u * u - v * v, 0.0, None))
    phi = np.arctan2(v, u)
    er = np.stack([np.cos(phi), np.sin(phi)])  # radial unit vector of each direction
    ep = np.stack([-np.sin(phi), np.cos(phi)])
    a = (s * ez)[:, None] * (rr * np.cos(pp)).ravel()[None, :]
    b = s * (rr * np.sin(pp)).ravel()[None, :]
    uq = u[:, None] + a * er[0][:, None] + b * ep[0][:, None]
    vq = v[:, None] + a * er[1][:, None] + b * ep[1][:, None]
    if np.any(uq * uq + vq * vq >= 1.0):
        raise ScatterkitValueError("a detector aperture reaches past the horizon; scan "
                                   "closer to the normal or use a smaller aperture")
    return uq, vq, np.broadcast_to(w, uq.shape)


def _rings_for(half_angle_rad: float, width: float) -> int:
    """Rings of the aperture rule: the lobe's half width spanned by about three of them."""
    return int(min(24, max(4, math.ceil(3.0 * math.sin(half_angle_rad) / max(width, 1e-9)))))


def scan_lobe(
    ds: Any,
    *,
    u: np.ndarray,
    v: np.ndarray,
    aperture_sr: float = 0.0,
    surface: Any = None,
    name: str = "",
    threshold: float = 0.0,
) -> MeasuredLobe:
    """Noise-free goniometer readings of a lobe at given directions (module docstring).

    Parameters
    ----------
    ds : xarray.Dataset
        A lobe of :func:`scatterkit.brdf` (gridded; with a surface, explicit directions work
        too).
    u, v : (n,) ndarray
        Scan directions, direction cosines in the map frame.
    aperture_sr : float
        Detector acceptance solid angle, sr (0: a point detector).
    surface : HeightMap, optional
        The lobe's surface (as it was given to the engine): the readings are then computed by
        the engine at the scan directions, and their error measured (module docstring).
    name : str
        Label.
    threshold : float
        Drop the readings below this fraction of the largest (0 keeps all).

    Returns
    -------
    MeasuredLobe
        Calibrated, with ``rel_error`` (band level) and the lobe's provenance in metadata
        (``values_from``: ``engine`` or ``interpolated``).
    """
    u = np.asarray(u, float).ravel()
    v = np.asarray(v, float).ravel()
    theta_i = float(ds.attrs["theta_i_rad"])
    phi_i = float(ds.attrs.get("phi_i_rad", 0.0))
    wl, w, _ = _lobe_band(ds)
    half = math.acos(1.0 - aperture_sr / (2 * math.pi)) if aperture_sr > 0 else 0.0
    width = lobe_half_width(ds) if "direction" not in ds.brdf.dims else 1e-3
    if half > 0:
        n_rings = _rings_for(half, width)
        uq, vq, wq = aperture_nodes(u, v, half, n_rings=n_rings)
        uc, vc, wc = aperture_nodes(u, v, half, n_rings=max(2, n_rings // 2))
    else:
        uq, vq, wq = u[:, None], v[:, None], np.ones((u.size, 1))
        uc = vc = wc = None
    meta = lobe_metadata(ds)
    if surface is not None:
        values, rel = _engine_values(ds, surface, u, v, aperture_sr, uq, vq, wq, uc, vc, wc, w)
        meta["values_from"] = "engine"
    else:
        values, rel = _interpolated_values(ds, uq, vq, wq, uc, vc, wc)
        meta["values_from"] = "interpolated"
    ok = np.isfinite(values) & (values > 0)
    if threshold > 0:
        ok &= values >= threshold * np.nanmax(values)
    if not ok.all():
        meta["dropped_directions"] = int((~ok).sum())
    return MeasuredLobe(theta_i_rad=theta_i, phi_i_rad=phi_i, u=u[ok], v=v[ok],
                        value=values[ok], sigma=None, wavelengths_m=wl, spectral_weights=w,
                        calibrated=True, name=name, metadata=meta, rel_error=rel[ok],
                        aperture_sr=aperture_sr)


def _lobe_source(ds: Any) -> tuple[Any, Any]:
    """The NaturalSource and Material of a lobe Dataset."""
    from scatterkit.materials import Material
    from scatterkit.source import NaturalSource

    a = ds.attrs
    src = NaturalSource(float(a["source_radius_m"]), float(a["source_distance_m"]),
                        theta_i_rad=float(a["theta_i_rad"]), phi_i_rad=float(a.get(
                            "phi_i_rad", 0.0)), spectrum=a.get("spectrum") or None,
                        kernel=str(a.get("source_kernel", "ball")))
    wl = np.asarray(ds.wavelength.values, float)
    n, k = np.asarray(ds.n.values, float), np.asarray(ds.kappa.values, float)
    mat = (Material.constant(complex(n[0], k[0]), name=str(a.get("material", "")))
           if wl.size == 1 else Material.from_table(wl, n, k, name=str(a.get("material", ""))))
    return src, mat


def _engine(ds: Any, surface: Any, uq: np.ndarray, vq: np.ndarray) -> tuple[np.ndarray, Any]:
    """The engine's per-wavelength BRDF (n_wl, n) at directions, with the lobe's settings."""
    from scatterkit.lobe import brdf

    a = ds.attrs
    src, mat = _lobe_source(ds)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the lobe's own warnings were shown when it was made
        out = brdf(surface, src, material=mat,
                   wavelengths=np.asarray(ds.wavelength.values, float), directions=(uq, vq),
                   model=str(a.get("model", "rr")), window=str(a.get("window", "hann")),
                   rtol=float(a.get("rtol", 0.01)), method=str(a.get("method", "levels")),
                   refine=int(a.get("refine", 1)) or None,
                   # a lobe without these attributes predates them: Church's factor, far field
                   polarization=str(a.get("polarization_treatment", "church")),
                   curvature=str(a.get("curvature", "off")))
    return np.asarray(out.brdf.values, float), out


def _engine_values(ds: Any, surface: Any, u: np.ndarray, v: np.ndarray, aperture_sr: float,
                   uq: np.ndarray, vq: np.ndarray, wq: np.ndarray, uc: Any, vc: Any, wc: Any,
                   w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Band readings from the engine over the aperture nodes, and their relative error."""
    n_dir, n_q = uq.shape
    # a few of the lobe's own grid samples check that this is the lobe's surface and settings
    check_u, check_v, check_ref, check_tol = _grid_check_points(ds)
    all_u = np.concatenate([uq.ravel(), check_u])
    all_v = np.concatenate([vq.ravel(), check_v])
    f, out = _engine(ds, surface, all_u, all_v)
    band_all = w @ f
    got = band_all[n_dir * n_q:]
    _check_reproduction(got, check_ref, check_tol)
    f = f[:, : n_dir * n_q]
    band = (band_all[: n_dir * n_q].reshape(n_dir, n_q) * wq).sum(1)
    rel_sq = np.zeros(n_dir)
    if "brdf_rel_error" in out:
        e = np.nan_to_num(np.asarray(out.brdf_rel_error.values, float)[:, : n_dir * n_q])
        err = (w @ np.abs(e * f)).reshape(n_dir, n_q)
        rel_sq += ((err * wq).sum(1) / np.abs(band)) ** 2
    else:  # only where the engine has a value (the rest is dropped)
        ok = np.isfinite(band) & (band > 0)
        rel_sq[ok] += _engine_vs_forward_model(ds, surface, u[ok], v[ok], band[ok],
                                               aperture_sr) ** 2
    if uc is not None:
        fc, _ = _engine(ds, surface, uc.ravel(), vc.ravel())
        coarse = ((w @ fc).reshape(uc.shape) * wc).sum(1)
        rel_sq += (np.abs(band - coarse) / np.abs(band)) ** 2
    return band, np.sqrt(rel_sq)


class SurfaceMismatchError(ScatterkitValueError):
    """The surface given for a lobe does not reproduce the lobe's own values."""


def _check_reproduction(got: np.ndarray, ref: np.ndarray, rtol: np.ndarray) -> None:
    if ref.size and not np.all(np.abs(got - ref) <= rtol * np.abs(ref)):
        raise SurfaceMismatchError(
            "the surface does not reproduce the lobe at its own samples (relative difference "
            f"up to {np.max(np.abs(got / ref - 1)):.2g}): give the surface exactly as it went "
            "into 'scatterkit brdf' (same file and pre-processing)")


def check_lobe_surface(ds: Any, surface: Any) -> None:
    """Raise :class:`SurfaceMismatchError` unless the engine reproduces the lobe with this
    surface at a few of the lobe's own samples (to 1e-4 plus twice the lobe's own error
    estimate there)."""
    u, v, ref, tol = _grid_check_points(ds)
    f, _ = _engine(ds, surface, u, v)
    _, w, _ = _lobe_band(ds)
    _check_reproduction(w @ f, ref, tol)


def _grid_check_points(ds: Any, n: int = 4
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Up to n grid samples of the lobe (the brightest and a few down its flank, no dimmer
    than 1e-6 of the peak, where the engine's round-off floors do not decide the value), with
    the relative tolerance of a reproduction: 1e-4 plus twice the lobe's own error estimate
    (``brdf_rel_error``; the values at other directions are computed by another rule and may
    differ by both estimates)."""
    _, _, band = _lobe_band(ds)
    if "direction" in ds.brdf.dims:
        u = np.asarray(ds.u.values, float)
        v = np.asarray(ds.v.values, float)
    else:
        uu, vv = np.meshgrid(np.asarray(ds.u.values, float), np.asarray(ds.v.values, float))
        u, v = uu.ravel(), vv.ravel()
    good = np.isfinite(band) & (band > 0)
    if not good.any():
        return np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0)
    ok = np.flatnonzero(good & (band >= 1e-6 * np.max(band[good])))
    order = ok[np.argsort(band[ok])[::-1]]
    pick = order[np.unique(np.round(np.geomspace(1, max(order.size, 1), n)).astype(int) - 1)]
    rel = lobe_rel_error(ds, pick)
    rel = np.zeros(pick.size) if rel is None else np.nan_to_num(rel, nan=0.0)
    return u[pick], v[pick], band[pick], 1e-4 + 2.0 * rel


def _engine_vs_forward_model(ds: Any, surface: Any, u: np.ndarray, v: np.ndarray,
                             band: np.ndarray, aperture_sr: float = 0.0) -> np.ndarray:
    """|engine - forward model| / engine at the scan readings (the engine has no error bound).

    The forward model of the fit evaluates Eq. 44 at the directions themselves (no grid; the
    aperture in lag space), to about 1e-5 of the exact route; so this is the error of the
    readings (the engine's, and that of the aperture quadrature) at these directions.
    """
    from .forward import ForwardModel

    a = ds.attrs
    wl, w, _ = _lobe_band(ds)
    _, mat = _lobe_source(ds)
    ratio = float(a["source_radius_m"]) / float(a["source_distance_m"])
    if u.size < 5:
        return np.zeros(u.size)
    pts = MeasuredLobe(theta_i_rad=float(a["theta_i_rad"]), phi_i_rad=float(a.get(
        "phi_i_rad", 0.0)), u=u, v=v, value=np.ones(u.size), sigma=None, wavelengths_m=wl,
        spectral_weights=w, aperture_sr=aperture_sr)
    model = ForwardModel.build(surface, pts, material=mat, u_max=max(2 * ratio, 1e-3),
                               window=str(a.get("window", "hann")),
                               rtol=float(a.get("rtol", 0.01)),
                               kernel=str(a.get("source_kernel", "ball")),
                               model=str(a.get("model", "rr")), bin_fraction=0.01)
    fm = model.band([ratio], tier=0)[0]
    return np.abs(band - fm) / np.abs(band)


def _interpolated_values(ds: Any, uq: np.ndarray, vq: np.ndarray, wq: np.ndarray, uc: Any,
                         vc: Any, wc: Any) -> tuple[np.ndarray, np.ndarray]:
    """Band readings interpolated from the lobe grid (cubic spline in log BRDF), with an error.

    The error is a third of the largest difference between the cubic interpolant of the grid
    and those of its four half-resolution sub-grids (a cubic spline's error falls 16-fold per
    halving where the lobe is resolved, so this is ~5 times the Richardson estimate), taken at
    the reading and a quarter grid step to each side in u and v (at the reading alone, a sign
    change of the difference there hid the error: 1 of 41 readings of the test's speckled lobe
    exceeded it by 9 %). Measured on a speckled lobe against the engine at the same directions,
    it bounds the interpolation error at every direction once the grid resolves the speckle
    (median estimate / error 12; median estimate 0.047), and at 85 % when it samples it
    critically, where the estimate itself is large and a warning says so.
    """
    from scipy.ndimage import map_coordinates

    if "direction" in ds.brdf.dims:
        raise ScatterkitValueError("a lobe at explicit directions cannot be interpolated; "
                                   "give the surface")
    _, _, band = _lobe_band(ds)
    u = np.asarray(ds.u.values, float)
    v = np.asarray(ds.v.values, float)
    img = band.reshape(v.size, u.size)
    good = np.isfinite(img) & (img > 0)
    if not good.any():
        raise ScatterkitValueError("the lobe has no positive value")
    log_img = np.where(good, np.log(np.where(good, img, 1.0)), 0.0)
    log_img = np.where(good, log_img, log_img[good].min())
    du, dv = u[1] - u[0], v[1] - v[0]

    def at(grid: np.ndarray, u0: float, v0: float, h: float, uu: np.ndarray, vv: np.ndarray
           ) -> np.ndarray:
        py = (vv.ravel() - v0) / (h * dv)
        px = (uu.ravel() - u0) / (h * du)
        return np.exp(map_coordinates(grid, [py, px], order=3, mode="nearest")
                      ).reshape(uu.shape)

    full = at(log_img, u[0], v[0], 1, uq, vq)
    value = (full * wq).sum(1)
    rel = np.zeros(value.size)
    # the difference is taken at the reading and a quarter grid step to each side: where it
    # changes sign at the reading, its size nearby still counts
    for su, sv in ((0.0, 0.0), (0.25 * du, 0.0), (-0.25 * du, 0.0), (0.0, 0.25 * dv),
                   (0.0, -0.25 * dv)):
        here = value if su == sv == 0.0 else (at(log_img, u[0], v[0], 1, uq + su, vq + sv)
                                              * wq).sum(1)
        for oy in (0, 1):
            for ox in (0, 1):
                half = (at(log_img[oy::2, ox::2], u[ox], v[oy], 2, uq + su, vq + sv)
                        * wq).sum(1)
                rel = np.maximum(rel, np.abs(half - here) / np.abs(value) / 3.0)
    if uc is not None:
        coarse = (at(log_img, u[0], v[0], 1, uc, vc) * wc).sum(1)
        rel = np.hypot(rel, np.abs(value - coarse) / np.abs(value))
    if "brdf_rel_error" in ds:
        _, _, err = _lobe_band(ds.assign(brdf=ds.brdf * ds.brdf_rel_error.fillna(0)))
        rel_img = np.nan_to_num(np.abs(err) / np.abs(band)).reshape(v.size, u.size)
        py = (vq.ravel() - v[0]) / dv
        px = (uq.ravel() - u[0]) / du
        e = map_coordinates(rel_img, [py, px], order=1, mode="nearest")
        rel = np.hypot(rel, (e.reshape(uq.shape) * wq).sum(1))
    _warn_if_undersampled(rel, value)
    return value, rel


def _warn_if_undersampled(rel: np.ndarray, values: np.ndarray) -> None:
    """Warn when the estimated interpolation error of the bright readings (above 1e-3 of the
    peak) has a median above 10 %: the grid does not resolve the lobe there."""
    bright = values > 1e-3 * np.max(values)
    if bright.any() and float(np.median(rel[bright])) > 0.1:
        warnings.warn(
            "the lobe grid is coarse for interpolation at the scan directions (estimated "
            f"error {np.median(rel[bright]):.2g} at the median reading): give the surface "
            "(--surface) for the engine's values at the scan directions, or compute the lobe "
            "at a higher --resolution", ScatterkitWarning, stacklevel=4)


def find_lobe_surface(ds: Any, lobe_path: str | Path) -> Path | None:
    """The surface file a lobe names, if it exists next to the lobe or here and its SHA-256
    matches; else None (with a warning saying why when it exists but differs)."""
    import hashlib

    name = str(ds.attrs.get("surface_file", "") or "")
    sha = str(ds.attrs.get("surface_sha256", "") or "")
    if not name or not sha:
        return None
    for base in (Path(lobe_path).resolve().parent, Path.cwd()):
        p = Path(name) if Path(name).is_absolute() else base / name
        if p.is_file():
            digest = hashlib.sha256()
            with open(p, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    digest.update(chunk)
            if digest.hexdigest() == sha:
                return p
            warnings.warn(f"{p} is not the file the lobe was computed from (SHA-256 differs)",
                          ScatterkitWarning, stacklevel=2)
    return None


def with_engine_error(m: MeasuredLobe, ds: Any, surface: Any, *, check: bool = True
                      ) -> MeasuredLobe:
    """Grid samples of a lobe (``measurement_from_lobe``) with the engine's error attached.

    Where the lobe has no ``brdf_rel_error``, the values are compared with the forward model
    at the same directions (:func:`_engine_vs_forward_model`) and the difference becomes
    ``rel_error``. The surface is checked first (:func:`check_lobe_surface`) unless
    ``check=False`` (already checked).
    """
    if m.rel_error is not None:
        return m
    if check:
        check_lobe_surface(ds, surface)
    rel = _engine_vs_forward_model(ds, surface, m.u, m.v, m.value, m.aperture_sr)
    return replace(m, rel_error=rel, metadata={**m.metadata,
                                               "brdf_rel_error_from": "forward model"})
