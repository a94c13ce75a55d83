"""Wavefront curvature of a source at finite distance, applied in the 2-D engine (issue 15).

The BRDF of :mod:`scatterkit.lobe` assumes that every radiator of the source lights the patch
with a plane wave. A radiator at the source centre, at distance :math:`s` in direction
:math:`\\Omega'`, lights the point :math:`\\mathbf r = (x', y', 0)` of the mean plane with the
phase :math:`kR`, :math:`R = |s\\Omega' - \\mathbf r|`, and

.. math::

    kR = ks - k\\,\\Omega'\\cdot\\mathbf r + \\frac{k|\\Omega'\\times\\mathbf r|^2}{2s}
         + \\frac{k(\\Omega'\\cdot\\mathbf r)|\\Omega'\\times\\mathbf r|^2}{2s^2}
         + O(r^4/s^3).

The constant is irrelevant, the linear term is the plane wave the model already has (it feeds
:math:`\\mathbf G_0`), and the quadratic term is the curvature this module applies:

.. math::

    \\varphi(\\mathbf r) = \\frac{k}{2s}\\big(\\cos^2\\theta_i\\,x_\\parallel^2 + x_\\perp^2\\big),
    \\qquad x_\\parallel = \\mathbf r\\cdot(\\cos\\phi_i, \\sin\\phi_i),\\quad
    x_\\perp = \\mathbf r\\cdot(-\\sin\\phi_i, \\cos\\phi_i),

paraxial about the direction of the source centre: the coordinate in the plane of incidence
is foreshortened by :math:`\\cos\\theta_i` (with :math:`\\phi_i = 0`,
:math:`k(x'^2\\cos^2\\theta_i + y'^2)/2s`), the one across it is not. :math:`\\mathbf r` is
measured from the centre of the patch (the point the source direction is aimed at). The
transmission function becomes :math:`w\\,e^{i\\varphi}e^{-i\\gamma h}`: a complex,
direction-independent (but wavelength-dependent) factor of the window. The other radiators of
the source share it to first order in :math:`\\rho/s` (their own tilt is the coherence
:math:`\\mu` the model already has). Neglected, and small wherever the paraxial form is used:
the cubic term (at most :math:`\\varphi_{edge}\\,(a/s)\\sin\\theta_i` at the patch edge), the
:math:`1/R` amplitude variation (:math:`a\\sin\\theta_i/s`) and the change of the local
incidence angle in :math:`\\gamma h` (:math:`k h\\sin\\theta_i\\,a/s`).

The observation side needs no such factor: the BRDF is a far-field quantity (the detector at
infinity, :math:`D\\to\\infty` in :math:`e^{ik|\\hat e\\times\\mathbf r|^2/2D}`). A camera at a
finite distance would need its own; that is the renderer's business, not the BRDF's.

Choices (registry :data:`CURVATURE_MODES`): ``"off"`` (the far-field model), ``"on"`` (always
applied; needs the source distance) and ``"auto"`` (applied where the phase at the middle of the
patch edges, :func:`edge_phase`, exceeds :data:`AUTO_PHASE_RAD` at the shortest wavelength).
Both evaluation methods carry it
(:func:`evaluate_curved`): per wavelength, the response's window is replaced by the complex one
(the level autocorrelations are then per wavelength rather than shared, the cost measured in
``benchmarks/bench_curvature.py``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _fft
from .errors import ScatterkitValueError
from .response import FrequencyResponse

__all__ = [
    "AUTO_PHASE_RAD",
    "CURVATURE_MODES",
    "CurvatureDecision",
    "curvature_decision",
    "curvature_phase",
    "curvature_summary",
    "curved_response",
    "edge_phase",
    "evaluate_curved",
]

#: The curvature choices of :func:`scatterkit.lobe.evaluate` and :func:`scatterkit.brdf`.
CURVATURE_MODES = {
    "auto": "applied where the phase at the middle of the patch edges exceeds AUTO_PHASE_RAD",
    "on": "always applied (the source distance is needed)",
    "off": "never applied: the far-field (plane-wave) model",
}

#: "auto" applies the curvature where its phase at the middle of the patch edges exceeds this
#: (rad) at the shortest wavelength. Measured (benchmarks/bench_curvature.py, exact route,
#: 64 um patch, directions within 0.08 of the mirror holding more than 1e-3 of the peak): the
#: neglected phase changes the lobe by up to 2-20 % at 0.1 rad (the larger the smaller the
#: source against the incidence spread a/s), 3-8 % at 0.05 rad, and the default route carries
#: it for 1.2-1.45 times the CPU time; below 0.1 rad the lobe is left in the far field and the
#: phase reported.
AUTO_PHASE_RAD = 0.1


def _quadratic_form(theta_i_rad: float, phi_i_rad: float) -> tuple[float, float, float]:
    """(qxx, qxy, qyy): :math:`|\\Omega'\\times\\mathbf r|^2 = q_{xx}x^2+2q_{xy}xy+q_{yy}y^2`."""
    ci2 = math.cos(theta_i_rad) ** 2
    c, s = math.cos(phi_i_rad), math.sin(phi_i_rad)
    return ci2 * c * c + s * s, (ci2 - 1.0) * c * s, ci2 * s * s + c * c


def curvature_phase(shape: tuple[int, int], pitch_x_m: float, pitch_y_m: float, *,
                    theta_i_rad: float, phi_i_rad: float, wavelength_m: float,
                    distance_m: float) -> np.ndarray:
    """The curvature phase :math:`\\varphi = k|\\Omega'\\times\\mathbf r|^2/2s` on a grid, rad.

    Parameters
    ----------
    shape : (rows, cols)
        Map shape (rows along y, columns along x).
    pitch_x_m, pitch_y_m : float
        Pitch, m.
    theta_i_rad, phi_i_rad : float
        Direction of the source centre (polar angle, azimuth from +x), rad.
    wavelength_m, distance_m : float
        Vacuum wavelength and distance of the source centre, m.

    Returns
    -------
    (rows, cols) ndarray of float
        Phase in rad, zero at the patch centre ``((cols - 1)/2, (rows - 1)/2)``.

    Examples
    --------
    >>> p = curvature_phase((3, 3), 1e-6, 1e-6, theta_i_rad=0.0, phi_i_rad=0.0,
    ...                     wavelength_m=1e-6, distance_m=1e-3)
    >>> round(float(p[1, 2]) / (math.pi * 1e-12 / (1e-6 * 1e-3)), 12)  # k x^2 / 2s at x = 1 um
    1.0
    """
    rows, cols = shape
    x = (np.arange(cols) - 0.5 * (cols - 1)) * pitch_x_m
    y = (np.arange(rows) - 0.5 * (rows - 1)) * pitch_y_m
    qxx, qxy, qyy = _quadratic_form(theta_i_rad, phi_i_rad)
    k = 2.0 * math.pi / wavelength_m
    q = qxx * x[None, :] ** 2 + 2.0 * qxy * x[None, :] * y[:, None] + qyy * y[:, None] ** 2
    return (k / (2.0 * distance_m)) * q


def edge_phase(size_m: tuple[float, float], *, theta_i_rad: float, phi_i_rad: float,
               wavelength_m: float, distance_m: float) -> float:
    """Curvature phase at the middle of the patch edges (the larger of the two), rad.

    :math:`\\max(\\varphi(L_x/2, 0), \\varphi(0, L_y/2))`; at normal incidence on a square
    patch of side :math:`2a` it is :math:`\\pi a^2/\\lambda s`, the ``regime_curvature_phase_rad``
    of :func:`scatterkit.regime.lobe_regime` (which takes the larger side and no
    foreshortening). The README's s = 1 cm case, a 102 um patch at 550 nm: 1.49 rad.

    Examples
    --------
    >>> round(edge_phase((102e-6, 102e-6), theta_i_rad=0.0, phi_i_rad=0.0,
    ...                  wavelength_m=550e-9, distance_m=0.01), 3)
    1.486
    """
    qxx, _, qyy = _quadratic_form(theta_i_rad, phi_i_rad)
    k = 2.0 * math.pi / wavelength_m
    lx, ly = (float(v) for v in size_m)
    return k / (2.0 * distance_m) * max(qxx * lx * lx, qyy * ly * ly) / 4.0


@dataclass(frozen=True)
class CurvatureDecision:
    """Whether the curvature is applied, and why.

    Attributes
    ----------
    mode : str
        The choice asked for (:data:`CURVATURE_MODES`).
    applied : bool
        Whether the lobe carries the curvature phase.
    phase_edge_rad : float
        :func:`edge_phase` at the shortest wavelength (NaN without a distance).
    fresnel_number : float
        :math:`a^2/\\lambda s` (a half the larger side, shortest wavelength; NaN without s).
    blur_ratio : float
        :math:`a/\\rho`: the incidence spread :math:`a/s` over the source's angular radius.
    distance_m : float or None
        Source distance, m.
    reason : str
        One sentence for the attributes and the summary.
    """

    mode: str
    applied: bool
    phase_edge_rad: float
    fresnel_number: float
    blur_ratio: float
    distance_m: float | None
    reason: str

    def attrs(self) -> dict[str, Any]:
        """``curvature`` (the choice), ``curvature_applied`` (1 or 0: netCDF has no boolean
        attribute), ``curvature_phase_edge_rad``, ``curvature_reason`` for a lobe Dataset."""
        return {"curvature": self.mode, "curvature_applied": int(bool(self.applied)),
                "curvature_phase_edge_rad": float(self.phase_edge_rad),
                "curvature_reason": self.reason}


def curvature_decision(mode: str, *, size_m: tuple[float, float], theta_i_rad: float,
                       phi_i_rad: float, wavelength_min_m: float, distance_m: float | None,
                       source_ratio: float) -> CurvatureDecision:
    """Resolve ``"auto"`` / ``"on"`` / ``"off"`` for one patch and source.

    Parameters
    ----------
    mode : {"auto", "on", "off"}
        The choice (:data:`CURVATURE_MODES`).
    size_m : (float, float)
        Patch extent along x and y, m.
    theta_i_rad, phi_i_rad : float
        Direction of the source centre, rad.
    wavelength_min_m : float
        Shortest wavelength, m (the largest phase).
    distance_m : float or None
        Source distance, m; None (unknown) leaves "auto" off and refuses "on".
    source_ratio : float
        :math:`\\rho/s`.

    Returns
    -------
    CurvatureDecision
    """
    if mode not in CURVATURE_MODES:
        raise ScatterkitValueError(
            f"unknown curvature {mode!r}; expected one of {', '.join(CURVATURE_MODES)}")
    if distance_m is None:
        if mode == "on":
            raise ScatterkitValueError(
                "curvature='on' needs the source distance (source_distance_m)")
        return CurvatureDecision(mode, False, math.nan, math.nan, math.nan, None,
                                 "not applied: no source distance given (far field assumed)")
    s = float(distance_m)
    if not (s > 0 and math.isfinite(s)):
        raise ScatterkitValueError(f"the source distance must be positive, got {distance_m!r}")
    phase = edge_phase(size_m, theta_i_rad=theta_i_rad, phi_i_rad=phi_i_rad,
                       wavelength_m=wavelength_min_m, distance_m=s)
    a = 0.5 * max(size_m)
    fresnel = a * a / (wavelength_min_m * s)
    blur = a / (source_ratio * s) if source_ratio > 0 else math.inf
    numbers = (f"phase at the patch edge {phase:.3g} rad, Fresnel number {fresnel:.3g}, "
               f"incidence spread a/s {a / s:.3g} rad = {blur:.3g} of the source's angular "
               "radius")
    if mode == "off":
        return CurvatureDecision(mode, False, phase, fresnel, blur, s,
                                 f"not applied (curvature='off'): {numbers}")
    if mode == "on":
        return CurvatureDecision(mode, True, phase, fresnel, blur, s,
                                 f"applied (curvature='on'): {numbers}")
    if phase <= AUTO_PHASE_RAD:
        return CurvatureDecision(
            mode, False, phase, fresnel, blur, s,
            f"not applied (auto): {numbers}; below the threshold {AUTO_PHASE_RAD} rad")
    return CurvatureDecision(mode, True, phase, fresnel, blur, s,
                             f"applied (auto): {numbers}")


def curvature_summary(attrs: dict[str, Any]) -> list[str]:
    """The summary line of a lobe's curvature attributes (empty if there are none)."""
    if "curvature_applied" not in attrs:
        return []
    return [f"curvature: {attrs['curvature_reason']}"]


# -- the curved response ------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _CurvedResponse(FrequencyResponse):
    """A response whose window carries the curvature phase of one wavelength.

    ``field.weights`` is the complex window :math:`w e^{i\\varphi}`; the coherent factor
    :math:`c(\\gamma) = \\langle e^{-i\\gamma h}\\rangle_{|w|^2}` is the base response's (the
    phase has unit modulus, so the weights of the mean and the orthogonal split
    :math:`T = cW + D` are unchanged). Read by the routes of :mod:`scatterkit.lobe`, which take
    ``complex_window`` to mean that the window's autocorrelation is Hermitian, not real.
    """

    base: FrequencyResponse | None = None
    complex_window: bool = True

    def window_spectrum(self) -> np.ndarray:
        cached = self._cache.get("window_spectrum")
        if cached is None:
            fld = self.field
            cached = _fft.fft2(np.asarray(fld.weights, dtype=complex), s=self.fft_shape)
            cached *= fld.pitch_x_m * fld.pitch_y_m
            self._cache["window_spectrum"] = cached
        return cached

    def coherent_mean(self, gamma_per_m: Any) -> np.ndarray:
        return self.base.coherent_mean(gamma_per_m)

    def coherent_mean_at(self, gamma_per_m: np.ndarray) -> tuple[np.ndarray, float]:
        return self.base.coherent_mean_at(gamma_per_m)

    def coherent_power_at(self, gamma_per_m: np.ndarray) -> tuple[np.ndarray, float]:
        return self.base.coherent_power_at(gamma_per_m)


def curved_response(resp: FrequencyResponse, wavelength_m: float,
                    distance_m: float) -> FrequencyResponse:
    """The response with its window multiplied by :math:`e^{i\\varphi}` at one wavelength.

    The heights, levels and FFT grid are shared with ``resp`` (its cached coherent table
    too); the level autocorrelations are new. Where the phase has no cross term
    (:math:`\\phi_i` a multiple of 90 deg, or normal incidence) the complex window stays
    separable, its 1-D factors carrying :math:`e^{ikq_{xx}x^2/2s}` and :math:`e^{ikq_{yy}y^2/2s}`
    (the coherent part keeps its pointwise series); otherwise the factors are dropped.
    """
    fld = resp.field
    rows, cols = fld.heights_m.shape
    phase = curvature_phase((rows, cols), fld.pitch_x_m, fld.pitch_y_m,
                            theta_i_rad=resp.theta_i_rad, phi_i_rad=resp.phi_i_rad,
                            wavelength_m=wavelength_m, distance_m=distance_m)
    weights = fld.weights * np.exp(1j * phase)
    qxx, qxy, qyy = _quadratic_form(resp.theta_i_rad, resp.phi_i_rad)
    wx = wy = None
    if fld.window_x is not None and fld.window_y is not None and abs(qxy) < 1e-15:
        k = 2.0 * math.pi / wavelength_m
        x = (np.arange(cols) - 0.5 * (cols - 1)) * fld.pitch_x_m
        y = (np.arange(rows) - 0.5 * (rows - 1)) * fld.pitch_y_m
        wx = fld.window_x * np.exp(1j * k * qxx * x * x / (2.0 * distance_m))
        wy = fld.window_y * np.exp(1j * k * qyy * y * y / (2.0 * distance_m))
    curved = dataclasses.replace(fld, weights=weights, window_x=wx, window_y=wy)
    kw = {f.name: getattr(resp, f.name) for f in dataclasses.fields(FrequencyResponse)}
    kw.update(field=curved, _cache={}, base=resp)
    return _CurvedResponse(**kw)


def evaluate_curved(route: Any, resp: FrequencyResponse, *, distance_m: float,
                    wavelengths_m: np.ndarray, eps: np.ndarray, **kwargs: Any
                    ) -> tuple[np.ndarray, np.ndarray, dict]:
    """Run an evaluation route of :data:`scatterkit.lobe.BRDF_METHODS` with the curvature.

    One wavelength at a time on :func:`curved_response`; the results are stitched in the
    routes' own layout (values, albedo, extras with ``rel_error``, ``counts`` summed over the
    wavelengths, ``white_albedo`` and ``facet_albedo``).
    """
    wl = np.asarray(wavelengths_m, dtype=float)
    n_wl = wl.size
    values = albedo = rel = None
    white = np.full(n_wl, np.nan)
    facet = np.full(n_wl, np.nan)
    counts: dict[str, Any] = {}
    first = parts = None  # the treatments' first-order part and albedo parts (issue 15)
    for il in range(n_wl):
        cr = curved_response(resp, float(wl[il]), distance_m)
        v, a, extras = route(cr, wavelengths_m=wl[il:il + 1], eps=eps[il:il + 1], **kwargs)
        if values is None:
            values = np.full((n_wl, v.shape[1]), np.nan)
            rel = np.full((n_wl, v.shape[1]), np.nan)
            albedo = np.full(n_wl, np.nan)
        values[il] = v[0]
        albedo[il] = a[0]
        if extras.get("rel_error") is not None:
            rel[il] = extras["rel_error"][0]
        if "white_albedo" in extras:
            white[il] = np.asarray(extras["white_albedo"])[0]
        if "facet_albedo" in extras:
            facet[il] = np.asarray(extras["facet_albedo"])[0]
        if extras.get("first_part") is not None:  # (n_wl, n_dir)
            if first is None:
                first = np.full((n_wl, v.shape[1]), np.nan)
            first[il] = extras["first_part"][0]
        if extras.get("albedo_parts") is not None:  # (n_parts, n_wl)
            ap = np.asarray(extras["albedo_parts"])
            if parts is None:
                parts = np.full((ap.shape[0], n_wl), np.nan)
            parts[:, il] = ap[:, 0]
        for key, val in extras.get("counts", {}).items():
            if isinstance(val, (int, float, np.integer, np.floating)) and not isinstance(
                    val, bool):
                counts[key] = counts.get(key, 0) + val
            elif val or key not in counts:
                counts[key] = val
        del cr
    out = {"rel_error": rel, "counts": counts, "white_albedo": white, "facet_albedo": facet}
    if first is not None or parts is not None:
        out.update(first_part=first, albedo_parts=parts)
    return values, albedo, out
