"""The flatland coherence method: the 1-D analogue of Eqs. 42-44, its treatments and routes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from .. import _fft
from ..errors import ScatterkitValueError
from ..heightmap import HeightMap
from ..polarization import fresnel_w
from ..treatment import (
    combine,
    first_order_weight,
    in_plane_factors,
    in_plane_shadowing,
    kirchhoff_weight,
    window_height_statistics,
)
from .inputs import (
    _TWO_PI,
    SOURCE_MAPPINGS,
    _check_geometry,
    _check_treatment,
    _permittivity,
    as_angles,
    as_wavelengths,
    field_window,
    profile_arrays,
)


def treatment_parts(h: np.ndarray, w: np.ndarray, dx: float, ti: float, to: np.ndarray,
                     e: np.ndarray, polarization: str, state: str,
                     first_order_shadowing: bool = False):
    """Angular factors (L, A), shadowing (A,), first-order height statistics."""
    fc, fk = in_plane_factors(ti, to[None, :], e[:, None], state)
    shadow = 1.0
    if polarization != "church":
        shadow = in_plane_shadowing(ti, to, np.gradient(h, dx), w * w)
        if first_order_shadowing:
            fc = fc * shadow
    hbar, sigma = window_height_statistics(h, w)
    return fc, fk, shadow, hbar, sigma


#: Bounds of the energy normalisation factor nu.
_MS_NU_RANGE = (0.5, 2.0)


def _ms_compensation(h: np.ndarray, w: np.ndarray, x: np.ndarray, dx: float, ti: float,
                     k: np.ndarray, e: np.ndarray, polarization: str, state: str,
                     first_order_shadowing: bool = False) -> dict[str, np.ndarray]:
    """Energy normalisation of the non-first-order part of the lobe (white furnace), per
    wavelength.

    The lobe is the first-order part (Church's factor on :math:`I_1`, Rayleigh–Rice, left as
    it is) plus the rest (the specular peak and the multiple-order, facet scattering). From
    the plane-wave (coherent) spectra, with the factors of a perfect conductor (lossless: its
    albedo must be 1): the first-order albedo :math:`A_1` and the rest's :math:`E`;
    :math:`\\nu=(1-A_1)/E` (clipped to [0.5, 2]); with the material's factors the rest's
    :math:`E_F`, and the mean reflectance :math:`\\bar F=E_F/E`. The rest is multiplied by
    :math:`\\nu` where :math:`\\nu\\le1` (in the first-order regime the specular power that
    second-order perturbation theory moves into the diffuse lobe: energy conservation at second
    order) and by :math:`1+(\\nu-1)\\bar F` where :math:`\\nu>1` (light that shadowing or facets
    aimed below the horizon took out of single scattering comes back after at least one more
    reflection, attenuated by :math:`\\bar F`, distributed like the lobe). A perfect conductor
    then keeps exactly its energy, and a material's albedo stays below 1 whenever its
    first-order factor does not exceed the perfect conductor's.

    The albedos are exact quadratures over the propagating frequencies of the zero-padded DFT
    grid (spacing :math:`2\\pi/M\\Delta`, :math:`M\\ge2N`), which resolves the specular peak
    and the speckle of any patch; :math:`|T|^2` comes from the gamma-level route.
    """

    from ..polarization import kirchhoff_geometric_factor

    n = h.size
    ci, si = math.cos(ti), math.sin(ti)
    lw = dx * float(np.sum(w * w))
    hbar, sigma = window_height_statistics(h, w)
    m = int(_fft.next_fast_len(2 * n))
    dg = _TWO_PI / (m * dx)
    j = np.arange(math.floor(k.min() * (si - 1.0) / dg), math.ceil(k.max() * (si + 1.0) / dg) + 1)
    g_grid = j * dg
    sin_o = g_grid[None, :] / k[:, None] - si  # (L, G)
    prop = np.abs(sin_o) < 1.0
    # the factors of p polarisation grow like 1/cos(theta_o) towards grazing (an integrable
    # end-point singularity of the quadrature): a node closer to grazing than half a node
    # spacing is evaluated half a spacing inside, so that one node a rounding error away
    # from the horizon cannot dominate the sum
    edge = 1.0 - 0.5 * dg / k[:, None]
    th = np.where(prop, np.arcsin(np.clip(sin_o, -edge, edge)), 0.0)
    gamma = k[:, None] * (ci + np.cos(th))
    g0 = np.broadcast_to(g_grid, th.shape)
    lags = np.arange(-(n - 1), n)
    ones = np.ones((k.size, lags.size), dtype=np.complex128)
    zero = np.zeros(k.size)
    t2 = np.where(prop, _s_levels(h, w, x, dx, gamma, g0, ones, lags, zero, 0.1), 0.0)
    first = None
    if polarization == "auto":
        first = first_order_weight(gamma, sigma) * _s_first(h - hbar, w, x, dx, g0, ones, lags,
                                                             zero)
    phi = np.where(th > 0, np.pi, 0.0)
    fc_pec, _ = in_plane_factors(ti, th, np.inf, state)
    fc, fk = in_plane_factors(ti, th, e[:, None], state)
    kgeo = kirchhoff_geometric_factor(ti, np.abs(th), phi)
    shadow = in_plane_shadowing(ti, th, np.gradient(h, dx), w * w)
    if first_order_shadowing:
        fc_pec, fc = fc_pec * shadow, fc * shadow
    wk = kirchhoff_weight(gamma, sigma)
    meas = dg / (_TWO_PI * lw)

    def albedos(church, kirchhoff):
        tot = combine(polarization, t2, first, church, kirchhoff, shadow, weight=wk)
        one = _first_part(polarization, t2, first, church)
        return (np.sum(np.where(prop, one, 0.0), axis=1) * meas,
                np.sum(np.where(prop, tot - one, 0.0), axis=1) * meas)

    a1_pec, rest_pec = albedos(fc_pec, kgeo)
    _, rest_mat = albedos(fc, fk)
    with np.errstate(invalid="ignore", divide="ignore"):
        nu = np.where(rest_pec > 0, np.clip((1.0 - a1_pec) / rest_pec, *_MS_NU_RANGE), 1.0)
        fbar = np.where(rest_pec > 0, rest_mat / rest_pec, 0.0)
    return {"nu": nu, "mean_reflectance": fbar, "white_albedo": a1_pec + rest_pec,
            "first_order_albedo": a1_pec,
            "factor": np.where(nu <= 1.0, nu, 1.0 + (nu - 1.0) * fbar)}


def _first_part(polarization: str, total: np.ndarray, first, church) -> np.ndarray:
    """The first-order part Church * min(I1, S) of the combined lobe (0 unless "auto")."""
    if polarization != "auto":
        return np.zeros_like(np.asarray(total, dtype=np.float64))
    return church * np.minimum(np.clip(first, 0.0, None), np.clip(total, 0.0, None))



# -- physics pieces ---------------------------------------------------------------------------
def s_polarised_factor(theta_i_rad: Any, theta_o_rad: Any, eps: Any) -> np.ndarray:
    """:math:`|q_{ss}|^2` of Church's first-order matrix in the plane of incidence.

    Parameters
    ----------
    theta_i_rad : array_like of float
        Incidence angle(s) in [0, pi/2) rad.
    theta_o_rad : array_like of float
        Signed outgoing angle(s) in (-pi/2, pi/2) rad (broadcast with the others).
    eps : array_like of complex
        Relative permittivity (Im >= 0).

    Returns
    -------
    ndarray of float
        :math:`|\\epsilon-1|^2/(|\\cos\\theta_i+w_i|^2|\\cos\\theta_o+w_o|^2)`, equal to
        :math:`|r_s(\\theta_i)|^2` at specular; the same as ``abs(church_q(...)[..., 0, 0])**2``
        at azimuth 0 (forward) or pi (backward).
    """
    e = np.asarray(eps, dtype=np.complex128)
    ti = np.asarray(theta_i_rad, dtype=np.float64)
    to = np.abs(np.asarray(theta_o_rad, dtype=np.float64))
    with np.errstate(invalid="ignore"):
        den = (np.cos(ti) + fresnel_w(e, ti)) * (np.cos(to) + fresnel_w(e, to))
        q2 = np.abs(e - 1.0) ** 2 / np.abs(den) ** 2
    return np.where(np.isfinite(e.real) & np.isfinite(e.imag), q2, 1.0)


def source_coherence(
    lag_m: np.ndarray,
    wavelength_m: float,
    theta_i_rad: float,
    radius_m: float,
    distance_m: float,
    *,
    mapping: Literal["paraxial", "exact"] = "paraxial",
) -> np.ndarray:
    """Degree of coherence of the flatland disk source along the surface.

    Parameters
    ----------
    lag_m : ndarray of float
        Separations :math:`d` along the surface in metres (any shape).
    wavelength_m : float
        Vacuum wavelength in metres.
    theta_i_rad : float
        Direction of the source centre from the normal, rad.
    radius_m, distance_m : float
        Source radius :math:`\\rho` (0: a point, coherent) and centre distance :math:`s` (m).
    mapping : {"paraxial", "exact"}
        ``"paraxial"``: :math:`2J_1(v)/v`, :math:`v=k\\rho\\cos\\theta_i|d|/s` (real).
        ``"exact"``: :math:`\\mu(d)=\\int p(\\delta)e^{-iq(\\delta)d}d\\delta/\\int p`, with the
        chord weight :math:`p=\\sqrt{\\rho^2-s^2\\sin^2\\delta}` of the source direction
        :math:`\\theta_i+\\delta` and :math:`q=k(\\sin(\\theta_i+\\delta)-\\sin\\theta_i)`
        (complex; Gauss–Chebyshev quadrature in :math:`u=s\\sin\\delta/\\rho`).

    Returns
    -------
    ndarray of float or complex
        Same shape as ``lag_m``; 1 at zero lag.

    Notes
    -----
    The power a 2-D radiator delivers to the patch falls as :math:`1/R`, and the number of
    radiators in a wedge :math:`d\\delta` grows as :math:`R\\,dR\\,d\\delta`, so the angular
    brightness is exactly the chord length. Its paraxial image in tangential frequency is the
    unit-integral semicircle :math:`W(q)=\\frac{2}{\\pi a}\\sqrt{1-q^2/a^2}`,
    :math:`a=k\\rho\\cos\\theta_i/s`, the Fourier transform of :math:`2J_1(ad)/(ad)`.
    """
    from ..source import coherence_function

    d = np.asarray(lag_m, dtype=np.float64)
    if radius_m == 0:
        return np.ones_like(d)
    k = _TWO_PI / wavelength_m
    if mapping == "paraxial":
        return coherence_function(k * radius_m * math.cos(theta_i_rad) * d / distance_m,
                                  method="disk")
    if mapping != "exact":
        raise ScatterkitValueError(
            f"unknown source mapping {mapping!r}; expected one of {SOURCE_MAPPINGS}")
    a_max = k * radius_m / distance_m * float(np.abs(d).max(initial=0.0))
    n = int(min(4096, math.ceil(0.6 * a_max) + 24))
    j = np.arange(1, n + 1)
    u = np.cos(j * math.pi / (n + 1))
    wgc = np.sin(j * math.pi / (n + 1)) ** 2  # Gauss–Chebyshev (2nd kind) weights, up to pi/(n+1)
    delta = np.arcsin(radius_m / distance_m * u)
    weight = wgc / np.cos(delta)
    weight /= weight.sum()
    q = k * (np.sin(theta_i_rad + delta) - math.sin(theta_i_rad))
    # mu(-d) = conj(mu(d)): evaluate |d| once; single-precision phases (|phase| < 1e4 rad)
    mag, inverse = np.unique(np.abs(d.ravel()), return_inverse=True)
    phase = np.multiply.outer(mag, q).astype(np.float32)
    w32 = weight.astype(np.float32)
    mu = (np.cos(phase) @ w32).astype(np.float64) - 1j * (np.sin(phase) @ w32)
    mu = mu[inverse]
    mu = np.where(d.ravel() < 0, np.conj(mu), mu)
    return mu.reshape(d.shape)


def flat_mirror_peak(theta_i_rad: float, radius_m: float, distance_m: float,
                     eps: complex) -> float:
    """Paraxial peak BRDF of a flat mirror under the disk source, 1/rad.

    :math:`f_{\\rm peak}=2|r_s|^2 s/(\\pi\\rho\\cos\\theta_i)`: the specular image of the
    semicircular source, :math:`f=|r_s|^2 k W(G_0)` with :math:`W(0)=2/(\\pi a)`.
    """
    r = s_polarised_factor(theta_i_rad, -theta_i_rad, eps)
    return float(2.0 * r * distance_m / (math.pi * radius_m * math.cos(theta_i_rad)))


# -- evaluation at arbitrary frequencies: oversampled FFT + Kaiser–Bessel interpolation -------
_KB_WIDTH = 8
_KB_OVERSAMPLING = 2


def _kb_beta(width: int, sigma: float) -> float:
    return math.pi * math.sqrt((width / sigma) ** 2 * (sigma - 0.5) ** 2 - 0.8)


def _kb_hat(m: np.ndarray, half_width: float, beta: float) -> np.ndarray:
    """Fourier transform of the Kaiser–Bessel kernel on [-half_width, half_width] (rad)."""
    z2 = beta**2 - (half_width * m) ** 2
    z = np.sqrt(np.abs(z2))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(z2 > 0, np.sinh(z) / z, np.sinc(z / math.pi))
    out = np.where(z == 0, 1.0, out)
    return 2.0 * half_width * out


def _trig_eval(coef: np.ndarray, lags: np.ndarray, omega: np.ndarray,
               rows: Sequence[np.ndarray]) -> list[np.ndarray]:
    """:math:`\\mathrm{Re}\\sum_m c_{r,m} e^{-i\\omega m}` for rows ``r`` of ``coef`` at ``omega``.

    ``coef`` is (R, n_lags) over integer ``lags``; each array of ``rows`` has the shape of
    ``omega`` and gives one result. Exact to about 1e-9 relative: deconvolved Kaiser–Bessel
    gridding on a twice oversampled FFT grid (a type-2 non-uniform FFT).
    """
    from scipy.special import i0

    span = int(2 * np.abs(lags).max() + 1)
    mo = int(_fft.next_fast_len(max(16, _KB_OVERSAMPLING * span)))
    du = _TWO_PI / mo
    half = 0.5 * _KB_WIDTH * du
    beta = _kb_beta(_KB_WIDTH, mo / span)
    grid = np.zeros((coef.shape[0], mo), dtype=np.complex128)
    grid[:, lags % mo] = coef / _kb_hat(lags.astype(np.float64), half, beta)
    hgrid = np.ascontiguousarray(_fft.fft(grid, axis=-1).real).ravel()
    w = np.mod(omega, _TWO_PI)
    first = np.floor(w / du).astype(np.int64) - _KB_WIDTH // 2 + 1
    outs = [np.zeros(omega.shape) for _ in rows]
    starts = [r * mo for r in rows]
    for t in range(_KB_WIDTH):  # a loop over the kernel's taps, vectorised over all points
        idx = first + t
        nu = w - idx * du
        phi = i0(beta * np.sqrt(np.clip(1.0 - (nu / half) ** 2, 0.0, None)))
        phi[np.abs(nu) > half] = 0.0
        col = idx % mo
        for out, r0 in zip(outs, starts, strict=True):
            out += phi * np.take(hgrid, r0 + col)
    return [out * du for out in outs]


# -- the method ---------------------------------------------------------------------------------
def flatland_brdf(
    profile: HeightMap | np.ndarray,
    theta_i_rad: float,
    theta_o_rad: Any,
    wavelengths_m: Any,
    eps: Any,
    *,
    pitch_m: float | None = None,
    source_radius_m: float = 1e-3,
    source_distance_m: float = 0.05,
    window: str = "hann",
    source_mapping: Literal["paraxial", "exact"] = "exact",
    curvature: bool = False,
    method: Literal["levels", "direct"] = "levels",
    gamma_tolerance: float = 0.1,
    polarization: Literal["auto", "church", "kirchhoff"] = "auto",
    polarization_state: Literal["s", "p", "natural"] = "s",
    multiple_scattering: bool = True,
    first_order_shadowing: bool = False,
    diagnostics: dict[str, Any] | None = None,
) -> np.ndarray:
    """Flatland BRDF of a profile under a disk source by the coherence method (1-D Eq. 42).

    Parameters
    ----------
    profile : HeightMap (one row) or (N,) ndarray of float
        Heights in metres; a bare array needs ``pitch_m``.
    theta_i_rad : float
        Direction of the source centre, [0, pi/2) rad (source on the +x side).
    theta_o_rad : (A,) array_like of float
        Signed outgoing angles in (-pi/2, pi/2) rad; specular at ``-theta_i_rad``.
    wavelengths_m : (L,) array_like of float
        Vacuum wavelengths in metres.
    eps : complex or (L,) array_like of complex
        Relative permittivity of the substrate at each wavelength.
    pitch_m : float, optional
        Sample spacing in metres (with a bare array).
    source_radius_m, source_distance_m : float
        Source radius :math:`\\rho` (0 gives the coherent result) and distance :math:`s`, m.
    window : str
        Window on the transmission function (:func:`scatterkit.heightmap.window_2d` kinds).
    source_mapping : {"paraxial", "exact"}
        Source kernel (:func:`source_coherence`).
    curvature : bool
        Multiply the transmission function by :math:`e^{ikx^2\\cos^2\\theta_i/2s}`.
    method : {"levels", "direct"}
        ``"levels"`` (fast): autocorrelations at a ladder of :math:`\\gamma` levels spaced
        ``gamma_tolerance / H`` (H the height half-range), quadratic interpolation in
        :math:`\\gamma`, exact evaluation at every :math:`G_0` by a deconvolved
        Kaiser–Bessel NUFFT; ``"direct"``: one transform per (angle, wavelength) at its exact
        :math:`\\gamma` (reference, slow).
    gamma_tolerance : float
        Level spacing times H, rad (``"levels"`` only); the interpolation error is of order
        ``gamma_tolerance**3 / 20``.
    polarization : {"auto", "church", "kirchhoff"}
        Polarisation and obliquity treatment (:mod:`scatterkit.treatment`): Church's
        first-order factor (the paper's), the Kirchhoff tangent-plane factor with Smith
        shadowing for the profile's slopes, or (default) the first-order part of the spectrum
        with Church's factor and the rest with Kirchhoff's.
    polarization_state : {"s", "p", "natural"}
        Incident polarisation (natural: the mean of s and p).
    multiple_scattering : bool
        With ``"auto"`` or ``"kirchhoff"``: normalise the lobe's energy (:func:`_ms_compensation`:
        the same lobe for a perfect conductor has albedo exactly 1; light that shadowing and
        facets aimed below the horizon took out of single scattering comes back attenuated by
        the mean reflectance, and factors that over-count are scaled down).
    first_order_shadowing : bool
        Also apply the shadowing factor to the first-order (Church) part.
    diagnostics : dict, optional
        Filled with per-wavelength arrays of the normalisation (``nu``, ``mean_reflectance``,
        ``white_albedo``: the perfect conductor's albedo before it, ``factor``) and the
        profile's ``rms_height_m`` and ``rms_slope``.

    Returns
    -------
    (L, A) ndarray of float
        BRDF in 1/rad.

    Notes
    -----
    With :math:`t(x)=w(x)e^{-i\\gamma h(x)}`, :math:`\\gamma=k(\\cos\\theta_i+\\cos\\theta_o)`,
    :math:`T(G)=\\Delta\\sum_n t_n e^{-iGx_n}` and :math:`G_0=k(\\sin\\theta_o+\\sin\\theta_i)`:

    .. math::
        f(\\theta_o)=\\frac{k}{2\\pi}\\,C\\,|q_{ss}|^2\\,\\frac{S(G_0)}{L_w},\\qquad
        S(G_0)=\\int W(q)|T(G_0+q)|^2dq=\\Delta^2\\sum_m\\mathcal A_m\\mu(m\\Delta)
        e^{-iG_0m\\Delta},

    :math:`C=4\\cos\\theta_i\\cos\\theta_o/(\\cos\\theta_i+\\cos\\theta_o)^2`,
    :math:`L_w=\\Delta\\sum w_n^2`, :math:`\\mathcal A` the autocorrelation of :math:`t`
    (``polarization="church"``; the other treatments replace :math:`C|q_{ss}|^2S` as in
    :func:`scatterkit.treatment.combine`, the first-order part computed in the same way from
    the windowed heights :math:`w(h-\\bar h)`). The
    1-D far field of a line current carries :math:`\\sqrt{k/2\\pi r}` instead of the 3-D
    :math:`k/2\\pi r`, hence the single power of :math:`k/2\\pi`; with the measure
    :math:`\\cos\\theta_o d\\theta_o = dG/k` and :math:`|T|^2\\to 2\\pi L_w\\delta(G)` for a flat
    patch, :math:`\\int f\\cos\\theta_o d\\theta_o=|q_{ss}|^2=|r_s|^2`.

    Examples
    --------
    >>> from scatterkit.flatland import angle_grid
    >>> x = np.zeros(256)
    >>> f = flatland_brdf(x, np.radians(30), angle_grid(2048), [550e-9], 2.25, pitch_m=0.1e-6)
    >>> albedo = float((f[0] * np.cos(angle_grid(2048))).sum() * np.pi / 2048)
    >>> from scatterkit.polarization import fresnel_coefficients
    >>> round(float(albedo / abs(fresnel_coefficients(np.radians(30), 2.25)[0]) ** 2), 3)
    1.0
    """
    h, dx = profile_arrays(profile, pitch_m)
    _check_geometry(float(theta_i_rad), float(source_radius_m), float(source_distance_m))
    _check_treatment(polarization, polarization_state)
    if method not in FLATLAND_METHODS:
        raise ScatterkitValueError(
            f"unknown method {method!r}; expected one of {', '.join(FLATLAND_METHODS)}")
    if source_mapping not in SOURCE_MAPPINGS:
        raise ScatterkitValueError(
            f"unknown source mapping {source_mapping!r}; expected one of {SOURCE_MAPPINGS}"
        )
    to = as_angles(theta_o_rad)
    wl = as_wavelengths(wavelengths_m)
    e = _permittivity(eps, wl.size)
    ti = float(theta_i_rad)
    ci, si = math.cos(ti), math.sin(ti)
    n = h.size
    w = field_window(n, window)
    x = (np.arange(n) - 0.5 * (n - 1)) * dx
    lw = dx * float(np.sum(w * w))
    k = _TWO_PI / wl  # (L,)
    co = np.cos(to)
    gamma = k[:, None] * (ci + co[None, :])  # (L, A)
    g0 = k[:, None] * (np.sin(to)[None, :] + si)
    lags = np.arange(-(n - 1), n)
    mus = np.stack([
        source_coherence(lags * dx, float(lam), ti, float(source_radius_m),
                         float(source_distance_m), mapping=source_mapping)
        for lam in wl
    ]).astype(np.complex128)  # (L, 2N-1)
    kappa = k * ci**2 / (2.0 * float(source_distance_m)) if curvature else np.zeros_like(k)
    s = FLATLAND_METHODS[method](h, w, x, dx, gamma, g0, mus, lags, kappa, float(gamma_tolerance))
    fc, fk, shadow, hbar, sigma = treatment_parts(h, w, dx, ti, to, e, polarization,
                                                   polarization_state, first_order_shadowing)
    first = None
    if polarization == "auto":
        first = first_order_weight(gamma, sigma) * _s_first(h - hbar, w, x, dx, g0, mus,
                                                            lags, kappa, method == "direct")
    norm = _compensate(h, w, x, dx, ti, k, e, polarization, polarization_state,
                       multiple_scattering, first_order_shadowing, diagnostics, sigma)
    val = combine(polarization, s, first, fc, fk, shadow,
                  weight=kirchhoff_weight(gamma, sigma))
    one = _first_part(polarization, s, first, fc)
    return (k[:, None] / _TWO_PI) * (one + norm * (val - one)) / lw


def _compensate(h, w, x, dx, ti, k, e, polarization, state, multiple_scattering,
                first_order_shadowing, diagnostics, sigma) -> np.ndarray:
    """The energy normalisation factor (L, 1) of the lobe; fills diagnostics."""
    if diagnostics is not None:
        diagnostics["rms_height_m"] = sigma
        diagnostics["rms_slope"] = float(np.sqrt(np.sum(w * w * np.gradient(h, dx) ** 2)
                                                 / np.sum(w * w)))
    if polarization == "church" or not multiple_scattering:
        return np.ones((k.size, 1))
    ms = _ms_compensation(h, w, x, dx, ti, k, e, polarization, state, first_order_shadowing)
    if diagnostics is not None:
        diagnostics.update(ms)
    return ms["factor"][:, None]


def _s_first(dh, w, x, dx, g0, mus, lags, kappa, direct=False) -> np.ndarray:
    """Source-smoothed spectrum of the windowed heights, :math:`W*|\\hat H_w|^2` at G0, m^4."""
    n_wl, n_ang = g0.shape
    if np.any(kappa != 0):
        t = (w * dh)[None, :] * np.exp(1j * kappa[:, None] * x[None, :] ** 2)
        coef = _autocorrelation(t)
    else:
        coef = np.broadcast_to(_autocorrelation((w * dh)[None, :].astype(np.complex128)),
                               (n_wl, lags.size))
    if direct:  # reference route: direct sums over lags
        out = np.empty((n_wl, n_ang))
        for il in range(n_wl):
            ph = np.exp(-1j * np.multiply.outer(g0[il], lags * dx))
            out[il] = dx**2 * (ph @ (coef[il] * mus[il])).real
        return out
    rows = np.broadcast_to(np.arange(n_wl)[:, None], (n_wl, n_ang))
    return dx**2 * _trig_eval(coef * mus, lags, g0 * dx, [rows])[0]


def _autocorrelation(t: np.ndarray) -> np.ndarray:
    """Autocorrelation of rows of ``t`` (R, N) on lags -(N-1)..N-1, shape (R, 2N-1)."""

    n = t.shape[-1]
    m = int(_fft.next_fast_len(2 * n - 1))
    spec = _fft.fft(t, m, axis=-1)
    a = _fft.ifft(spec.real**2 + spec.imag**2, axis=-1)
    lags = np.arange(-(n - 1), n)
    return a[:, lags % m]


def _s_direct(h, w, x, dx, gamma, g0, mus, lags, kappa) -> np.ndarray:
    n_wl, n_ang = gamma.shape
    s = np.empty((n_wl, n_ang))
    for il in range(n_wl):  # reference route: one autocorrelation per (wavelength, angle)
        t = w[None, :] * np.exp(-1j * gamma[il][:, None] * h[None, :]
                                + 1j * kappa[il] * x[None, :] ** 2)
        a = _autocorrelation(t) * mus[il][None, :]
        ph = np.exp(-1j * np.multiply.outer(g0[il], lags * dx))
        s[il] = dx**2 * np.einsum("am,am->a", a, ph).real
    return s


def _s_levels(h, w, x, dx, gamma, g0, mus, lags, kappa, tol) -> np.ndarray:
    if not (0 < tol <= 1):
        raise ScatterkitValueError(f"gamma_tolerance must lie in (0, 1] rad, got {tol!r}")
    n_wl = gamma.shape[0]
    big_h = float(np.abs(h).max())
    g_lo, g_hi = float(gamma.min()), float(gamma.max())
    step = tol / big_h if big_h > 0 else max(g_hi - g_lo, 1.0)
    j0 = np.rint((gamma - g_lo) / step).astype(np.int64)  # nearest level per point
    tau = (gamma - g_lo) / step - j0
    lo = j0.min(axis=1) - 1
    hi = j0.max(axis=1) + 1
    counts = hi - lo + 1
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    pair_level = np.concatenate([np.arange(lo[i], hi[i] + 1) for i in range(n_wl)])
    pair_wl = np.repeat(np.arange(n_wl), counts)
    gam_pair = g_lo + pair_level * step
    if np.any(kappa != 0):  # wavelength-dependent transmission: one autocorrelation per pair
        t = w[None, :] * np.exp(-1j * gam_pair[:, None] * h[None, :]
                                + 1j * kappa[pair_wl][:, None] * x[None, :] ** 2)
        coef = _autocorrelation(t)
    else:  # levels shared by all wavelengths
        levels = np.arange(pair_level.min(), pair_level.max() + 1)
        t = w[None, :] * np.exp(-1j * (g_lo + levels * step)[:, None] * h[None, :])
        coef = _autocorrelation(t)[pair_level - levels[0]]
    coef = coef * mus[pair_wl]
    omega = g0 * dx
    base = offsets[:, None] + (j0 - lo[:, None])
    vals = _trig_eval(coef, lags, omega, [base - 1, base, base + 1])
    s = (0.5 * tau * (tau - 1) * vals[0] + (1 - tau**2) * vals[1]
         + 0.5 * tau * (tau + 1) * vals[2])
    return dx**2 * s


def _s_direct_route(h, w, x, dx, gamma, g0, mus, lags, kappa, tol) -> np.ndarray:
    return _s_direct(h, w, x, dx, gamma, g0, mus, lags, kappa)  # exact: no tolerance


#: Evaluation routes of :func:`flatland_brdf` by name (colour-science ``*_METHODS`` pattern):
#: name -> ``f(h, w, x, dx, gamma, g0, mus, lags, kappa, gamma_tolerance)`` returning the
#: smoothed power spectrum (n_wavelengths, n_angles). ``"levels"`` interpolates between gamma
#: levels (the default), ``"direct"`` sums every lag at every angle (the exact reference).
FLATLAND_METHODS: dict[str, Any] = {"levels": _s_levels, "direct": _s_direct_route}
#: Their names.
METHODS = tuple(FLATLAND_METHODS)


def coherent_brdf(profile: HeightMap | np.ndarray, theta_i_rad: float, theta_o_rad: Any,
                  wavelengths_m: Any, eps: Any, *, pitch_m: float | None = None,
                  window: str = "hann",
                  polarization: Literal["auto", "church", "kirchhoff"] = "auto",
                  polarization_state: Literal["s", "p", "natural"] = "s",
                  return_amplitude: bool = False, multiple_scattering: bool = True,
                  first_order_shadowing: bool = False,
                  diagnostics: dict[str, Any] | None = None):
    """Plane-wave (coherent, :math:`\\rho=0`) flatland BRDF, 1/rad, shape (L, A).

    The direct DTFT :math:`T(G_0)` at each outgoing angle with its own :math:`\\gamma`:
    :math:`f=\\frac{k}{2\\pi}C|q_{ss}|^2|T|^2/L_w` (``polarization="church"``; the other
    treatments as in :func:`flatland_brdf`); an independent reference for the limit
    :math:`\\rho\\to0` of both :func:`flatland_brdf` and :func:`ground_truth_brdf`.
    With ``return_amplitude`` also returns :math:`T(G_0)/\\sqrt{L_w}` (L, A), complex, whose
    mean over realisations gives the coherent (specular) part.
    """
    h, dx = profile_arrays(profile, pitch_m)
    _check_treatment(polarization, polarization_state)
    to = as_angles(theta_o_rad)
    wl = as_wavelengths(wavelengths_m)
    e = _permittivity(eps, wl.size)
    ti = float(theta_i_rad)
    ci, si = math.cos(ti), math.sin(ti)
    n = h.size
    w = field_window(n, window)
    x = (np.arange(n) - 0.5 * (n - 1)) * dx
    k = _TWO_PI / wl
    co = np.cos(to)
    lw = dx * np.sum(w * w)
    tt = np.empty((wl.size, to.size), dtype=np.complex128)
    ht = np.empty((wl.size, to.size), dtype=np.complex128)
    fc, fk, shadow, hbar, sigma = treatment_parts(h, w, dx, ti, to, e, polarization,
                                                   polarization_state, first_order_shadowing)
    norm = _compensate(h, w, x, dx, ti, k, e, polarization, polarization_state,
                       multiple_scattering, first_order_shadowing, diagnostics, sigma)
    for il in range(wl.size):
        ex = np.exp(-1j * k[il] * np.multiply.outer(np.sin(to) + si, x))
        tt[il] = dx * (ex * np.exp(-1j * k[il] * np.multiply.outer(co + ci, h))) @ w
        ht[il] = dx * ex @ (w * (h - hbar))
    gamma = k[:, None] * (ci + co[None, :])
    first = first_order_weight(gamma, sigma) * np.abs(ht) ** 2
    val = combine(polarization, np.abs(tt) ** 2, first, fc, fk, shadow,
                  weight=kirchhoff_weight(gamma, sigma))
    one = _first_part(polarization, np.abs(tt) ** 2, first, fc)
    f = (k[:, None] / _TWO_PI) * (one + norm * (val - one)) / lw
    if return_amplitude:
        return f, tt / math.sqrt(lw)
    return f
