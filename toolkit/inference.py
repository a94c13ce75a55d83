"""Posterior of a natural source's radius and distance from a measured lobe (emcee).

The inverse problem of Steinberg & Yan 2021 ("A Generic Framework for Physical Light
Transport", ACM TOG 40(4), Sec. 8.1, Eqs. 42-44): a known surface patch scatters the light of an
unknown spherical natural source; from the measured lobe we want the posterior of the source
radius :math:`\\rho` and distance :math:`s`, i.e. of the spatial coherence of the light.

Forward model (physics.md Secs. 5.3, 5.5 and 9.4). For each measured direction :math:`\\hat e_j`
and wavelength :math:`\\lambda_l` everything that does not depend on the source is computed once:
the autocorrelation :math:`\\mathcal A_\\gamma` at the direction's
:math:`\\gamma = k(\\cos\\theta_i+\\cos\\theta_o)` (cubic Lagrange interpolation over the
:math:`\\gamma` levels of :class:`~scatterkit.response.FrequencyResponse`, stencil
:math:`j_1-1..j_1+2`, as in the BRDF engine), the phase :math:`e^{-i\\mathbf G_0\\cdot\\mathbf d}`
with :math:`\\mathbf G_0 = k(\\hat e_\\perp+\\Omega'_\\perp)`, and the obliquity factor
:math:`C\\bar Q/(\\lambda^2A_w)`. Summing over the lags by their radius seen from the source,
:math:`r = |\\Omega'\\times\\mathbf d|`, gives the radial profile

.. math::

    F_{jl}(r_b) = \\frac{C\\bar Q}{\\lambda_l^2A_w}\\sum_{\\mathbf d} c_{\\mathbf d}\\,
    \\Lambda_b(|\\Omega'\\times\\mathbf d|)\\,
    \\mathrm{Re}[\\mathcal A_\\gamma(\\mathbf d)e^{-i\\mathbf G_0\\cdot\\mathbf d}],

where :math:`c_{\\mathbf d}` is 2 for the lags whose conjugate mirror is not stored in the
half-plane and 1 otherwise, and :math:`\\Lambda_b` the linear ("cloud-in-cell") hat function of
radial node :math:`b` (second-order accurate, where nearest-bin assignment is first-order). The
BRDF of a source with :math:`u = \\rho/s` is then the dot product

.. math:: f_{jl}(u) = \\sum_b F_{jl}(r_b)\\,\\mu(k_l u r_b),

costing :math:`n_{\\rm dir}n_\\lambda n_r` multiply-adds per likelihood. A detector with a
spectral band reads :math:`m_j = \\sum_l w_l f_{jl}` with normalised weights :math:`w_l`
(source spectrum times responsivity, bin-integrated).

Identifiability (physics.md Sec. 9.5). In the far field the lobe depends on :math:`u=\\rho/s`
only, exactly; one data set constrains :math:`u` and the posterior in :math:`(\\rho, s)` is a
ridge along :math:`\\rho/s = u` whose extent is set by the priors. Data sets at known distance
offsets, :math:`s_i = s + \\Delta_i`, break the degeneracy (:math:`1/u_i` is linear in
:math:`\\Delta_i`). Absolute (calibrated) BRDF data do not: the BRDF does not depend on
:math:`s` for a given :math:`u`.

Directions in data files are ``theta_o_deg, phi_o_deg``: polar angle of the viewing direction
and its azimuth measured from the map's +x axis (the same frame as ``phi_i``), so that the
direction cosines are :math:`u = \\sin\\theta_o\\cos\\phi_o`, :math:`v = \\sin\\theta_o
\\sin\\phi_o` (``u`` along map columns, ``v`` along rows, as in :func:`scatterkit.brdf`).

References
----------
Steinberg, S. and Yan, L.-Q. (2021). A Generic Framework for Physical Light Transport.
ACM Trans. Graph. 40(4). Foreman-Mackey, D. et al. (2013). emcee: The MCMC Hammer. PASP 125,
306. Goodman, J. and Weare, J. (2010). Ensemble samplers with affine invariance. CAMCoS 5, 65.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScatterkitValueError, ScatterkitWarning

__all__ = [
    "LIKELIHOODS",
    "ConvergenceWarning",
    "FitResult",
    "ForwardModel",
    "Measurement",
    "Prior",
    "fit",
    "measurement_from_lobe",
    "model_error",
    "radial_profiles",
    "read_measurement",
    "simulate_measurement",
    "tune_tiers",
    "write_measurement",
]

#: Likelihood families accepted by :func:`fit`.
LIKELIHOODS = ("gaussian", "poisson")
#: Noise models of the Gaussian likelihood when the data carry no per-point sigma.
NOISE_MODELS = ("relative", "absolute")
#: The chain must be longer than this many autocorrelation times to count as converged.
TAU_FACTOR = 50
#: Fewer measured points than this (per data set) are refused.
MIN_POINTS = 5
#: Largest discretisation error of the forward model that :func:`fit` accepts, as the norm
#: ||delta m / sigma|| over the points of a data set at the best-fitting source. A model error
#: of norm e moves no parameter's estimate by more than e posterior standard deviations
#: (projection of the error onto the model's gradient), so 0.1 leaves the coverage of the
#: credible intervals at their stated levels (68 % -> 67.6 % at a worst-case 0.1-sd bias).
MODEL_TOLERANCE = 0.1
_CSV_COLUMNS = ("theta_o_deg", "phi_o_deg", "value")


class ConvergenceWarning(ScatterkitWarning):
    """The Markov chain is too short (or too poorly mixed) for its estimates to be trusted."""


# -- data ------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Measurement:
    """One measured lobe: directions, values and the spectral band of the detector.

    Parameters
    ----------
    theta_i_rad, phi_i_rad : float
        Incidence: polar angle and azimuth (from the map's +x axis) of the direction toward the
        source centre, rad.
    u, v : (n,) ndarray of float
        Direction cosines of the viewing directions in the map frame.
    value : (n,) ndarray of float
        Measured values: a BRDF in 1/sr (absolute when ``calibrated``), any quantity
        proportional to it, or photon counts.
    sigma : (n,) ndarray of float, optional
        Known one-sigma uncertainties of ``value`` (same unit); None if unknown.
    wavelengths_m : (n_wl,) ndarray of float
        Vacuum wavelengths at which the band is sampled, metres.
    spectral_weights : (n_wl,) ndarray of float
        Relative weights of the wavelengths in the reading (normalised to sum 1).
    calibrated : bool
        ``value`` is the absolute BRDF (1/sr): no free intensity scale.
    name : str
        Label (file name).
    metadata : dict
        Other header entries (e.g. the true source of simulated data).
    """

    theta_i_rad: float
    phi_i_rad: float
    u: np.ndarray
    v: np.ndarray
    value: np.ndarray
    sigma: np.ndarray | None
    wavelengths_m: np.ndarray
    spectral_weights: np.ndarray
    calibrated: bool = False
    name: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        u = np.asarray(self.u, dtype=float).ravel()
        v = np.asarray(self.v, dtype=float).ravel()
        val = np.asarray(self.value, dtype=float).ravel()
        label = self.name or "measurement"
        if not (u.shape == v.shape == val.shape):
            raise ScatterkitValueError(f"{label}: u, v and value must have equal lengths")
        if val.size < MIN_POINTS:
            raise ScatterkitValueError(
                f"{label}: too few measured points ({val.size}); at least {MIN_POINTS} are "
                "needed to constrain the source and the nuisance parameters"
            )
        if not np.all(np.isfinite(val)):
            bad = np.flatnonzero(~np.isfinite(val))
            raise ScatterkitValueError(
                f"{label}: {bad.size} value(s) are NaN or infinite (first at row {bad[0]}); "
                "remove the points that were not measured"
            )
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(v))):
            raise ScatterkitValueError(f"{label}: directions must be finite")
        if np.any(u * u + v * v >= 1.0):
            bad = int(np.flatnonzero(u * u + v * v >= 1.0)[0])
            raise ScatterkitValueError(
                f"{label}: direction {bad} lies outside the upper hemisphere (theta_o must lie "
                "in [0, 90) degrees)"
            )
        if not (0.0 <= float(self.theta_i_rad) < math.pi / 2) or not math.isfinite(
            float(self.phi_i_rad)
        ):
            raise ScatterkitValueError(
                f"{label}: theta_i must lie in [0, 90) degrees, got "
                f"{math.degrees(float(self.theta_i_rad)):.4g}"
            )
        sig = None
        if self.sigma is not None:
            sig = np.asarray(self.sigma, dtype=float).ravel()
            if sig.shape != val.shape or not np.all(np.isfinite(sig)) or np.any(sig <= 0):
                raise ScatterkitValueError(
                    f"{label}: sigma must be positive and finite, one per point"
                )
        wl = np.atleast_1d(np.asarray(self.wavelengths_m, dtype=float))
        w = np.atleast_1d(np.asarray(self.spectral_weights, dtype=float))
        if wl.size < 1 or w.shape != wl.shape or not np.all(np.isfinite(wl)) or np.any(wl <= 0):
            raise ScatterkitValueError(f"{label}: bad wavelengths or spectral weights")
        if np.any(w < 0) or not w.sum() > 0:
            raise ScatterkitValueError(f"{label}: spectral weights must be >= 0, not all zero")
        for name, arr in (("u", u), ("v", v), ("value", val), ("sigma", sig),
                          ("wavelengths_m", wl), ("spectral_weights", w / w.sum())):
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "theta_i_rad", float(self.theta_i_rad))
        object.__setattr__(self, "phi_i_rad", float(self.phi_i_rad))

    @property
    def size(self) -> int:
        """Number of measured directions."""
        return int(self.value.size)

    @property
    def theta_o_deg(self) -> np.ndarray:
        """Polar angles of the viewing directions, degrees."""
        return np.degrees(np.arcsin(np.clip(np.hypot(self.u, self.v), 0.0, 1.0)))

    @property
    def phi_o_deg(self) -> np.ndarray:
        """Azimuths of the viewing directions from the map's +x axis, degrees."""
        return np.degrees(np.arctan2(self.v, self.u))


def _directions_from_angles(theta_deg: np.ndarray, phi_deg: np.ndarray,
                            label: str) -> tuple[np.ndarray, np.ndarray]:
    th = np.asarray(theta_deg, dtype=float)
    if np.any(~np.isfinite(th)) or np.any((th < 0) | (th >= 90)):
        bad = np.flatnonzero(~(np.isfinite(th) & (th >= 0) & (th < 90)))[0]
        raise ScatterkitValueError(
            f"{label}: theta_o_deg = {th[bad]!r} at row {bad} lies outside the hemisphere "
            "(expected 0 <= theta_o < 90 degrees)"
        )
    t, p = np.radians(th), np.radians(np.asarray(phi_deg, dtype=float))
    return np.sin(t) * np.cos(p), np.sin(t) * np.sin(p)


def _format_error(path: Any, message: str) -> Exception:
    from scatterkit.data_formats.errors import FormatError

    return FormatError(path, message)


def _parse_band(header: dict[str, str], path: Any) -> tuple[np.ndarray, np.ndarray]:
    """Wavelengths (m) and weights from the header entries of a measurement CSV."""
    from .spectra import SpectralSampling, spectral_values

    def floats(key: str) -> np.ndarray:
        try:
            return np.array([float(x) for x in header[key].replace(";", ",").split(",")
                             if x.strip()])
        except ValueError:
            raise _format_error(path, f"header '{key}' must be a list of numbers, "
                                      f"got {header[key]!r}") from None

    if "wavelength_nm" in header:
        wl = floats("wavelength_nm") * 1e-9
        if wl.size != 1:
            raise _format_error(path, "'wavelength_nm' takes one value; use 'wavelengths_nm' "
                                      "with 'spectral_weights' for several")
        return wl, np.ones(1)
    if "wavelengths_nm" in header:
        wl = floats("wavelengths_nm") * 1e-9
        w = floats("spectral_weights") if "spectral_weights" in header else np.ones(wl.size)
        if w.size != wl.size:
            raise _format_error(path, f"{w.size} spectral weights for {wl.size} wavelengths")
        return wl, w
    if "band" in header:
        try:
            sampling = SpectralSampling.from_string(header["band"])
        except ScatterkitValueError as exc:
            raise _format_error(path, f"bad 'band': {exc}") from None
        w = spectral_values(sampling, header.get("illuminant", "D65"))
        if "responsivity" in header:
            w = w * spectral_values(sampling, header["responsivity"]) / sampling.widths_m
        return np.asarray(sampling.wavelengths_m), np.asarray(w)
    raise _format_error(path, "the header must state the wavelength: '# wavelength_nm = 550', "
                              "'# wavelengths_nm = ...' (+ '# spectral_weights = ...') or "
                              "'# band = 400nm:700nm:8' (+ '# illuminant = D65')")


def read_measurement(path: str | Path, *, calibrated: bool | None = None) -> Measurement:
    """Read a measured lobe: a CSV file (format below) or the lobe netCDF of ``scatterkit brdf``.

    Parameters
    ----------
    path : str or Path
        ``.csv``/``.txt``: header comment lines ``# key = value`` then a header row and one row
        per direction with the columns ``theta_o_deg, phi_o_deg, value[, sigma]``. Required
        keys: ``theta_i_deg`` and the wavelength (``wavelength_nm``; or ``wavelengths_nm`` with
        optional ``spectral_weights``; or ``band = START:STOP:N`` with optional ``illuminant``
        (default D65) and ``responsivity`` (a CSV or spectrum name)). Optional: ``phi_i_deg``
        (default 0, from the map's +x axis, like ``phi_o_deg``), ``calibrated = true`` (values
        are the absolute BRDF in 1/sr). Other keys are kept in ``metadata``.
        ``.nc``: a lobe from :func:`scatterkit.brdf`; see :func:`measurement_from_lobe`.
    calibrated : bool, optional
        Override the file's ``calibrated`` flag.

    Returns
    -------
    Measurement

    Raises
    ------
    FormatError
        If the file cannot be read or lacks a required entry.
    ScatterkitValueError
        If the values are unusable (too few points, NaN, directions outside the hemisphere).
    """
    p = Path(path)
    if not p.is_file():
        raise _format_error(p, "file not found")
    if p.suffix.lower() in (".nc", ".nc4", ".h5", ".netcdf"):
        import xarray as xr

        try:
            ds = xr.load_dataset(p, engine="h5netcdf")
        except Exception as exc:
            raise _format_error(p, f"not a readable netCDF lobe ({exc})") from None
        m = measurement_from_lobe(ds, name=p.name)
        return m if calibrated is None else replace(m, calibrated=bool(calibrated))
    header: dict[str, str] = {}
    rows: list[list[str]] = []
    columns: list[str] | None = None
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise _format_error(p, f"cannot read as text ({exc})") from None
    for n, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            body = s.lstrip("#").strip()
            if "=" in body:
                key, _, val = body.partition("=")
                header[key.strip().lower()] = val.strip()
            continue
        cells = [c.strip() for c in s.replace(";", ",").split(",")]
        if columns is None:
            columns = [c.lower() for c in cells]
            if tuple(columns[:3]) != _CSV_COLUMNS or len(columns) > 4 or (
                len(columns) == 4 and columns[3] != "sigma"
            ):
                raise _format_error(p, f"line {n}: the column header must read "
                                       "'theta_o_deg,phi_o_deg,value[,sigma]', got {s!r}")
            continue
        if len(cells) != len(columns):
            raise _format_error(p, f"line {n}: {len(cells)} fields, expected {len(columns)}")
        rows.append(cells)
    if columns is None:
        raise _format_error(p, "no column header 'theta_o_deg,phi_o_deg,value[,sigma]'")
    try:
        table = np.array(rows, dtype=float).reshape(len(rows), len(columns))
    except ValueError:
        raise _format_error(p, "a data field is not a number") from None
    if "theta_i_deg" not in header:
        raise _format_error(p, "the header must state the incidence: '# theta_i_deg = 30'")
    try:
        theta_i = math.radians(float(header["theta_i_deg"]))
        phi_i = math.radians(float(header.get("phi_i_deg", "0")))
    except ValueError:
        raise _format_error(p, "theta_i_deg and phi_i_deg must be numbers") from None
    wl, w = _parse_band(header, p)
    u, v = _directions_from_angles(table[:, 0], table[:, 1], p.name)
    cal = header.get("calibrated", "false").lower() in ("1", "true", "yes")
    if calibrated is not None:
        cal = bool(calibrated)
    return Measurement(theta_i_rad=theta_i, phi_i_rad=phi_i, u=u, v=v, value=table[:, 2],
                       sigma=table[:, 3] if len(columns) == 4 else None, wavelengths_m=wl,
                       spectral_weights=w, calibrated=cal, name=p.name, metadata=header)


def write_measurement(path: str | Path, m: Measurement, *,
                      extra_header: dict[str, Any] | None = None) -> None:
    """Write a :class:`Measurement` as the CSV format that :func:`read_measurement` reads."""
    lines = [
        "# scatterkit measured lobe: directions in degrees, phi from the map's +x axis",
        f"# theta_i_deg = {math.degrees(m.theta_i_rad):.10g}",
        f"# phi_i_deg = {math.degrees(m.phi_i_rad):.10g}",
    ]
    if m.wavelengths_m.size == 1:
        lines.append(f"# wavelength_nm = {m.wavelengths_m[0] * 1e9:.10g}")
    else:
        lines.append("# wavelengths_nm = " + ", ".join(f"{x * 1e9:.8g}" for x in m.wavelengths_m))
        lines.append("# spectral_weights = " + ", ".join(f"{x:.8g}" for x in m.spectral_weights))
    lines.append(f"# calibrated = {'true' if m.calibrated else 'false'}")
    for key, val in (extra_header or {}).items():
        lines.append(f"# {key} = {val}")
    has_sigma = m.sigma is not None
    lines.append(",".join(_CSV_COLUMNS + (("sigma",) if has_sigma else ())))
    th, ph = m.theta_o_deg, m.phi_o_deg
    for i in range(m.size):
        row = f"{th[i]:.10g},{ph[i]:.10g},{m.value[i]:.10g}"
        if has_sigma:
            row += f",{m.sigma[i]:.10g}"  # type: ignore[index]
        lines.append(row)
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def _lobe_band(ds: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(wavelengths, weights, band-weighted BRDF (n_directions,) ) of a lobe Dataset."""
    from .lobe import _sampling
    from .spectra import SpectralSampling, spectral_values

    if "brdf" not in ds or "wavelength" not in ds.brdf.dims:
        raise ScatterkitValueError("the netCDF holds no 'brdf' lobe (wavelength, ...)")
    wl = np.asarray(ds.wavelength.values, dtype=float)
    if wl.size == 1:
        w = np.ones(1)
    else:
        sampling = _sampling(wl, SpectralSampling)
        try:
            w = spectral_values(sampling, ds.attrs.get("spectrum") or "D65")
        except ScatterkitValueError:
            w = spectral_values(sampling, "D65")
    w = np.asarray(w, dtype=float) / float(np.sum(w))
    values = np.tensordot(w, ds.brdf.values.reshape(wl.size, -1), axes=1)
    return wl, w, values


def measurement_from_lobe(
    ds: Any,
    *,
    directions: str = "grid",
    max_points: int = 400,
    threshold: float = 1e-3,
    name: str = "",
) -> Measurement:
    """Turn a lobe Dataset of :func:`scatterkit.brdf` into a noise-free :class:`Measurement`.

    Values are taken at the lobe's own direction samples (no interpolation), so a forward model
    at the same directions reproduces them exactly up to the engine's accuracy.

    Parameters
    ----------
    ds : xarray.Dataset
        ``brdf`` over (``wavelength``, ``v``, ``u``) or (``wavelength``, ``direction``) with the
        ``theta_i_rad`` and ``phi_i_rad`` attributes.
    directions : {"grid", "in-plane"}
        ``"grid"``: the samples where the band-weighted BRDF exceeds ``threshold`` times its
        peak, thinned evenly to at most ``max_points``; ``"in-plane"``: the samples nearest the
        plane of incidence (one per column or row, inside the same threshold).
    max_points : int
        Largest number of directions.
    threshold : float
        Relative level below which the lobe is not sampled.
    name : str
        Label.

    Returns
    -------
    Measurement
        With ``calibrated=True`` (the lobe is an absolute BRDF) and the lobe's source in
        ``metadata`` (``true_source_radius_m``, ``true_source_distance_m``).
    """
    if directions not in ("grid", "in-plane"):
        raise ScatterkitValueError(f"directions must be 'grid' or 'in-plane', got {directions!r}")
    if "theta_i_rad" not in ds.attrs:
        raise ScatterkitValueError("the lobe lacks the 'theta_i_rad' attribute")
    theta_i = float(ds.attrs["theta_i_rad"])
    phi_i = float(ds.attrs.get("phi_i_rad", 0.0))
    wl, w, band = _lobe_band(ds)
    if "direction" in ds.brdf.dims:
        u = np.asarray(ds.u.values, dtype=float)
        v = np.asarray(ds.v.values, dtype=float)
    else:
        uu, vv = np.meshgrid(np.asarray(ds.u.values, float), np.asarray(ds.v.values, float))
        u, v = uu.ravel(), vv.ravel()
    ok = np.isfinite(band) & (u * u + v * v < 1.0)
    if not ok.any():
        raise ScatterkitValueError("the lobe has no finite value inside the hemisphere")
    peak = float(band[ok].max())
    ok &= band > threshold * peak
    idx = np.flatnonzero(ok)
    if directions == "in-plane" and "direction" not in ds.brdf.dims:
        # distance of each sample from the plane of incidence (through the specular direction)
        n_hat = np.array([-math.sin(phi_i), math.cos(phi_i)])
        dist = np.abs(u[idx] * n_hat[0] + v[idx] * n_hat[1])
        step = float(abs(ds.u.values[1] - ds.u.values[0]))
        idx = idx[dist <= 0.5 * step + 1e-12]
        # one sample per position along the plane: keep the nearest row
        along = np.round((u[idx] * math.cos(phi_i) + v[idx] * math.sin(phi_i)) / step)
        order = np.lexsort((np.abs(u[idx] * n_hat[0] + v[idx] * n_hat[1]), along))
        _, first = np.unique(along[order], return_index=True)
        idx = idx[order[first]]
    if idx.size > max_points:
        idx = idx[np.round(np.linspace(0, idx.size - 1, max_points)).astype(int)]
    meta = {"true_source_radius_m": ds.attrs.get("source_radius_m"),
            "true_source_distance_m": ds.attrs.get("source_distance_m"),
            "material": ds.attrs.get("material", ""),
            "window": ds.attrs.get("window", "hann")}
    return Measurement(theta_i_rad=theta_i, phi_i_rad=phi_i, u=u[idx], v=v[idx],
                       value=band[idx], sigma=None, wavelengths_m=wl, spectral_weights=w,
                       calibrated=True, name=name, metadata=meta)


def simulate_measurement(
    m: Measurement, *, noise: float, seed: int | np.random.Generator | None = None,
    with_sigma: bool = True,
) -> Measurement:
    """Add relative Gaussian noise to a noise-free measurement.

    Parameters
    ----------
    m : Measurement
        Noise-free values (e.g. from :func:`measurement_from_lobe`).
    noise : float
        Relative one-sigma noise, e.g. 0.02 for 2 % (> 0).
    seed : int or Generator, optional
        Random seed.
    with_sigma : bool
        Record the known uncertainties ``noise * value`` (of the noise-free value).

    Returns
    -------
    Measurement
        ``value * (1 + noise * N(0, 1))``; not calibrated-flag changed.
    """
    if not (noise > 0 and math.isfinite(noise)):
        raise ScatterkitValueError(f"noise must be a positive relative level, got {noise!r}")
    rng = np.random.default_rng(seed)
    sigma = noise * np.abs(m.value)
    noisy = m.value + sigma * rng.standard_normal(m.size)
    return replace(m, value=noisy, sigma=sigma if with_sigma else None,
                   metadata={**m.metadata, "noise_relative": noise})


# -- forward model ---------------------------------------------------------------------------
def _cic_matrix(radius: np.ndarray, step: float, n_nodes: int) -> Any:
    """Sparse (n_lags, n_nodes) matrix of linear (cloud-in-cell) weights onto nodes b*step."""
    from scipy import sparse

    pos = radius / step
    i0 = np.minimum(np.floor(pos).astype(np.int64), n_nodes - 2)
    t = pos - i0
    rows = np.concatenate([np.arange(radius.size)] * 2)
    cols = np.concatenate([i0, i0 + 1])
    vals = np.concatenate([1.0 - t, t])
    return sparse.csr_matrix((vals, (rows, cols)), shape=(radius.size, n_nodes))


def _support(resp: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Row and column indices of the lag support in the half-plane, lags (m), weights c_d."""
    my, mx = resp.fft_shape
    ny, nx = resp.field.heights_m.shape
    rows = np.concatenate([np.arange(0, min(ny, my // 2 + 1)),
                           np.arange(max(my - ny + 1, my // 2 + 1), my)])
    cols = np.arange(0, min(nx, mx // 2 + 1))
    dy = np.where(rows < my / 2, rows, rows - my) * resp.field.pitch_y_m
    dx = cols * resp.field.pitch_x_m
    c = np.where((cols == 0) | ((mx % 2 == 0) & (cols == mx // 2)), 1.0, 2.0)
    return rows, cols, np.stack(np.broadcast_arrays(dy[:, None], dx[None, :])), c


def radial_profiles(
    response: Any,
    *,
    wavelengths_m: Any,
    directions: tuple[np.ndarray, np.ndarray],
    eps: Any,
    radial_step_m: float | None,
    model: str = "rr",
    chunk: int = 32,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Source-independent radial profiles :math:`F_{jl}(r_b)` of a surface at directions.

    Parameters
    ----------
    response : FrequencyResponse
        Levels of the patch at one incidence.
    wavelengths_m : (n_wl,) array_like of float
        Vacuum wavelengths, metres, inside ``response.wavelength_range_m``.
    directions : (u, v)
        Direction cosines in the map frame, each (n_dir,).
    eps : (n_wl,) array_like of complex
        Relative permittivity of the material.
    radial_step_m : float or None
        Spacing of the radial nodes, metres. ``None`` returns the unbinned reference instead:
        the per-lag terms (used to validate the binning; memory ``n_dir n_wl n_lags``).
    model : {"rr", "paper"}
        Obliquity form (see :mod:`scatterkit.lobe`).
    chunk : int
        Directions processed at once (memory ``chunk x n_lags`` complex).

    Returns
    -------
    profiles : (n_dir, n_wl, n_r) ndarray of float
        :math:`F_{jl}(r_b)` in 1/sr: ``profiles @ mu(k u r)`` is the BRDF. With
        ``radial_step_m=None``: the per-lag terms (n_dir, n_wl, n_lags).
    radius : (n_lags,) ndarray or None
        With ``radial_step_m=None``, :math:`|\\Omega'\\times\\mathbf d|` of each lag, metres.

    Notes
    -----
    Directions outside the resolvable cone of the map (tangential frequency beyond the
    Nyquist limit of the pitch) raise ScatterkitValueError.
    """
    from .lobe import _frame, _lagrange4, _obliquity_factor

    fld = response.field
    theta_i = response.theta_i_rad
    cos_i = math.cos(theta_i)
    omega_t, u_hat, v_hat = _frame(theta_i, response.phi_i_rad)
    wl = np.atleast_1d(np.asarray(wavelengths_m, dtype=float))
    eps_arr = np.broadcast_to(np.asarray(eps, dtype=complex), wl.shape)
    ex = np.asarray(directions[0], dtype=float).ravel()
    ey = np.asarray(directions[1], dtype=float).ravel()
    rows, cols, lags, c = _support(response)
    half_r = response.lag_radius()[np.ix_(rows, cols)].astype(float)
    levels = np.stack([response.autocorrelation(j)[np.ix_(rows, cols)]
                       for j in range(response.n_levels)])  # (J, nr, nc) complex64
    g0, dg = float(response.gamma_levels_per_m[0]), response.gamma_step_per_m
    n_dir, n_wl = ex.size, wl.size
    radius = half_r.ravel()
    if radial_step_m is not None:
        n_nodes = math.ceil(radius.max() / radial_step_m) + 2
        cic = _cic_matrix(radius, radial_step_m, n_nodes)
        out = np.zeros((n_dir, n_wl, n_nodes))
    else:
        out = np.zeros((n_dir, n_wl, radius.size))
    ez = np.sqrt(np.clip(1.0 - ex * ex - ey * ey, 0.0, None))
    dy = lags[0][:, 0]
    dx = lags[1][0, :]
    for il, lam in enumerate(wl):
        k = 2 * math.pi / lam
        fx0 = (ex + omega_t[0]) / lam
        fy0 = (ey + omega_t[1]) / lam
        out_of_band = (np.abs(fx0) > 0.5 / fld.pitch_x_m) | (np.abs(fy0) > 0.5 / fld.pitch_y_m)
        if np.any(out_of_band):
            j = int(np.flatnonzero(out_of_band)[0])
            raise ScatterkitValueError(
                f"direction {j} (u = {ex[j]:.4g}, v = {ey[j]:.4g}) lies outside the resolvable "
                f"cone of the map at {lam * 1e9:.4g} nm (pitch {fld.pitch_x_m * 1e6:.4g} um): "
                "the surface is sampled too coarsely for it; drop it or use a finer map"
            )
        gamma = k * (cos_i + ez)
        pos = (gamma - g0) / dg
        j1 = np.clip(np.floor(pos).astype(int), 1, response.n_levels - 3)
        lw = _lagrange4(pos - j1)  # (4, n_dir)
        factor = _obliquity_factor(model, theta_i, ex, ey, complex(eps_arr[il]),
                                   u_hat, v_hat) / (lam * lam * fld.area_w_m2)
        for start in range(0, n_dir, chunk):
            sl = slice(start, min(start + chunk, n_dir))
            acc = np.zeros((sl.stop - start, *levels.shape[1:]), dtype=np.complex128)
            for m in range(4):
                acc += lw[m, sl, None, None] * levels[j1[sl] - 1 + m]
            phase_y = np.exp(-2j * math.pi * fy0[sl, None] * dy[None, :])
            phase_x = np.exp(-2j * math.pi * fx0[sl, None] * dx[None, :])
            terms = (acc * phase_y[:, :, None] * phase_x[:, None, :]).real * c[None, None, :]
            terms = terms.reshape(terms.shape[0], -1) * factor[sl, None]
            out[sl, il] = terms @ cic if radial_step_m is not None else terms
    return out, (None if radial_step_m is not None else radius)


@dataclass(frozen=True, eq=False)
class ForwardModel:
    """Precomputed forward model of one measurement: BRDF as a function of rho/s (and offset).

    Build it with :meth:`build`. Holds the radial profiles of the measured directions at one or
    three incidences (nominal, and +/- ``incidence_step_rad`` for a small incidence offset,
    interpolated quadratically) and the spectral weights.

    Attributes
    ----------
    profiles : (n_inc, n_dir, n_wl, n_r) ndarray of float
        Radial profiles :math:`F_{jl}(r_b)` in 1/sr (n_inc = 1 or 3).
    radial_step_m : float
        Spacing of the radial nodes :math:`r_b = b\\,\\Delta r`, metres.
    wavenumbers_per_m : (n_wl,) ndarray
        :math:`k_l = 2\\pi/\\lambda_l`, rad/m.
    spectral_weights : (n_wl,) ndarray
        Normalised band weights.
    incidence_step_rad : float
        Spacing of the incidences (0 without an incidence offset).
    kernel : str
        Source model.
    patch_size_m : float
        Smaller side of the patch, metres.
    seconds : float
        Precomputation time.
    bin_fraction : float
        Finest node spacing as a fraction of the smallest coherence radius (see :meth:`build`).
    tier_fraction : float
        Node spacing, as a fraction of the coherence radius of each source, up to which
        :meth:`brdf` coarsens the nodes by default (0: ``bin_fraction``). :func:`fit` sets it
        from the noise of the data (:func:`tune_tiers`), so that the coarsening error stays far
        below the width of the posterior.
    """

    profiles: np.ndarray
    radial_step_m: float
    wavenumbers_per_m: np.ndarray
    spectral_weights: np.ndarray
    incidence_step_rad: float
    kernel: str
    patch_size_m: float
    seconds: float
    bin_fraction: float = 0.02
    tier_fraction: float = 0.0

    @classmethod
    def build(
        cls,
        surface: Any,
        measurement: Measurement,
        *,
        material: Any = "aluminium",
        u_max: float = 0.1,
        window: str = "hann",
        rtol: float = 0.01,
        kernel: str = "ball",
        model: str = "rr",
        incidence_offset_rad: float = 0.0,
        bin_fraction: float = 0.02,
        max_nodes: int = 4096,
    ) -> ForwardModel:
        """Precompute everything that does not depend on the source.

        Parameters
        ----------
        surface : HeightMap
            The known patch (as measured; it is levelled and windowed like the BRDF engine).
        measurement : Measurement
            Directions, incidence and band.
        material : Material, str or complex
            Anything :meth:`scatterkit.materials.Material.resolve` accepts.
        u_max : float
            Largest :math:`\\rho/s` the priors allow; sets the radial node spacing.
        window, rtol : str, float
            As for :func:`scatterkit.brdf` (field window; tolerance of the gamma levels).
        kernel : {"ball", "disk"}
            Source model.
        model : {"rr", "paper"}
            Obliquity form.
        incidence_offset_rad : float
            Largest incidence offset to be fitted, rad; 0 disables it. The profiles are then
            computed at three incidences ``theta_i + (-1, 0, 1) * incidence_offset_rad``.
        bin_fraction : float
            Radial node spacing as a fraction of the smallest coherence radius
            :math:`x_0/(k_{\\max}u_{\\max})` (linear binning: relative error below 1e-3 at
            0.02, see the tests), limited below by ``bin_fraction / 0.32`` pitches (a
            sixteenth of the pitch at the default) and by ``max_nodes``.
        max_nodes : int
            Upper limit of the number of radial nodes.

        Returns
        -------
        ForwardModel
        """
        from .materials import Material
        from .response import FrequencyResponse
        from .source import KERNELS

        t0 = time.perf_counter()
        wl = measurement.wavelengths_m
        eps = np.asarray(Material.resolve(material).index(wl), dtype=complex) ** 2
        pitch = min(surface.pitch_x_m, surface.pitch_y_m)
        d_min = KERNELS[kernel].first_zero / (2 * math.pi / float(wl.min()) * max(u_max, 1e-12))
        size = float(min(surface.size_m))
        diag = math.hypot(*surface.size_m)
        step = max(bin_fraction * d_min, pitch * bin_fraction / 0.32, diag / max_nodes)
        if step > 0.05 * d_min:
            warnings.warn(
                f"the radial nodes ({step * 1e6:.3g} um) are coarse against the smallest "
                f"coherence radius the priors allow ({d_min * 1e6:.3g} um): the forward model "
                "loses accuracy for the largest sources",
                ScatterkitWarning, stacklevel=2,
            )
        d_theta = float(incidence_offset_rad)
        offsets = (-d_theta, 0.0, d_theta) if d_theta > 0 else (0.0,)
        stack = []
        for off in offsets:
            th = measurement.theta_i_rad + off
            if not 0 <= th < math.pi / 2:
                raise ScatterkitValueError(
                    f"incidence offset {math.degrees(off):.3g} deg takes theta_i out of [0, 90)"
                )
            resp = FrequencyResponse.compute(
                surface, theta_i_rad=th, phi_i_rad=measurement.phi_i_rad,
                wavelength_range_m=(float(wl.min()), float(wl.max())), window=window,
                rtol=rtol, pad=2.0)
            prof, _ = radial_profiles(resp, wavelengths_m=wl,
                                      directions=(measurement.u, measurement.v), eps=eps,
                                      radial_step_m=step, model=model)
            stack.append(prof)
        n_r = max(p.shape[-1] for p in stack)
        profiles = np.stack([np.pad(p, ((0, 0), (0, 0), (0, n_r - p.shape[-1])))
                             for p in stack])
        return cls(profiles=profiles, radial_step_m=step, wavenumbers_per_m=2 * np.pi / wl,
                   spectral_weights=measurement.spectral_weights, incidence_step_rad=d_theta,
                   kernel=kernel, patch_size_m=size, seconds=time.perf_counter() - t0,
                   bin_fraction=bin_fraction)

    def __post_init__(self) -> None:
        # tiers of coarser radial nodes (step 2^t dr), exact for linear hats:
        # hat_{2h}(i) = hat_h(2i - 1) / 2 + hat_h(2i) + hat_h(2i + 1) / 2
        tiers = [np.ascontiguousarray(self.profiles.transpose(0, 2, 1, 3))]
        while tiers[-1].shape[-1] > 16:
            p = tiers[-1]
            n = p.shape[-1]
            padded = np.concatenate([p, np.zeros((*p.shape[:-1], 2 + n % 2))], axis=-1)
            even = padded[..., 0::2]
            odd = padded[..., 1::2]
            coarse = even.copy()
            coarse[..., :odd.shape[-1]] += 0.5 * odd
            coarse[..., 1:] += 0.5 * odd[..., : coarse.shape[-1] - 1]
            tiers.append(np.ascontiguousarray(coarse))
        object.__setattr__(self, "_tiers", tiers)

    @property
    def n_nodes(self) -> int:
        """Number of radial nodes."""
        return int(self.profiles.shape[-1])

    def coherence_radius(self, ratio: float) -> float:
        """Smallest coherence radius :math:`x_0/(k_{\\max}u)` of the band, metres."""
        from .source import KERNELS

        return KERNELS[self.kernel].first_zero / (float(self.wavenumbers_per_m.max()) * ratio)

    def tier(self, ratio_max: float, fraction: float | None = None) -> int:
        """Coarsest radial tier whose node spacing is within ``fraction`` d_c(ratio_max).

        ``fraction`` defaults to ``tier_fraction`` (``bin_fraction`` where that is 0).
        """
        if not ratio_max > 0:
            return len(self._tiers) - 1
        frac = fraction or self.tier_fraction or self.bin_fraction
        d_c = self.coherence_radius(ratio_max)
        t = math.floor(math.log2(max(frac * d_c / self.radial_step_m, 1.0)))
        return min(t, len(self._tiers) - 1)

    def _tier_array(self, ratio: np.ndarray) -> np.ndarray:
        """:meth:`tier` of each element of ``ratio`` (vectorised)."""
        from .source import KERNELS

        frac = self.tier_fraction or self.bin_fraction
        k = float(self.wavenumbers_per_m.max())
        with np.errstate(divide="ignore", invalid="ignore"):
            x = frac * KERNELS[self.kernel].first_zero / (k * ratio * self.radial_step_m)
            t = np.floor(np.log2(np.maximum(np.where(ratio > 0, x, np.inf), 1.0)))
        return np.minimum(np.nan_to_num(t, posinf=len(self._tiers) - 1),
                          len(self._tiers) - 1).astype(int)

    def coherence(self, ratio: np.ndarray, tier: int = 0) -> np.ndarray:
        """:math:`\\mu(k_l u r_b)` for a batch of :math:`u`: shape (n_batch, n_wl, n_r)."""
        from .source import coherence_function

        r = self.radial_step_m * 2**tier * np.arange(self._tiers[tier].shape[-1])
        b = np.asarray(ratio, float)[:, None, None] * self.wavenumbers_per_m[None, :, None] * r
        return coherence_function(b, method=self.kernel)

    def brdf(self, ratio: Any, offset_rad: Any = None, *, tier: int | None = None) -> np.ndarray:
        """BRDF (1/sr) at the measured directions for a batch of sources.

        Parameters
        ----------
        ratio : (n_batch,) array_like of float
            :math:`u = \\rho/s`.
        offset_rad : (n_batch,) array_like of float, optional
            Incidence offsets, rad (needs a model built with ``incidence_offset_rad``).
        tier : int, optional
            Radial tier (node spacing ``2**tier`` times the finest); by default, for each
            source of the batch separately, the coarsest that keeps the spacing within
            ``tier_fraction`` of its coherence radius (:meth:`tier`), so that small sources
            cost few nodes and the value for one source does not depend on the rest of the
            batch (a log posterior must be a function of the walker's position alone).

        Returns
        -------
        (n_batch, n_dir, n_wl) ndarray of float
        """
        ratio = np.atleast_1d(np.asarray(ratio, dtype=float))
        if tier is not None:
            return self._brdf_tier(ratio, offset_rad, int(tier))
        tiers = self._tier_array(ratio)
        if np.all(tiers == tiers[0]):
            return self._brdf_tier(ratio, offset_rad, int(tiers[0]))
        off = None if offset_rad is None else np.broadcast_to(
            np.asarray(offset_rad, float), ratio.shape)
        out = np.empty((ratio.size, *self.profiles.shape[1:3]))
        for t in np.unique(tiers):
            sel = tiers == t
            out[sel] = self._brdf_tier(ratio[sel], None if off is None else off[sel], int(t))
        return out

    def _brdf_tier(self, ratio: np.ndarray, offset_rad: Any, tier: int) -> np.ndarray:
        mu = self.coherence(ratio, tier)  # (B, L, R)
        # BLAS: (C, L, J, R) @ (L, R, B) -> (C, L, J, B), then (B, C, J, L)
        prof = self._tiers[tier]
        mu_t = np.ascontiguousarray(mu.transpose(1, 2, 0))
        s = np.empty((*prof.shape[:3], ratio.size))
        for c in range(prof.shape[0]):  # 2-D products: broadcast matmul bypasses BLAS
            for il in range(prof.shape[1]):
                np.matmul(prof[c, il], mu_t[il], out=s[c, il])
        s = s.transpose(3, 0, 2, 1)
        if self.profiles.shape[0] == 1:
            return s[:, 0]
        t = np.zeros(ratio.shape) if offset_rad is None else np.asarray(offset_rad, float)
        t = t / self.incidence_step_rad
        w = np.stack([0.5 * t * (t - 1), 1.0 - t * t, 0.5 * t * (t + 1)], axis=1)  # (B, 3)
        return np.einsum("bcjl,bc->bjl", s, w)

    def band(self, ratio: Any, offset_rad: Any = None, *, tier: int | None = None) -> np.ndarray:
        """Band-weighted BRDF :math:`m_j = \\sum_l w_l f_{jl}`, (n_batch, n_dir), 1/sr."""
        return self.brdf(ratio, offset_rad, tier=tier) @ self.spectral_weights


def model_error(model: ForwardModel, ratio: float, sigma: np.ndarray, *, offset_rad: Any = None,
                scale: float = 1.0) -> np.ndarray:
    """Estimated discretisation error ||delta m / sigma|| of each radial tier at one source.

    The error of tier t is estimated as ``m_t - m_0`` plus the error of the finest tier itself,
    ``(m_1 - m_0) / 3`` (linear binning converges as the square of the node spacing, so
    ``e_1 = 4 e_0`` and ``m_1 - m_0 = 3 e_0``).

    Parameters
    ----------
    model : ForwardModel
        The model.
    ratio : float
        rho/s of the source.
    sigma : (n_dir,) ndarray
        Noise standard deviation of each point (unit of ``scale * band``).
    offset_rad : float, optional
        Incidence offset.
    scale : float
        Intensity scale of the data.

    Returns
    -------
    (n_tiers,) ndarray of float
        The error norm of each tier (tier 0 included).
    """
    off = None if offset_rad is None else [float(offset_rad)]
    n_t = len(model._tiers)
    m = np.stack([model.band([ratio], off, tier=t)[0] for t in range(n_t)]) * scale
    sig = np.asarray(sigma, float)
    e0 = 0.0 if n_t < 2 else float(np.linalg.norm((m[1] - m[0]) / sig)) / 3.0
    return np.array([e0] + [float(np.linalg.norm((m[t] - m[0]) / sig)) + e0
                            for t in range(1, n_t)])


def tune_tiers(model: ForwardModel, ratio: float, sigma: np.ndarray, *,
               tolerance: float = MODEL_TOLERANCE, offset_rad: Any = None,
               scale: float = 1.0) -> tuple[ForwardModel, float]:
    """The model with the coarsest tiers whose error at ``ratio`` is within ``tolerance``.

    Returns the model with ``tier_fraction`` set (the node spacing, in coherence radii, of the
    chosen tier at ``ratio``; larger sources then get proportionally finer tiers) and the
    error norm of that tier (see :func:`model_error`); the error of the finest tier where no
    tier meets the tolerance.
    """
    err = model_error(model, ratio, sigma, offset_rad=offset_rad, scale=scale)
    ok = np.flatnonzero(err <= tolerance)
    # never coarser than the default (bin_fraction) tier: the walkers move away from ratio
    t = min(int(ok.max()) if ok.size else 0, model.tier(ratio, fraction=model.bin_fraction))
    frac = model.radial_step_m * 2**t / model.coherence_radius(ratio) * (1.0 + 1e-9)
    return replace(model, tier_fraction=frac), float(err[t])


# -- priors ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Prior:
    """A one-dimensional prior on a positive length (metres).

    Parameters
    ----------
    kind : {"loguniform", "uniform", "normal"}
        Log-uniform on [a, b]; uniform on [a, b]; normal with mean a and sd b (truncated to
        positive values).
    a, b : float
        Bounds (or mean, sd), metres.
    """

    kind: str
    a: float
    b: float

    def __post_init__(self) -> None:
        if self.kind not in ("loguniform", "uniform", "normal"):
            raise ScatterkitValueError(f"unknown prior kind {self.kind!r}; expected "
                                       "'loguniform', 'uniform' or 'normal'")
        a, b = float(self.a), float(self.b)
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ScatterkitValueError(f"prior bounds must be finite, got {a!r}, {b!r}")
        if self.kind != "normal" and not (0 < a < b):
            raise ScatterkitValueError(
                f"a {self.kind} prior needs 0 < low < high (metres), got {a!r}..{b!r}")
        if self.kind == "normal" and not (b > 0 and a + 5 * b > 0):
            raise ScatterkitValueError(f"a normal prior needs sd > 0 and mostly positive "
                                       f"support, got mean {a!r}, sd {b!r}")

    @classmethod
    def parse(cls, text: str) -> Prior:
        """``LO:HI`` (log-uniform), ``uniform:LO:HI`` or ``normal:MEAN,SD``; lengths with units."""
        from .units import parse_length

        t = str(text).strip()
        try:
            if t.startswith("normal:"):
                mean, sd = t.split(":", 1)[1].split(",")
                return cls("normal", parse_length(mean), parse_length(sd))
            kind = "loguniform"
            if t.startswith(("uniform:", "loguniform:")):
                kind, t = t.split(":", 1)
            lo, hi = t.split(":")
            return cls(kind, parse_length(lo), parse_length(hi))
        except ValueError as exc:
            if isinstance(exc, ScatterkitValueError) and "prior" in str(exc):
                raise
            raise ScatterkitValueError(
                f"cannot read the prior {text!r}: use LO:HI (log-uniform, e.g. 0.1mm:5cm), "
                f"uniform:LO:HI or normal:MEAN,SD ({exc})") from None

    @property
    def bounds_m(self) -> tuple[float, float]:
        """Support (metres)."""
        if self.kind == "normal":
            return max(self.a - 8 * self.b, 1e-300), self.a + 8 * self.b
        return float(self.a), float(self.b)

    def log_density_ln(self, x_ln: np.ndarray) -> np.ndarray:
        """Log density of :math:`\\ln x` (the sampled coordinate), up to a constant."""
        lo, hi = self.bounds_m
        x = np.exp(x_ln)
        inside = (x >= lo) & (x <= hi)
        if self.kind == "loguniform":
            out = np.zeros_like(x_ln)
        elif self.kind == "uniform":
            out = x_ln.copy()  # p(ln x) = p(x) x
        else:
            out = -0.5 * ((x - self.a) / self.b) ** 2 + x_ln
        return np.where(inside, out, -np.inf)

    def sample_ln(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draws of :math:`\\ln x` from the prior."""
        lo, hi = self.bounds_m
        if self.kind == "loguniform":
            return rng.uniform(math.log(lo), math.log(hi), n)
        if self.kind == "uniform":
            return np.log(rng.uniform(lo, hi, n))
        x = self.a + self.b * rng.standard_normal(4 * n + 16)
        return np.log(x[x > 0][:n])


# -- the posterior -------------------------------------------------------------------------
@dataclass(eq=False)
class _Block:
    """Parameters of one data set inside the parameter vector."""

    scale: int | None
    noise: int | None
    offset: int | None
    scale_centre: float


class _LogPosterior:
    """Vectorised log posterior over walkers; picklable (installed once per pool worker)."""

    def __init__(self, models: Sequence[ForwardModel], data: Sequence[Measurement],
                 offsets_m: np.ndarray, prior_rho: Prior, prior_s: Prior, likelihood: str,
                 noise: str, max_incidence_offset_rad: float, u_max: float) -> None:
        self.models = list(models)
        self.data = list(data)
        self.offsets = np.asarray(offsets_m, float)
        self.prior_rho, self.prior_s = prior_rho, prior_s
        self.likelihood, self.noise = likelihood, noise
        self.max_offset = float(max_incidence_offset_rad)
        self.u_max = float(u_max)
        self.names = ["ln_source_radius", "ln_source_distance"]
        self.blocks: list[_Block] = []
        for i, m in enumerate(data):
            blk = _Block(None, None, None, 0.0)
            if not m.calibrated:
                blk.scale = len(self.names)
                self.names.append(f"ln_scale_{i}")
            if likelihood == "gaussian" and m.sigma is None:
                blk.noise = len(self.names)
                self.names.append(f"ln_noise_{i}")
            if self.max_offset > 0:
                blk.offset = len(self.names)
                self.names.append(f"incidence_offset_rad_{i}")
            self.blocks.append(blk)
        self.lgamma = [None] * len(data)
        if likelihood == "poisson":
            from scipy.special import gammaln

            for i, m in enumerate(data):
                if np.any(m.value < 0):
                    raise ScatterkitValueError(f"{m.name}: Poisson counts must be >= 0")
                self.lgamma[i] = float(np.sum(gammaln(m.value + 1.0)))

    @property
    def ndim(self) -> int:
        return len(self.names)

    def ratios(self, x: np.ndarray) -> np.ndarray:
        """rho / (s + offset_i): (n_batch, n_data)."""
        rho = np.exp(x[:, 0])[:, None]
        s = np.exp(x[:, 1])[:, None] + self.offsets[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(s > 0, rho / s, np.inf)

    def predict(self, x: np.ndarray, i: int) -> np.ndarray:
        """Model of data set i (including its scale), (n_batch, n_points)."""
        blk = self.blocks[i]
        u = self.ratios(x)[:, i]
        off = x[:, blk.offset] if blk.offset is not None else None
        m = self.models[i].band(np.clip(u, 0.0, 0.999999), off)
        if blk.scale is not None:
            m = m * np.exp(x[:, blk.scale])[:, None]
        return m

    def log_prior(self, x: np.ndarray) -> np.ndarray:
        lp = self.prior_rho.log_density_ln(x[:, 0]) + self.prior_s.log_density_ln(x[:, 1])
        u = self.ratios(x)
        ok = np.all((u > 0) & (u < min(self.u_max, 1.0)), axis=1)
        for blk in self.blocks:
            if blk.scale is not None:
                ok &= np.abs(x[:, blk.scale] - blk.scale_centre) < 23.0  # flat in ln, e^+-23
            if blk.noise is not None:
                ok &= (x[:, blk.noise] > math.log(1e-6)) & (x[:, blk.noise] < math.log(10.0))
            if blk.offset is not None:
                ok &= np.abs(x[:, blk.offset]) <= self.max_offset
        return np.where(ok, lp, -np.inf)

    def log_likelihood(self, x: np.ndarray) -> np.ndarray:
        total = np.zeros(x.shape[0])
        for i, d in enumerate(self.data):
            blk = self.blocks[i]
            mod = self.predict(x, i)
            if self.likelihood == "poisson":
                lam = np.maximum(mod, 1e-300)
                total += (d.value * np.log(lam) - lam).sum(axis=1) - self.lgamma[i]
                continue
            if d.sigma is not None:
                sig = np.broadcast_to(d.sigma, mod.shape)
            elif self.noise == "relative":
                f = np.exp(x[:, blk.noise])[:, None]
                floor = 1e-6 * np.max(np.abs(d.value))
                sig = f * (np.abs(mod) + floor)
            else:
                sig = np.exp(x[:, blk.noise])[:, None] * np.max(np.abs(d.value)) * np.ones_like(
                    mod)
            r = (d.value - mod) / sig
            total += -0.5 * np.sum(r * r, axis=1) - np.sum(np.log(sig), axis=1)
        return total

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(np.asarray(x, dtype=float))
        lp = self.log_prior(x)
        ok = np.isfinite(lp)
        out = np.full(x.shape[0], -np.inf)
        if ok.any():
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                ll = self.log_likelihood(x[ok])
            out[ok] = np.where(np.isfinite(ll), lp[ok] + ll, -np.inf)
        return out


_WORKER: dict[str, Any] = {}


def _install(logp: _LogPosterior) -> None:
    _WORKER["logp"] = logp


def _worker_logp(x: np.ndarray) -> np.ndarray:
    return _WORKER["logp"](x)


class _PooledLogPosterior:
    """Vectorised log posterior that splits the walkers over a pool of processes.

    The (large) forward models reach each worker once, through the pool initializer; each call
    sends only the walkers' positions.
    """

    def __init__(self, pool: Any, n_workers: int) -> None:
        self.pool, self.n = pool, n_workers

    def __call__(self, x: np.ndarray) -> np.ndarray:
        parts = np.array_split(np.atleast_2d(x), self.n)
        return np.concatenate(self.pool.map(_worker_logp, parts))


# -- result ---------------------------------------------------------------------------------
@dataclass(eq=False)
class FitResult:
    """Posterior samples, diagnostics and the identifiability statement of :func:`fit`.

    Attributes
    ----------
    samples : dict of str to (n_walkers, n_draws) ndarray
        Post-burn-in, thinned draws: ``source_radius_m``, ``source_distance_m``,
        ``angular_radius`` (rho/s), ``coherence_radius_m`` (at ``reference_wavelength_m``) and
        the nuisance parameters.
    log_prob : (n_walkers, n_draws) ndarray
        Log posterior of the draws.
    tau : (n_dim,) ndarray
        Integrated autocorrelation times (steps) of the sampled coordinates.
    names : list of str
        Names of the sampled coordinates.
    n_steps, burn_in, thin : int
        Chain length, discarded steps, thinning.
    acceptance_fraction : float
        Mean acceptance fraction of the walkers.
    ess : dict of str to float
        Effective sample sizes (ArviZ bulk ESS, walkers as chains).
    converged : bool
        The chain is longer than ``50 tau`` and tau has stabilised.
    identifiability : str
        Plain-words statement of what the data constrain.
    degenerate : bool
        True when only rho/s is constrained (one distance, no absolute source output).
    """

    samples: dict[str, np.ndarray]
    log_prob: np.ndarray
    tau: np.ndarray
    names: list[str]
    n_steps: int
    burn_in: int
    thin: int
    acceptance_fraction: float
    ess: dict[str, float]
    converged: bool
    identifiability: str
    degenerate: bool
    reference_wavelength_m: float
    data: list[Measurement]
    predictive: list[np.ndarray]
    message: str = ""
    seconds: float = 0.0
    attrs: dict[str, Any] = field(default_factory=dict)

    #: Variables reported in the summary.
    SUMMARY_VARIABLES = ("source_radius_m", "source_distance_m", "angular_radius",
                         "coherence_radius_m")

    def summary(self) -> dict[str, Any]:
        """The summary mapping (what ``summary.json`` holds).

        Each of ``source_radius_m``, ``source_distance_m``, ``angular_radius`` and
        ``coherence_radius_m`` maps to ``{"median", "q2.5", "q16", "q84", "q97.5"}``; plus
        ``tau`` (per sampled coordinate, steps), ``n_steps``, ``acceptance_fraction``,
        ``converged``, ``ess``, ``burn_in``, ``thin``, ``identifiability`` and
        ``model_error_sd`` (per data set, the forward model's discretisation error at the
        best fit as the norm of its residual in noise standard deviations; below
        ``MODEL_TOLERANCE``).
        """
        out: dict[str, Any] = {}
        for name in self.SUMMARY_VARIABLES:
            q = np.percentile(self.samples[name].ravel(), [50, 2.5, 16, 84, 97.5])
            out[name] = dict(zip(("median", "q2.5", "q16", "q84", "q97.5"),
                                 (float(v) for v in q), strict=True))
        out["coherence_radius_m"]["wavelength_m"] = self.reference_wavelength_m
        out["tau"] = {n: float(t) for n, t in zip(self.names, self.tau, strict=True)}
        out["n_steps"] = int(self.n_steps)
        out["burn_in"] = int(self.burn_in)
        out["thin"] = int(self.thin)
        out["acceptance_fraction"] = float(self.acceptance_fraction)
        out["ess"] = {k: float(v) for k, v in self.ess.items()}
        out["converged"] = bool(self.converged)
        out["identifiability"] = self.identifiability
        if "model_error_sd" in self.attrs:
            out["model_error_sd"] = [float(e) for e in self.attrs["model_error_sd"]]
        if self.message:
            out["warning"] = self.message
        return out

    def to_inference_data(self) -> Any:
        """ArviZ InferenceData: posterior, sample_stats, observed_data, posterior_predictive."""
        az = _arviz()
        n_w = self.log_prob.shape[0]
        post = {k: v for k, v in self.samples.items()}
        obs = {f"value_{i}": d.value for i, d in enumerate(self.data)}
        pred = {f"value_{i}": p[None] for i, p in enumerate(self.predictive)}
        dims = {f"value_{i}": [f"point_{i}"] for i in range(len(self.data))}
        attrs = {"tau_max": float(np.max(self.tau)), "n_steps": self.n_steps,
                 "burn_in": self.burn_in, "thin": self.thin,
                 "acceptance_fraction": self.acceptance_fraction,
                 "converged": int(self.converged), "identifiability": self.identifiability,
                 "n_walkers": n_w, "reference_wavelength_m": self.reference_wavelength_m,
                 "inference_library": "emcee", **self.attrs}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            idata = az.from_dict(posterior=post, sample_stats={"lp": self.log_prob},
                                 observed_data=obs, posterior_predictive=pred, dims=dims,
                                 attrs=attrs)
        units = {"source_radius_m": "m", "source_distance_m": "m", "angular_radius": "1",
                 "coherence_radius_m": "m"}
        for k, unit in units.items():
            idata.posterior[k].attrs["units"] = unit
        return idata

    def to_netcdf(self, path: str | Path) -> None:
        """Write the InferenceData (netCDF-4 groups, h5netcdf engine)."""
        self.to_inference_data().to_netcdf(str(path), engine="h5netcdf")

    def corner_plot(self, path: str | Path | None = None) -> Any:
        """Corner plot of log10 rho, log10 s and log10 rho/s; the ridge shows as a line."""
        plt = _pyplot()
        keys = [("source_radius_m", r"$\log_{10}\rho$ [m]"),
                ("source_distance_m", r"$\log_{10}s$ [m]"),
                ("angular_radius", r"$\log_{10}\rho/s$")]
        cols = [np.log10(self.samples[k].ravel()) for k, _ in keys]
        n = len(cols)
        fig, axes = plt.subplots(n, n, figsize=(7.5, 7.5))
        for i in range(n):
            for j in range(n):
                ax = axes[i, j]
                if j > i:
                    ax.set_axis_off()
                    continue
                if i == j:
                    ax.hist(cols[i], bins=40, color="0.3", histtype="step")
                    for q in np.percentile(cols[i], [16, 50, 84]):
                        ax.axvline(q, color="C0", lw=0.8, ls="--")
                    ax.set_yticks([])
                else:
                    ax.hist2d(cols[j], cols[i], bins=40, cmap="Greys")
                if i == n - 1:
                    ax.set_xlabel(keys[j][1])
                if j == 0 and i > 0:
                    ax.set_ylabel(keys[i][1])
        med = np.percentile(self.samples["angular_radius"], [2.5, 50, 97.5])
        fig.suptitle(f"rho/s = {med[1]:.4g} (95 %: {med[0]:.4g} .. {med[2]:.4g})", fontsize=10)
        fig.text(0.45, 0.72, _wrap(self.identifiability, 48), fontsize=8, va="top")
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=120)
        return fig

    def predictive_plot(self, path: str | Path | None = None) -> Any:
        """Data against the posterior-predictive band of the model, one panel per data set."""
        plt = _pyplot()
        n = len(self.data)
        fig, axes = plt.subplots(n, 1, figsize=(7, 2.8 * n), squeeze=False)
        for i, (d, pred) in enumerate(zip(self.data, self.predictive, strict=True)):
            ax = axes[i, 0]
            order = np.argsort(d.u * math.cos(d.phi_i_rad) + d.v * math.sin(d.phi_i_rad))
            q = np.percentile(pred, [2.5, 16, 50, 84, 97.5], axis=0)[:, order]
            x = np.arange(d.size)
            ax.fill_between(x, q[0], q[4], color="C0", alpha=0.2, label="model 95 %")
            ax.fill_between(x, q[1], q[3], color="C0", alpha=0.4, label="model 68 %")
            ax.plot(x, q[2], color="C0", lw=0.8)
            yerr = None if d.sigma is None else d.sigma[order]
            ax.errorbar(x, d.value[order], yerr=yerr, fmt=".", ms=3, color="k", lw=0.5,
                        label="data")
            ax.set_yscale("log" if np.all(d.value > 0) else "linear")
            ax.set_ylabel(d.name or f"data set {i}")
            ax.set_xlabel("point, ordered along the plane of incidence")
            ax.legend(fontsize=7)
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=120)
        return fig


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width))


def _arviz() -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        import arviz

    return arviz


def _pyplot() -> Any:
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# -- the fit --------------------------------------------------------------------------------
def _initial_point(logp: _LogPosterior, rng: np.random.Generator) -> np.ndarray:
    """Best point of a (ln rho, ln s) grid with profiled nuisances, polished by Nelder-Mead."""
    from scipy import optimize

    lo_r, hi_r = (math.log(b) for b in logp.prior_rho.bounds_m)
    lo_s, hi_s = (math.log(b) for b in logp.prior_s.bounds_m)
    gr, gs = np.meshgrid(np.linspace(lo_r, hi_r, 48), np.linspace(lo_s, hi_s, 48))
    x = np.zeros((gr.size, logp.ndim))
    x[:, 0], x[:, 1] = gr.ravel(), gs.ravel()
    u = logp.ratios(x)
    keep = np.all((u > 0) & (u < min(logp.u_max, 1.0)), axis=1)
    x = x[keep]
    if x.shape[0] == 0:
        raise ScatterkitValueError("the priors on rho and s leave no source with rho < s")
    for i, d in enumerate(logp.data):
        blk = logp.blocks[i]
        if blk.offset is not None:
            x[:, blk.offset] = 0.0
        model = logp.models[i].band(np.clip(u[keep, i], 0, 0.999999))
        if blk.scale is not None:
            if d.sigma is not None:
                w = 1.0 / d.sigma**2
            elif logp.likelihood == "gaussian" and logp.noise == "absolute":
                w = np.ones_like(d.value)
            else:  # relative noise (or Poisson counts): weight by the data's own size
                w = 1.0 / np.maximum(np.abs(d.value), 1e-150 * np.max(np.abs(d.value))) ** 2
            num = (model * d.value * w).sum(1)
            den = (model * model * w).sum(1)
            sc = np.where((num > 0) & (den > 0), num / np.where(den > 0, den, 1), 1.0)
            x[:, blk.scale] = np.log(sc)
            model = model * sc[:, None]
        if blk.noise is not None:
            if logp.noise == "relative":
                rel = (d.value - model) / np.maximum(np.abs(model), 1e-300)
                f = np.sqrt(np.mean(rel * rel, axis=1))
            else:
                f = np.sqrt(np.mean((d.value - model) ** 2, axis=1)) / np.max(np.abs(d.value))
            x[:, blk.noise] = np.log(np.clip(f, 2e-6, 5.0))
    for blk in logp.blocks:
        if blk.scale is not None:
            blk.scale_centre = float(np.median(x[:, blk.scale]))
    vals = logp(x)
    if not np.any(np.isfinite(vals)):
        raise ScatterkitValueError("the posterior is zero everywhere on the prior grid: the "
                                   "priors exclude every source the data allow")
    best = x[int(np.nanargmax(vals))]

    def neg(p: np.ndarray) -> float:
        v = float(logp(p[None, :])[0])
        return -v if np.isfinite(v) else 1e300

    res = optimize.minimize(neg, best, method="Nelder-Mead",
                            options={"maxiter": 400 * logp.ndim, "xatol": 1e-4, "fatol": 1e-3})
    return res.x if res.fun < neg(best) else best


def _point_sigma(logp: _LogPosterior, x: np.ndarray, i: int) -> np.ndarray:
    """Noise standard deviation of each point of data set i at the parameters x (n_dim,)."""
    d, blk = logp.data[i], logp.blocks[i]
    mod = logp.predict(x[None, :], i)[0]
    if logp.likelihood == "poisson":
        return np.sqrt(np.maximum(mod, 1.0))
    if d.sigma is not None:
        return d.sigma
    f = math.exp(float(x[blk.noise]))  # type: ignore[index]
    if logp.noise == "relative":
        return f * (np.abs(mod) + 1e-6 * np.max(np.abs(d.value)))
    return np.full(d.size, f * float(np.max(np.abs(d.value))))


def _tune_models(logp: _LogPosterior, best: np.ndarray,
                 build: Callable[..., ForwardModel]) -> list[float]:
    """Make each forward model exact to MODEL_TOLERANCE (in noise units) at the best point.

    Picks the coarsest radial tier whose discretisation error is within the tolerance and, if
    even the finest nodes miss it, rebuilds the model with finer nodes (a quarter of the
    spacing: a sixteenth of the error). With an incidence offset, checks the quadratic
    interpolation in theta_i against a full recompute half-way between its nodes (where its
    error is largest but for the ends) and warns if it errs by more than the tolerance.
    Returns the error norms (||delta m / sigma||) of the radial binning.
    """
    errors = []
    u = logp.ratios(best[None, :])[0]
    for i, d in enumerate(logp.data):
        blk = logp.blocks[i]
        off = float(best[blk.offset]) if blk.offset is not None else None
        scale = math.exp(float(best[blk.scale])) if blk.scale is not None else 1.0
        sigma = _point_sigma(logp, best, i)
        model = logp.models[i]
        tuned, err = tune_tiers(model, float(u[i]), sigma, offset_rad=off, scale=scale)
        bin_fraction = model.bin_fraction
        while err > MODEL_TOLERANCE and bin_fraction > 0.02 / 64:
            bin_fraction /= 4
            finer = build(d, bin_fraction)
            if finer.radial_step_m >= 0.99 * model.radial_step_m:
                break  # limited by the pitch or max_nodes
            model = finer
            tuned, err = tune_tiers(model, float(u[i]), sigma, offset_rad=off, scale=scale)
        if err > MODEL_TOLERANCE:
            warnings.warn(
                f"{d.name or f'data set {i}'}: the forward model's discretisation error is "
                f"{err:.2g} noise standard deviations (norm over the points), more than "
                f"{MODEL_TOLERANCE}: the posterior may be biased by up to that many standard "
                "deviations", ScatterkitWarning, stacklevel=3)
        if tuned.incidence_step_rad > 0:
            half = 0.5 * tuned.incidence_step_rad
            direct = build(replace(d, theta_i_rad=d.theta_i_rad + half), tuned.bin_fraction,
                           0.0).band([float(u[i])], tier=0)[0]
            interp = tuned.band([float(u[i])], [half], tier=0)[0]
            e_inc = float(np.linalg.norm((interp - direct) * scale / sigma))
            if e_inc > MODEL_TOLERANCE:
                warnings.warn(
                    f"{d.name or f'data set {i}'}: the interpolation of the forward model "
                    f"between incidences {math.degrees(tuned.incidence_step_rad):.3g} deg "
                    f"apart errs by {e_inc:.2g} noise standard deviations (norm over the "
                    f"points) half-way, more than {MODEL_TOLERANCE}: fit a smaller incidence "
                    "offset (the error falls as its cube or faster)",
                    ScatterkitWarning, stacklevel=3)
        logp.models[i] = tuned
        errors.append(err)
    return errors


def _initial_ensemble(logp: _LogPosterior, best: np.ndarray, n_walkers: int, degenerate: bool,
                      rng: np.random.Generator) -> np.ndarray:
    """Walkers around the optimum; spread along the rho/s ridge over the prior if degenerate."""
    p0 = best[None, :] + 1e-3 * rng.standard_normal((n_walkers, logp.ndim))
    if degenerate:
        ln_u = best[0] - best[1]
        draws = logp.prior_s.sample_ln(rng, 64 * n_walkers)
        trial = np.tile(best, (draws.size, 1))
        trial[:, 1] = draws
        trial[:, 0] = draws + ln_u
        ok = np.isfinite(logp.log_prior(trial))
        if ok.sum() >= n_walkers:
            pick = rng.choice(np.flatnonzero(ok), n_walkers, replace=False)
            p0[:, :2] = trial[pick, :2] + 1e-3 * rng.standard_normal((n_walkers, 2))
    for blk in logp.blocks:
        if blk.offset is not None:
            p0[:, blk.offset] = np.clip(p0[:, blk.offset], -0.9 * logp.max_offset,
                                        0.9 * logp.max_offset)
    bad = ~np.isfinite(logp(p0))
    tries = 0
    while bad.any() and tries < 50:
        p0[bad] = best + 1e-4 * rng.standard_normal((int(bad.sum()), logp.ndim))
        bad = ~np.isfinite(logp(p0))
        tries += 1
    if bad.any():
        raise ScatterkitValueError("could not place the walkers inside the prior support")
    return p0


def fit(
    data: Measurement | Sequence[Measurement],
    surface: Any,
    *,
    material: Any = "aluminium",
    distance_offsets_m: Sequence[float] | None = None,
    prior_rho: Prior | str = "0.1mm:5cm",
    prior_s: Prior | str = "1cm:10m",
    n_walkers: int = 32,
    max_steps: int = 20000,
    check_every: int = 500,
    seed: int | None = None,
    likelihood: str = "gaussian",
    noise: str = "relative",
    incidence_offset_deg: float = 0.0,
    kernel: str = "ball",
    window: str = "hann",
    rtol: float = 0.01,
    reference_wavelength_m: float = 550e-9,
    n_processes: int = 0,
    progress: bool = False,
    n_predictive: int = 200,
) -> FitResult:
    """Posterior of the source radius and distance from one or several measured lobes.

    Parameters
    ----------
    data : Measurement or sequence of Measurement
        The measured lobes (all of the same surface; each with its own incidence and band).
    surface : HeightMap
        The known patch.
    material : Material, str or complex
        Its material.
    distance_offsets_m : sequence of float, optional
        Known displacement of the source along its line of sight for each data set, relative to
        the reference distance ``s``: :math:`s_i = s + \\Delta_i` (metres). Default all 0.
    prior_rho, prior_s : Prior or str
        Priors on the radius and distance (``"0.1mm:5cm"`` is log-uniform); ``s > rho`` is
        enforced for every data set.
    n_walkers : int
        Walkers of the ensemble (>= 2 n_dim).
    max_steps : int
        Step limit.
    check_every : int
        Steps between autocorrelation checks.
    seed : int, optional
        Random seed (initialisation and moves).
    likelihood : {"gaussian", "poisson"}
        Gaussian (default) or Poisson for photon counts (then every data set has a free scale:
        counts per unit BRDF, unless calibrated).
    noise : {"relative", "absolute"}
        Gaussian noise model where the data carry no sigma: one relative level per data set
        (sigma_j = f |model_j|) or one absolute level (sigma = f max|data|).
    incidence_offset_deg : float
        Largest incidence-angle offset to fit per data set, degrees (0: none). The forward
        model is then precomputed at three incidences and interpolated quadratically.
    kernel, window, rtol : str, str, float
        Source model, field window and level tolerance (as :func:`scatterkit.brdf`).
    reference_wavelength_m : float
        Wavelength at which the coherence radius is reported, metres.
    n_processes : int
        Split the walkers over this many worker processes (0: none). Each likelihood call is
        well under a millisecond, so this only pays for large models.
    progress : bool
        Show a progress bar.
    n_predictive : int
        Posterior draws used for the predictive band.

    Returns
    -------
    FitResult

    Raises
    ------
    ScatterkitValueError
        Bad options, priors that exclude every source, a patch too small to resolve the lobe,
        directions the map cannot resolve.

    Warns
    -----
    ConvergenceWarning
        When the chain is shorter than 50 autocorrelation times: its numbers are not to be
        trusted.

    Notes
    -----
    The sampled coordinates are :math:`\\ln\\rho`, :math:`\\ln s` and per data set
    :math:`\\ln` scale, :math:`\\ln` noise level and the incidence offset (as applicable). With
    one distance the posterior is a ridge :math:`\\rho/s = u`, straight in these coordinates,
    which the affine-invariant moves of emcee follow without trouble.
    """
    import emcee

    from .heightmap import HeightMap
    from .source import KERNELS

    t0 = time.perf_counter()
    data = [data] if isinstance(data, Measurement) else list(data)
    if not data:
        raise ScatterkitValueError("no data set given")
    if not isinstance(surface, HeightMap):
        from scatterkit.data_formats import read

        surface = read(surface)
    if likelihood not in LIKELIHOODS:
        raise ScatterkitValueError(f"likelihood must be one of {LIKELIHOODS}, got {likelihood!r}")
    if noise not in NOISE_MODELS:
        raise ScatterkitValueError(f"noise must be one of {NOISE_MODELS}, got {noise!r}")
    offsets = np.zeros(len(data)) if distance_offsets_m is None else np.asarray(
        distance_offsets_m, dtype=float)
    if offsets.shape != (len(data),) or not np.all(np.isfinite(offsets)):
        raise ScatterkitValueError(
            f"give one distance offset per data set ({len(data)}), got {distance_offsets_m!r}")
    p_rho = prior_rho if isinstance(prior_rho, Prior) else Prior.parse(prior_rho)
    p_s = prior_s if isinstance(prior_s, Prior) else Prior.parse(prior_s)
    r_lo, r_hi = p_rho.bounds_m
    s_lo, s_hi = p_s.bounds_m
    s_min_i = s_lo + offsets.min()
    if r_lo >= s_hi + offsets.min() or s_hi + offsets.min() <= 0:
        raise ScatterkitValueError(
            f"the priors exclude every source: rho >= {r_lo:.3g} m but s + offset <= "
            f"{s_hi + offsets.min():.3g} m, and the source must not enclose the surface (s > rho)")
    u_max = min(0.999, r_hi / max(s_min_i, r_lo * 1.0001, 1e-300))
    u_min = r_lo / (s_hi + offsets.max())
    if n_walkers < 4 or max_steps < 1 or check_every < 1:
        raise ScatterkitValueError("n_walkers >= 4, max_steps >= 1 and check_every >= 1 needed")
    lam_max = max(float(d.wavelengths_m.max()) for d in data)
    size = float(min(surface.size_m))
    d_c_largest = KERNELS[kernel].first_zero / (2 * math.pi / lam_max * u_max)
    if d_c_largest > 0.5 * size:
        raise ScatterkitValueError(
            f"the surface patch ({size * 1e6:.3g} um) is too small to resolve the lobe: even the "
            f"largest source the priors allow (rho/s = {u_max:.3g}) has a coherence radius of "
            f"{d_c_largest * 1e6:.3g} um, more than half the patch, so the lobe is the patch's "
            "own speckle/diffraction pattern whatever the source; use a larger patch")
    theta_off = math.radians(float(incidence_offset_deg))
    rng = np.random.default_rng(seed)

    def build(d: Measurement, bin_fraction: float = 0.02,
              incidence_offset_rad: float | None = None) -> ForwardModel:
        off = theta_off if incidence_offset_rad is None else incidence_offset_rad
        return ForwardModel.build(surface, d, material=material, u_max=u_max, window=window,
                                  rtol=rtol, kernel=kernel, incidence_offset_rad=off,
                                  bin_fraction=bin_fraction)

    models = [build(d) for d in data]
    logp = _LogPosterior(models, data, offsets, p_rho, p_s, likelihood, noise, theta_off,
                         u_max)
    degenerate = bool(np.unique(offsets).size == 1)
    best = _initial_point(logp, rng)
    model_errors = _tune_models(logp, best, build)
    ndim = logp.ndim
    if n_walkers < 2 * ndim:
        raise ScatterkitValueError(f"n_walkers must be at least 2 x {ndim} parameters")
    p0 = _initial_ensemble(logp, best, n_walkers, degenerate, rng)

    pool = None
    log_prob: Callable[[np.ndarray], np.ndarray] = logp
    if n_processes and n_processes > 1:
        import multiprocessing as mp

        pool = mp.get_context("spawn" if mp.get_start_method() != "fork" else "fork").Pool(
            n_processes, initializer=_install, initargs=(logp,))
        log_prob = _PooledLogPosterior(pool, n_processes)
    sampler = emcee.EnsembleSampler(n_walkers, ndim, log_prob, vectorize=True)
    # emcee draws its moves from its own RandomState: seed it for reproducible chains
    sampler._random = np.random.RandomState(int(rng.integers(2**31)))
    bar, task = _bar(progress, max_steps)
    state: Any = p0
    old_tau = np.full(ndim, np.inf)
    converged = False
    n = 0
    tau = np.full(ndim, np.nan)
    try:
        while n < max_steps:
            steps = min(check_every, max_steps - n)
            for _ in sampler.sample(state, iterations=steps, skip_initial_state_check=True):
                pass
            state = sampler.get_last_sample()
            n += steps
            if bar is not None:
                bar.update(task, completed=n)
            tau = sampler.get_autocorr_time(tol=0, quiet=True)
            converged = bool(np.all(np.isfinite(tau)) and np.all(TAU_FACTOR * tau < n)
                             and np.all(np.abs(old_tau - tau) < 0.05 * tau))
            old_tau = tau
            if converged:
                break
    finally:
        if bar is not None:
            bar.stop()
        if pool is not None:
            pool.close()
            pool.join()
    tau_max = float(np.nanmax(tau)) if np.any(np.isfinite(tau)) else float(n)
    message = ""
    if not converged:
        need = math.ceil(TAU_FACTOR * tau_max)
        message = (
            f"the chain is too short to trust: {n} steps, but the autocorrelation time is "
            f"about {tau_max:.0f} steps and a reliable estimate needs more than "
            f"{TAU_FACTOR} x tau = {need} steps (and a stable tau). The intervals below may "
            f"be too narrow or off; rerun with max_steps of at least {max(2 * need, 2 * n)}")
        warnings.warn(message, ConvergenceWarning, stacklevel=2)
    burn = min(int(2 * tau_max), n // 2) if converged else n // 2
    thin = max(1, int(0.5 * np.nanmin(tau))) if np.all(np.isfinite(tau)) else 1
    chain = sampler.get_chain(discard=burn, thin=thin)  # (draws, walkers, dim)
    lp = sampler.get_log_prob(discard=burn, thin=thin)
    x = chain.transpose(1, 0, 2)  # (walkers, draws, dim)
    flat = x.reshape(-1, ndim)
    rho, s = np.exp(x[..., 0]), np.exp(x[..., 1])
    samples = {"source_radius_m": rho, "source_distance_m": s, "angular_radius": rho / s,
               "coherence_radius_m": KERNELS[kernel].first_zero * reference_wavelength_m
               / (2 * math.pi) * s / rho}
    for j, name in enumerate(logp.names[2:], start=2):
        samples[name] = x[..., j]
    for i, off in enumerate(offsets):
        if off != 0:
            samples[f"angular_radius_{i}"] = rho / (s + off)
    az = _arviz()
    ess: dict[str, float] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = az.convert_to_dataset({k: samples[k] for k in FitResult.SUMMARY_VARIABLES[:3]})
        ess_ds = az.ess(ds)
        for k in FitResult.SUMMARY_VARIABLES[:3]:
            ess[k] = float(ess_ds[k].values)
    ess["emcee_estimate"] = float(n_walkers * (n - burn) / max(tau_max, 1.0))
    pick = rng.choice(flat.shape[0], min(n_predictive, flat.shape[0]), replace=False)
    predictive = [logp.predict(flat[pick], i) for i in range(len(data))]
    u_q = np.percentile(samples["angular_radius"], [2.5, 50, 97.5])
    u_coh = KERNELS[kernel].first_zero / (2 * math.pi / lam_max * size)
    ident = _identifiability(degenerate, offsets, u_q, u_coh, u_min, u_max,
                             all(d.calibrated for d in data))
    return FitResult(
        samples=samples, log_prob=lp.T, tau=np.asarray(tau, float), names=logp.names,
        n_steps=n, burn_in=burn, thin=thin,
        acceptance_fraction=float(np.mean(sampler.acceptance_fraction)), ess=ess,
        converged=converged, identifiability=ident, degenerate=degenerate,
        reference_wavelength_m=float(reference_wavelength_m), data=data,
        predictive=predictive, message=message, seconds=time.perf_counter() - t0,
        attrs={"likelihood": likelihood, "noise_model": noise, "kernel": kernel,
               "window": window, "distance_offsets_m": offsets.tolist(),
               "prior_rho": f"{p_rho.kind}:{p_rho.a:.6g}:{p_rho.b:.6g}",
               "prior_s": f"{p_s.kind}:{p_s.a:.6g}:{p_s.b:.6g}",
               "radial_nodes": logp.models[0].n_nodes,
               "radial_step_m": logp.models[0].radial_step_m,
               "model_error_sd": model_errors,
               "precompute_s": float(sum(m.seconds for m in logp.models))},
    )


def _identifiability(degenerate: bool, offsets: np.ndarray, u_q: np.ndarray, u_coh: float,
                     u_min: float, u_max: float, calibrated: bool) -> str:
    parts = []
    if degenerate:
        parts.append(
            "In the far field the lobe depends on the source only through its angular radius "
            f"rho/s, so these data constrain rho/s = {u_q[1]:.4g} (95 %: {u_q[0]:.4g} .. "
            f"{u_q[2]:.4g}) and rho and s separately only through their priors: the corner "
            "plot shows a ridge along rho/s = const, and the intervals of rho and s reflect "
            "the prior ranges, not the measurement."
        )
        if calibrated:
            parts.append("Calibrated (absolute) BRDF data do not help: the BRDF does not "
                         "depend on s for a given rho/s; only a known source output would.")
        parts.append("Data at known source-distance offsets (--distance-offsets) break this.")
    else:
        parts.append(
            f"Data at {np.unique(offsets).size} known source distances (offsets "
            f"{', '.join(f'{o:.4g}' for o in offsets)} m) constrain rho and s separately: "
            "1/(rho/s) is linear in the offset, slope 1/rho.")
    # below u_coh the coherence radius exceeds the patch: the lobe then changes only through
    # the source image against the window's diffraction width, and the data may stop
    # constraining rho/s; say so only when the interval shows it (wide, or reaching the prior)
    if u_q[0] < u_coh and (u_q[2] > 2.0 * u_q[0] or u_q[0] < 2.0 * u_min):
        parts.append(
            f"Sources with rho/s below about {u_coh:.3g} are coherent over the whole patch; "
            "there the lobe barely changes with rho/s, and the lower end of the rho/s interval "
            "leans on the prior.")
    return " ".join(parts)


def _bar(enabled: bool, total: int) -> tuple[Any, Any]:
    if not enabled:
        return None, None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(TextColumn("MCMC"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                   TimeRemainingColumn(), transient=True)
    task = bar.add_task("mcmc", total=total)
    bar.start()
    return bar, task


def _fit_and_write(measurement: Measurement, surface: Any, outputs: dict[str, str | None],
                   fit_kwargs: dict[str, Any]) -> dict[str, Any]:
    """One independent fit, run in a worker: writes its files, returns its summary."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fit(measurement, surface, **fit_kwargs)
    if outputs.get("posterior"):
        result.to_netcdf(outputs["posterior"])
    if outputs.get("corner"):
        result.corner_plot(outputs["corner"])
    summary = result.summary()
    summary["warnings"] = [str(w.message) for w in caught]
    summary["identifiability"] = result.identifiability
    return summary


def fit_separately(
    data: Sequence[Measurement],
    surface: Any,
    *,
    outputs: Sequence[dict[str, str | None]] | None = None,
    scheduler: str | Any | None = None,
    workers: int | None = 0,
    **fit_kwargs: Any,
) -> list[dict[str, Any]]:
    """Fit several data sets independently (one posterior each), in parallel.

    The executor is the one of the BRDF tables (:func:`scatterkit.tables.make_executor`):
    in-process (``workers=0``, default), local processes (``workers=N``) or an existing Dask
    cluster (``scheduler=ADDRESS``). The surface is sent to each worker once.

    Parameters
    ----------
    data : sequence of Measurement
        The data sets; each is fitted on its own (no shared source distance).
    surface : HeightMap
        The known patch.
    outputs : sequence of dict, optional
        Per data set, the files to write: ``{"posterior": path, "corner": path}`` (either may
        be None).
    scheduler, workers
        Executor choice, as for :func:`scatterkit.tables.make_executor`.
    **fit_kwargs
        Passed to :func:`fit` (priors, walkers, steps, seed, ...). ``progress`` is forced off.

    Returns
    -------
    list of dict
        The :meth:`FitResult.summary` of each fit, in the order of ``data``, with its warnings
        and identifiability statement.
    """
    from .tables import make_executor

    data = list(data)
    if not data:
        raise ScatterkitValueError("fit_separately needs at least one data set")
    outputs = list(outputs) if outputs is not None else [{} for _ in data]
    if len(outputs) != len(data):
        raise ScatterkitValueError(f"{len(outputs)} output sets for {len(data)} data sets")
    fit_kwargs = {**fit_kwargs, "progress": False}
    with make_executor(scheduler=scheduler, workers=workers) as ex:
        shared = ex.share(surface)
        futures = [ex.submit(_fit_and_write, m, shared, dict(o), fit_kwargs)
                   for m, o in zip(data, outputs, strict=True)]
        return [f.result() for f in futures]
