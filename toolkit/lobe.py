"""Coherence-dependent BRDF of a measured surface patch (Steinberg & Yan 2021, Eqs. 42-44).

For natural light from a spherical source of angular radius :math:`\\alpha` (:math:`\\sin\\alpha =
\\rho/s`) the BRDF of the patch is, in the normalised form of physics.md Sec. 5.3 (default,
``model="rr"``),

.. math::

    f(\\Omega', \\hat e, \\lambda) = \\frac{4\\cos\\theta_i\\cos\\theta_o}
    {(\\cos\\theta_i+\\cos\\theta_o)^2}\\,\\bar Q\\,\\frac{S_\\gamma(\\mathbf G_0)}{\\lambda^2 A_w},
    \\qquad S_\\gamma(\\mathbf G_0) = \\mathcal F\\{\\mathcal A_\\gamma\\,\\mu\\}(\\mathbf G_0)

(1/sr), with :math:`\\mathbf G_0 = k(\\hat e_\\perp + \\Omega'_\\perp)`, :math:`\\gamma =
k(\\cos\\theta_i + \\cos\\theta_o)`, :math:`\\mu` the degree of coherence of the source on the
surface and :math:`\\bar Q` Church's polarisation factor for natural light. It reduces to the
Fresnel reflectance for a flat mirror, to Rayleigh-Rice for smooth surfaces and to the coherent
speckle :math:`|T|^2` as the source shrinks. ``model="paper"`` uses the paper's literal
obliquity :math:`\\mathrm{tr}[\\mathbf{HQ}(\\mathbf{HQ})^\\dagger]/(2\\cos\\theta_i\\cos\\theta_o)`
instead of :math:`C\\bar Q` (Eq. 42 read literally; it counts obliquity twice, physics.md 5.6),
for comparison only.

:math:`C\\bar Q` is the ``"church"`` polarisation treatment; :func:`brdf` uses ``"auto"`` by
default (``polarization=``, :mod:`scatterkit.treatment`): Church's factor on the first-order
part :math:`e^{-g}\\gamma^2S_h` of the spectrum, the tangent-plane (Kirchhoff) factor with the
patch's Smith shadowing-masking on a share :math:`1-e^{-g}` of the rest, and the flatland
engine's energy compensation (docs/regime-map.md).

Two evaluation methods share the same physics (registry :data:`BRDF_METHODS`):

``"levels"`` (default)
    The smoothed lobe is split into a coherent and a residual part,

    .. math::

        S_\\gamma(\\mathbf G_0) = |c(\\gamma)|^2\\,\\mathcal F\\{\\mathcal A_w\\mu\\}(\\mathbf G_0)
        + \\sum_l L_l(\\gamma)\\,\\mathcal F\\{\\mathcal R_l\\mu\\}(\\mathbf G_0),

    with :math:`c(\\gamma) = \\langle e^{-i\\gamma h}\\rangle_{w^2}` at each direction's own
    :math:`\\gamma`, :math:`\\mathcal A_w` the window's autocorrelation (the specular beam and
    its diffraction sidelobes, the source image) and :math:`\\mathcal R_l` the autocorrelation of
    :math:`|T|^2 - |c|^2|W|^2` at the :math:`\\gamma` level l (diffuse light and its
    interference with the beam; :mod:`scatterkit.response`). The coherent part is evaluated at
    each direction's own :math:`\\mathbf G_0`: by a series in the source size (small sources,
    complete maps) or by the direct lag sum where its log-interpolated FFT grid is not good
    enough. The residual lobes of the levels are combined with cubic Lagrange weights in
    :math:`\\gamma` on the zero-padded FFT grid, integrated there (albedo) and interpolated to
    the directions (quintic), with direct lag sums per level where the interpolation is not
    good enough. float64 throughout. Every value comes with ``rel_error``, the route's own
    estimate of its relative error against ``"exact"`` (variable ``brdf_rel_error``).
``"exact"``
    Brute force: for every (wavelength, direction) the exact :math:`\\gamma`, a fresh
    autocorrelation and a direct Fourier sum of :math:`\\mathcal A\\mu` at the exact
    :math:`\\mathbf G_0`, float64; the albedo with every bin of the FFT grid at its own
    :math:`\\gamma` (a Taylor series of the field in :math:`\\gamma`). Only for small maps; it is
    the reference the fast route is tested against.

Accuracy (measured, ``benchmarks/bench_brdf_accuracy.py``; docs/brdf-accuracy.md): wherever the
exact BRDF is at least max(1e-9 /sr, 1e-12 of the peak), the default route is within a few
tenths of a percent at the 95th percentile of directions; below that level it invents no floor.

References
----------
Steinberg, S. and Yan, L.-Q. (2021). A Generic Framework for Physical Light Transport.
ACM Trans. Graph. 40(4). Church, E. L. et al. (1979) for the polarisation factors.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _fft, _kernels
from .errors import SamplingWarning, ScatterkitValueError
from .heightmap import HeightMap, source_sha256
from .regime import (
    PEC_EPS,
    energy_attrs,
    energy_normalisation,
    energy_summary,
    energy_variables,
    facet_reflectance,
    lobe_regime_checked,
    regime_summary,
)
from .response import FrequencyResponse
from .treatment import (
    SurfaceShadowing,
    check_treatment,
    combine,
    first_order_part,
    first_order_weight,
    kirchhoff_weight,
    outgoing_angles,
    window_height_statistics,
)

__all__ = [
    "BRDF_METHODS",
    "DEFAULT_POLARIZATION",
    "MODELS",
    "Lobe",
    "brdf",
    "dataset_layout",
    "direction_grid",
    "evaluate",
    "level_pairs",
    "lobe_summary",
]

MODELS = ("rr", "paper")
#: Polarisation treatment of :func:`brdf` by default (:data:`scatterkit.treatment.TREATMENTS`).
DEFAULT_POLARIZATION = "auto"


def direction_grid(resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre direction cosines covering the unit disk: ``u = e_x``, ``v = e_y``.

    Parameters
    ----------
    resolution : int
        Number of samples along each axis of the square [-1, 1]^2.

    Returns
    -------
    u, v : (resolution,) ndarray
        Centres ``-1 + (i + 1/2) 2 / resolution``.
    """
    if resolution < 2:
        raise ScatterkitValueError(f"resolution must be at least 2, got {resolution}")
    c = -1.0 + (np.arange(resolution) + 0.5) * 2.0 / resolution
    return c, c.copy()


@dataclass(frozen=True)
class Lobe:
    """Result of :func:`evaluate` at a list of directions.

    Attributes
    ----------
    brdf : (n_wavelengths, n_directions) ndarray
        BRDF in 1/sr (NaN where not propagating or not resolvable).
    albedo : (n_wavelengths,) ndarray
        Directional-hemispherical reflectance (integrated on the FFT grid).
    albedo_specular : (n_wavelengths,) ndarray
        Its coherent (specular) part, :math:`\\bar Q_{spec}|\\langle e^{-i\\gamma h}\\rangle|^2`.
    valid : (n_wavelengths, n_directions) bool ndarray
        Directions that are propagating and inside the resolvable cone.
    seconds : float
        Wall time of the evaluation.
    rel_error : (n_wavelengths, n_directions) ndarray or None
        Estimated relative error of ``brdf`` against the exact evaluation of the same
        discretised Eq. 44 (dimensionless; see :func:`brdf`, variable ``brdf_rel_error``).
    diagnostics : dict
        Counts of the route's fallbacks and clamps.
    """

    brdf: np.ndarray
    albedo: np.ndarray
    albedo_specular: np.ndarray
    valid: np.ndarray
    seconds: float
    rel_error: np.ndarray | None = None
    diagnostics: dict = field(default_factory=dict)


# -- geometry and polarisation factors ------------------------------------------------------
def _frame(theta_i: float, phi_i: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Omega'_perp, and the specular-azimuth unit vectors u_hat, v_hat (physics.md 1.3)."""
    c = np.array([math.cos(phi_i), math.sin(phi_i)])
    omega_t = math.sin(theta_i) * c
    u_hat = -c
    v_hat = np.array([-u_hat[1], u_hat[0]])  # z x u
    return omega_t, u_hat, v_hat


def _obliquity_factor(
    model: str, theta_i: float, ex: np.ndarray, ey: np.ndarray, eps: complex,
    u_hat: np.ndarray, v_hat: np.ndarray,
) -> np.ndarray:
    """The factor multiplying S / (lambda^2 A_w): C Qbar (rr) or tr[HQ(HQ)^+]/(2 ci co)."""
    from .polarization import church_q, far_field_h, obliquity_c, q_bar

    ez = np.sqrt(np.clip(1.0 - ex * ex - ey * ey, 0.0, None))
    theta_o = np.arccos(np.clip(ez, -1.0, 1.0))
    phi_o = np.arctan2(ex * v_hat[0] + ey * v_hat[1], ex * u_hat[0] + ey * u_hat[1])
    q = church_q(theta_i, theta_o, phi_o, eps)
    if model == "rr":
        return obliquity_c(theta_i, theta_o) * q_bar(q)
    hmat = far_field_h(theta_i, theta_o, phi_o)
    hq = hmat @ q
    tr = np.einsum("...ij,...ij->...", hq, np.conj(hq)).real
    return tr / (2.0 * math.cos(theta_i) * np.maximum(ez, 1e-300))


# -- polarisation treatments (issue 15; scatterkit.treatment) ------------------------------------
class _Treatment:
    """Per-direction factors of a treatment (:mod:`scatterkit.treatment`) for one lobe.

    ``"church"`` is :func:`_obliquity_factor` alone (the routes keep their own code for it);
    ``"kirchhoff"`` is :func:`scatterkit.polarization.kirchhoff_factor` times the patch's Smith
    shadowing-masking (:class:`scatterkit.treatment.SurfaceShadowing`); ``"auto"`` splits the
    lobe with the first-order spectrum :math:`I_1=e^{-g}\\gamma^2S_h`
    (:func:`scatterkit.treatment.combine`).
    """

    def __init__(self, resp: FrequencyResponse, polarization: str, model: str,
                 u_hat: np.ndarray, v_hat: np.ndarray) -> None:
        check_treatment(polarization)
        self.name, self.model = polarization, model
        self.theta_i, self.phi_i = resp.theta_i_rad, resp.phi_i_rad
        self.u_hat, self.v_hat = u_hat, v_hat
        fld = resp.field
        self.hbar, self.sigma = window_height_statistics(fld.heights_m, fld.weights)
        self.shadowing = None if polarization == "church" else _surface_shadowing(resp)
        self.height_acorr = (_first_order_autocorrelation(resp, self.hbar)
                             if polarization == "auto" else None)

    def factors(self, ex: np.ndarray, ey: np.ndarray, eps: complex
                ) -> tuple[np.ndarray, np.ndarray | None]:
        """Church's factor and the Kirchhoff factor times G (None for "church")."""
        church = _obliquity_factor(self.model, self.theta_i, ex, ey, eps, self.u_hat, self.v_hat)
        if self.shadowing is None:
            return church, None
        from .polarization import kirchhoff_factor

        theta_o, phi_o = outgoing_angles(ex, ey, self.u_hat, self.v_hat)
        kirch = kirchhoff_factor(self.theta_i, theta_o, phi_o, eps) * self.shadowing.factor(
            self.theta_i, self.phi_i, ex, ey)
        return church, kirch

    def first(self, sh: np.ndarray | None, gamma: np.ndarray) -> np.ndarray | None:
        """:math:`I_1` from the smoothed height spectrum :math:`S_h` (m^6), m^4."""
        return None if sh is None else first_order_weight(gamma, self.sigma) * sh

    def weight(self, gamma: np.ndarray) -> np.ndarray | float:
        return kirchhoff_weight(gamma, self.sigma) if self.name == "auto" else 1.0

    def values(self, total: np.ndarray, first: np.ndarray | None, gamma: np.ndarray,
               ex: np.ndarray, ey: np.ndarray, eps: complex
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Factor times spectrum, its first-order part, and the derivatives of the value with
        respect to S and to I_1 (for the error estimate)."""
        church, kirch = self.factors(ex, ey, eps)
        wk = self.weight(gamma)
        val = combine(self.name, total, first, church, kirch, 1.0, weight=wk)
        one = first_order_part(self.name, total, first, church)
        mix = (1.0 - wk) * church + wk * kirch
        if first is None:
            return val, one, mix, np.zeros_like(val)
        below = np.clip(first, 0.0, None) < np.clip(total, 0.0, None)
        return val, one, np.where(below, mix, church), np.where(below, np.abs(church - mix), 0.0)

    def split(self, total: np.ndarray, first: np.ndarray | None
              ) -> tuple[np.ndarray | float, np.ndarray]:
        """Bins' spectrum split into min(I_1, S) and max(S - I_1, 0)."""
        s = np.clip(total, 0.0, None)
        if first is None:
            return 0.0, s
        f = np.clip(first, 0.0, None)
        return np.minimum(f, s), np.maximum(s - f, 0.0)

    def albedo_parts(self, one: Any, rest: np.ndarray, gamma: np.ndarray, ex: np.ndarray,
                     ey: np.ndarray, eps: complex) -> np.ndarray:
        """Sums of the factors times the two parts: first-order (material, conductor), rest
        (conductor, material), unnormalised (multiply by df_x df_y / A_w)."""
        wk = self.weight(gamma)
        sums = []
        for e in (eps, PEC_EPS):
            church, kirch = self.factors(ex, ey, e)
            mix = (1.0 - wk) * church + wk * kirch
            sums.append((float(np.sum(church * one)), float(np.sum(mix * rest))))
        return np.array([sums[0][0], sums[1][0], sums[1][1], sums[0][1]])


def _lag_sum_at(resp: FrequencyResponse, acorr: np.ndarray, mu: np.ndarray | None,
                fx: np.ndarray, fy: np.ndarray, max_work: float) -> np.ndarray | None:
    """Direct Fourier sum of a half-plane autocorrelation (times ``mu``) at frequencies
    (fx, fy) (cycles/m): the smoothed spectrum there without interpolation, as
    :func:`_evaluate_exact` sums it; over the tensor grid of the distinct coordinates when that
    is cheaper; None if the work (multiply-adds) would exceed ``max_work``."""
    if fx.size == 0:
        return np.zeros(0)
    ry, dy, dx, wcol = _lag_sum_setup(resp)
    a = acorr[ry][:, :dx.size]
    if mu is not None:
        a = a * mu[ry][:, :dx.size]
    ux, ix = np.unique(fx, return_inverse=True)
    uy, iy = np.unique(fy, return_inverse=True)
    tensor_work = uy.size * a.size + uy.size * dx.size * ux.size
    point_work = 2 * fx.size * a.size
    if min(tensor_work, point_work) > max_work:
        return None
    if tensor_work <= point_work:
        t = np.exp(-2j * math.pi * np.multiply.outer(uy, dy)) @ a
        px = np.exp(-2j * math.pi * np.multiply.outer(dx, ux)) * wcol[:, None]
        return (t @ px).real[iy, ix]
    out = np.empty(fx.size)
    step = max(1, int(2e7 // a.size))
    for i in range(0, fx.size, step):
        py = np.exp(-2j * math.pi * np.multiply.outer(fy[i:i + step], dy))
        px = np.exp(-2j * math.pi * np.multiply.outer(fx[i:i + step], dx)) * wcol[None, :]
        out[i:i + step] = np.einsum("pr,rc,pc->p", py, a, px, optimize=True).real
    return out


def _surface_shadowing(resp: FrequencyResponse) -> SurfaceShadowing:
    """The patch's Smith shadowing table (cached on the response: source-independent)."""
    key = "surface_shadowing"
    if key not in resp._cache:
        fld = resp.field
        resp._cache[key] = SurfaceShadowing(fld.heights_m, fld.weights, fld.pitch_x_m,
                                            fld.pitch_y_m, azimuth0_rad=resp.phi_i_rad)
    return resp._cache[key]


def _first_order_autocorrelation(resp: FrequencyResponse, hbar: float) -> np.ndarray:
    """Half-plane autocorrelation of the windowed heights ``ihfft2(|F{w (h - hbar)}|^2)``, m^6
    (the layout of :meth:`FrequencyResponse.window_autocorrelation`; cached). Smoothed by the
    source coherence it is the first-order spectrum :math:`S_h` of the "auto" treatment; the
    window-weighted mean ``hbar`` is removed so that it holds no specular peak."""
    key = "first_order_autocorrelation"
    if key not in resp._cache:
        fld = resp.field
        spec = _fft.fft2(fld.weights * (fld.heights_m - hbar), s=resp.fft_shape)
        spec *= fld.pitch_x_m * fld.pitch_y_m
        resp._cache[key] = _fft.ihfft2(spec.real * spec.real + spec.imag * spec.imag)
    return resp._cache[key]


def _lagrange4(t: np.ndarray) -> np.ndarray:
    """Cubic Lagrange weights of nodes -1, 0, 1, 2 at t in [0, 1): shape (4, ...)."""
    return np.stack([
        -t * (t - 1) * (t - 2) / 6.0,
        (t + 1) * (t - 1) * (t - 2) / 2.0,
        -(t + 1) * t * (t - 2) / 2.0,
        (t + 1) * t * (t - 1) / 6.0,
    ])


def _keys_weights(t: np.ndarray) -> np.ndarray:
    """Keys (a = -1/2) cubic-convolution weights of taps -1, 0, 1, 2 at t in [0, 1)."""
    t2 = t * t
    t3 = t2 * t
    return np.stack([
        -0.5 * t3 + t2 - 0.5 * t,
        1.5 * t3 - 2.5 * t2 + 1.0,
        -1.5 * t3 + 2.0 * t2 + 0.5 * t,
        0.5 * t3 - 0.5 * t2,
    ]).astype(np.float32)


def _lagrange6_weights(t: np.ndarray) -> np.ndarray:
    """Quintic Lagrange weights of taps -2 .. 3 at t in [0, 1): shape (6, ...)."""
    nodes = np.arange(-2, 4)
    out = []
    for a in nodes:
        w = np.ones_like(t)
        for b in nodes:
            if b != a:
                w = w * (t - b) / (a - b)
        out.append(w)
    return np.stack(out)


def _interpolate(grid: np.ndarray, pos_y: np.ndarray, pos_x: np.ndarray,
                 kind: str = "cubic") -> np.ndarray:
    """Interpolate a periodic grid (FFT order) at fractional indices (float64).

    ``"cubic"`` is Keys' cubic convolution (16 taps): on the twice-oversampled grid of Eq. 44
    its relative L1 error on fully developed coherent speckle is about 2 %, 0.2 % at 4x
    oversampling; ``"linear"`` is bilinear (about 6 % and 1.6 %); ``"lagrange6"`` is the
    tensor quintic Lagrange interpolant (36 taps), used to estimate the error of the cubic
    one (their difference). Smoothed (partially coherent) lobes are far smoother than
    speckle, and the errors fall accordingly.
    """
    my, mx = grid.shape
    y0f = np.floor(pos_y)
    x0f = np.floor(pos_x)
    ty = pos_y - y0f
    tx = pos_x - x0f
    y0 = y0f.astype(np.intp)
    x0 = x0f.astype(np.intp)
    if kind == "linear":
        wy = np.stack([1 - ty, ty])
        wx = np.stack([1 - tx, tx])
        offsets: tuple[int, ...] = (0, 1)
    elif kind == "cubic":
        wy = _keys_weights(ty)
        wx = _keys_weights(tx)
        offsets = (-1, 0, 1, 2)
    elif kind == "lagrange6":
        wy = _lagrange6_weights(ty)
        wx = _lagrange6_weights(tx)
        offsets = (-2, -1, 0, 1, 2, 3)
    else:
        raise ScatterkitValueError(f"unknown interpolation {kind!r}; expected 'cubic' or 'linear'")
    out = np.zeros(pos_y.shape, dtype=np.float64)
    for a, oy in enumerate(offsets):
        rows = (y0 + oy) % my
        row_acc = np.zeros(pos_y.shape, dtype=np.float64)
        for b, ox in enumerate(offsets):
            row_acc += wx[b] * grid[rows, (x0 + ox) % mx]
        out += wy[a] * row_acc
    return out


def _interpolate_with_error(grid: np.ndarray, pos_y: np.ndarray, pos_x: np.ndarray,
                            kind: str = "cubic", log: bool = False,
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Quintic interpolant and an estimate of its error: its difference from Keys' cubic.

    The value is the tensor quintic Lagrange interpolant (36 taps); the estimate, the
    difference from the lower-order interpolant, bounds the quintic's error wherever the
    quintic is the more accurate of the two (local extrapolation, as in embedded Runge-Kutta
    pairs). With ``log`` the logarithm of a positive grid is interpolated where all taps are
    positive (steep power-law flanks are nearly linear in it); elsewhere the grid itself.
    ``kind="linear"`` takes the bilinear interpolant as the lower-order rule. The estimate is
    an absolute error of the value.
    """
    v6, v4, _ = _kernels.interpolate_pair(grid, pos_y, pos_x, log)
    if kind == "linear":
        v4 = _interpolate(grid, pos_y, pos_x, "linear")
    return v6, np.abs(v6 - v4)


# -- the fast route ----------------------------------------------------------------------------
def _block_sum(grid: np.ndarray, block: int) -> np.ndarray:
    """Sums over ``block`` x ``block`` tiles (the last tiles may be smaller)."""
    if block == 1:
        return grid
    my, mx = grid.shape
    ny, nx = -(-my // block), -(-mx // block)
    if ny * block != my or nx * block != mx:
        padded = np.zeros((ny * block, nx * block), dtype=grid.dtype)
        padded[:my, :mx] = grid
        grid = padded
    return grid.reshape(ny, block, nx, block).sum(axis=(1, 3))


def _disk_box(m: int, df: float, lam: float, centre: float, guard: int) -> np.ndarray:
    """FFT indices (in FFT order) of the bins whose direction cosine lies in [-1, 1], plus guard.

    Returned in increasing frequency (as after fftshift), so that the box is a regular
    sub-grid in frequency.
    """
    # bins p with |lam * f_p - centre| < 1, f_p = p_signed * df
    lo = math.floor((centre - 1.0) / (lam * df)) - guard
    hi = math.ceil((centre + 1.0) / (lam * df)) + guard
    lo, hi = max(lo, -(m // 2)), min(hi, (m - 1) // 2)
    return np.arange(lo, hi + 1) % m


def _coherence_on_lags(kernel: str, radius: np.ndarray, scale: float) -> np.ndarray:
    """mu(scale * radius) on the lag grid, float64 closed form.

    (A float32 table would add a smooth error of ~1e-7 to mu, which the Fourier transform of
    the coherent peak's autocorrelation turns into a floor at ~1e-7 of the peak.)
    """
    from .source import coherence_function

    if kernel == "ball":
        return _kernels.mu_ball(radius, scale)  # the same formula, one compiled pass
    return coherence_function(radius * scale, method=kernel)


def _mu_series(kernel: str, n: int) -> float:
    """Coefficient of b^(2n) in the Taylor series of mu_0(b) (``source._mu_ball``/``_mu_disk``)."""
    from math import factorial

    if kernel == "disk":  # 2 J1(b)/b
        return (-1) ** n / (4.0**n * factorial(n) * factorial(n + 1))
    double_fact = 1.0
    for m in range(2 * n + 3, 0, -2):
        double_fact *= m
    return 3.0 * (-1) ** n / (2.0**n * factorial(n) * double_fact)  # 3 j1(b)/b


#: The coherent part is evaluated pointwise (series in the source size) while
#: b = k (rho/s) L_max (L_max the patch diagonal) stays below this: the largest term of the
#: alternating series is then below ~20 times the sum, a loss of about 1.5 digits.
POINTWISE_COHERENT_MAX_B = 8.0

#: Largest number of (unique frequency x map column x moment) products per wavelength of the
#: pointwise coherent part; above it (long explicit direction lists) the grid is used and counted.
POINTWISE_COHERENT_MAX_WORK = 4e9


def _window_derivatives(wvec: np.ndarray, pitch: float, g: np.ndarray, order: int) -> np.ndarray:
    """:math:`\\partial_g^p |X(g)|^2` for p = 0 .. order, X the DTFT of a 1-D window (metres).

    :math:`X(g) = \\Delta\\sum_n w_n e^{-i g x_n}` (x centred on the patch; :math:`|X|^2` does
    not depend on the origin); shape (order + 1, g.size), real.
    """
    from math import comb

    n = wvec.size
    x = (np.arange(n) - 0.5 * (n - 1)) * pitch
    powers = np.empty((n, order + 1), dtype=complex)
    powers[:, 0] = wvec * pitch
    for m in range(1, order + 1):
        powers[:, m] = powers[:, m - 1] * (-1j * x)
    moments = np.empty((order + 1, g.size), dtype=complex)
    for a in range(0, g.size, 512):
        moments[:, a:a + 512] = (np.exp(-1j * np.outer(g[a:a + 512], x)) @ powers).T
    out = np.empty((order + 1, g.size))
    for p in range(order + 1):
        acc = np.zeros(g.size, dtype=complex)
        for m in range(p + 1):
            acc += comb(p, m) * moments[m] * np.conj(moments[p - m])
        out[p] = acc.real
    return out


def _series_matrix(b_scale: float, quad: tuple, kernel: str, b_max: float
                   ) -> tuple[np.ndarray, float]:
    """C[p, q] with F{A_w mu} = sum_pq C_pq d^p|X|^2 d^q|Y|^2, and the size of the first
    omitted term relative to the largest one."""
    from math import factorial

    qxx, qxy, qyy = quad
    terms = []
    n = 0
    while True:
        size = abs(_mu_series(kernel, n)) * b_max ** (2 * n)
        terms.append(size)
        if (n > 2 and size < 1e-13 * max(terms)) or n >= 40:
            break
        n += 1
    n_terms = n  # terms 0 .. n - 1 are summed, term n bounds the truncation
    order = 2 * (n_terms - 1)
    cmat = np.zeros((order + 1, order + 1))
    for m in range(n_terms):
        scale = _mu_series(kernel, m) * b_scale ** (2 * m) * (-1) ** m
        for a in range(m + 1):
            for b in range(m - a + 1):
                c = m - a - b
                w = factorial(m) / (factorial(a) * factorial(b) * factorial(c))
                w *= qxx**a * (2 * qxy) ** b * qyy**c
                if w != 0.0:
                    cmat[2 * a + b, b + 2 * c] += scale * w
    return cmat, terms[-1] / max(terms)


def _coherent_series(fld: Any, gx: np.ndarray, gy: np.ndarray, b_scale: float, quad: tuple,
                     kernel: str, b_max: float, *, grid: bool = False
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed coherent lobe :math:`\\mathcal F\\{\\mathcal A_w\\mu\\}` (m^4), pointwise.

    :math:`\\mu(\\mathbf d) = \\sum_n \\mu_n (k\\rho/s)^{2n} (\\mathbf d^T Q\\mathbf d)^n` and,
    for the separable window, :math:`\\mathcal F\\{d_x^p d_y^q\\mathcal A_w\\} = (-1)^n
    \\partial_x^p|X|^2\\,\\partial_y^q|Y|^2` (p + q = 2n), so each term is a product of 1-D
    sums: exact at the direction's own frequency, the nulls of the window's sidelobes included.

    With ``grid`` the result is the (gy.size, gx.size) grid of all pairs; otherwise pointwise
    at (gx[i], gy[i]). Returns the value and an error bound (truncation of the series and the
    round-off of its terms).
    """
    cmat, trunc = _series_matrix(b_scale, quad, kernel, b_max)
    order = cmat.shape[0] - 1
    ux, ix = np.unique(gx, return_inverse=True)
    uy, iy = np.unique(gy, return_inverse=True)
    dx = _window_derivatives(fld.window_x, fld.pitch_x_m, ux, order)
    dy = _window_derivatives(fld.window_y, fld.pitch_y_m, uy, order)
    eps = np.finfo(float).eps
    if grid:
        value = (dy.T @ cmat.T @ dx)[np.ix_(iy, ix)]
        size = (np.abs(dy.T) @ np.abs(cmat.T) @ np.abs(dx))[np.ix_(iy, ix)]
    else:  # in chunks of directions: the temporaries stay bounded (4 x 4096 x P floats)
        value, size = np.empty(gx.size), np.empty(gx.size)
        acm = np.abs(cmat)
        for a in range(0, gx.size, 4096):
            sl = slice(a, a + 4096)
            u = dx.T[ix[sl]]  # (n, P)
            v = dy.T[iy[sl]]
            value[sl] = np.einsum("np,np->n", u @ cmat, v)
            size[sl] = np.einsum("np,np->n", np.abs(u) @ acm, np.abs(v))
    return value, (trunc + 50 * eps) * size


#: The direct lag sums replace the interpolated residual grid where its error estimate exceeds
#: this fraction of the residual value.
DIRECT_RESIDUAL_FRACTION = 3e-3

#: The direct lag sum replaces the interpolated coherent grid where the grid's error estimate
#: exceeds this fraction of the whole value (elsewhere it is negligible).
DIRECT_COHERENT_FRACTION = 1e-3


def _coherent_direct(resp: FrequencyResponse, mu: np.ndarray | None, gx: np.ndarray,
                     gy: np.ndarray, *, tensor: bool) -> tuple[np.ndarray, np.ndarray]:
    """:math:`\\mathcal F\\{\\mathcal A_w\\mu\\}` by the direct sum over the window's lags (m^4).

    :math:`\\mathcal A_w\\mu` is real and even under :math:`\\mathbf d\\to-\\mathbf d`, so the sum
    over the half plane of lags is :math:`\\sum M(\\cos G_x d_x\\cos G_y d_y - \\sin G_x d_x
    \\sin G_y d_y)`: two real matrix products, exact at each direction's own frequency (no
    grid, no series; missing points allowed). With ``tensor`` the result is the
    (gy.size, gx.size) grid of all pairs, else pointwise. Returns the value and a round-off
    bound.
    """
    fld = resp.field
    rows, cols = fld.heights_m.shape
    my = resp.fft_shape[0]
    wa = resp.window_autocorrelation().real
    # the support of the autocorrelation: |dy| < rows, 0 <= dx < cols
    ry = np.concatenate([np.arange(rows), np.arange(my - rows + 1, my)])
    m = wa[np.ix_(ry, np.arange(cols))]
    if mu is not None:
        m = m * mu[np.ix_(ry, np.arange(cols))]
    m = m * np.where(np.arange(cols) == 0, 1.0, 2.0)[None, :]  # dx > 0 stands for -dx too
    dy = np.where(ry < my / 2, ry, ry - my) * fld.pitch_y_m
    dx = np.arange(cols) * fld.pitch_x_m
    eps = np.finfo(float).eps
    bound = 4 * eps * math.sqrt(math.log2(m.size)) * float(np.linalg.norm(m))
    # -- issue 15 (curvature): a complex window (scatterkit.curvature) has a Hermitian, not
    # real, autocorrelation: Re(M e^{-i G.d}) adds Im(M) sin(G.d)
    mi = None
    if getattr(resp, "complex_window", False):
        mi = resp.window_autocorrelation().imag[np.ix_(ry, np.arange(cols))]
        if mu is not None:
            mi = mi * mu[np.ix_(ry, np.arange(cols))]
        mi = mi * np.where(np.arange(cols) == 0, 1.0, 2.0)[None, :]
        bound = 4 * eps * math.sqrt(math.log2(m.size)) * math.hypot(
            float(np.linalg.norm(m)), float(np.linalg.norm(mi)))
    # -- end of issue 15
    # the row products as (m^T c^T)^T: the BLAS runs the long dimension first 1.5-4x faster
    # for few distinct G_y (the round-off order only differs)
    mt = m.T
    mit = None if mi is None else mi.T
    if tensor:
        cy, sy = np.cos(np.outer(gy, dy)), np.sin(np.outer(gy, dy))
        cx, sx = np.cos(np.outer(gx, dx)), np.sin(np.outer(gx, dx))
        value = (mt @ cy.T).T @ cx.T - (mt @ sy.T).T @ sx.T
        if mit is not None:
            value += (mit @ cy.T).T @ sx.T + (mit @ sy.T).T @ cx.T
        return value, np.full(value.shape, bound)
    value = np.empty(gx.size)
    for a in range(0, gx.size, 256):
        sl = slice(a, a + 256)
        ax, ay = np.outer(gx[sl], dx), np.outer(gy[sl], dy)
        value[sl] = (np.einsum("nk,nk->n", (mt @ np.cos(ay).T).T, np.cos(ax))
                     - np.einsum("nk,nk->n", (mt @ np.sin(ay).T).T, np.sin(ax)))
        if mit is not None:
            value[sl] += (np.einsum("nk,nk->n", (mit @ np.cos(ay).T).T, np.sin(ax))
                          + np.einsum("nk,nk->n", (mit @ np.sin(ay).T).T, np.cos(ax)))
    return value, np.full(value.shape, bound)


#: Work limits of the direct lag sums per wavelength (multiply-adds): the larger of a fixed
#: floor and a fraction of the wavelength's own transforms (so that they add at most about
#: that fraction to the run time of large maps). Points beyond the limit keep their
#: interpolated value and are counted (worst points first).
DIRECT_RESIDUAL_MIN_WORK = 2e8
DIRECT_COHERENT_MIN_WORK = 1e8
DIRECT_WORK_FRACTION = 0.25


#: Largest memory (bytes) of the phase factors the direct residual sums keep across levels.
RESIDUAL_PHASE_CACHE_BYTES = 256 * 2**20


def _lag_sum_setup(resp: FrequencyResponse) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                     np.ndarray]:
    """Rows of the half-plane lag grid inside the support, and the lags (metres)."""
    fld = resp.field
    rows, cols = fld.heights_m.shape
    my = resp.fft_shape[0]
    ry = np.concatenate([np.arange(rows), np.arange(my - rows + 1, my)])
    dy = np.where(ry < my / 2, ry, ry - my) * fld.pitch_y_m
    dx = np.arange(cols) * fld.pitch_x_m
    wcol = np.where(np.arange(cols) == 0, 1.0, 2.0)
    return ry, dy, dx, wcol


def _residual_direct(resp: FrequencyResponse, mu: np.ndarray | None, gx: np.ndarray,
                     gy: np.ndarray, gamma: np.ndarray, levels: tuple[int, int],
                     max_work: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The residual part at (gx, gy) by direct lag sums of every level, no interpolation.

    Each point combines its own cubic stencil of levels (Lagrange weights of its own gamma);
    returns the value, the gamma fourth difference times the Lagrange error factor, and a
    round-off bound, or None when the work (multiply-adds) would exceed ``max_work``.

    A level is summed only at the points whose stencil (and the one level more of the fourth
    difference) holds it: the sum over the lag rows once per distinct :math:`G_y` of those
    points (one complex matrix product), then over the lag columns at each point.
    """
    if gx.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    ry, dy, dx, wcol = _lag_sum_setup(resp)
    lo, hi = levels
    g0, dg = float(resp.gamma_levels_per_m[0]), resp.gamma_step_per_m
    pos = (gamma - g0) / dg
    j1 = np.clip(np.floor(pos), lo + 1, hi - 3).astype(np.int64)
    t = pos - j1
    lw = _lagrange4(t)
    omega = np.abs((t + 1) * t * (t - 1) * (t - 2)) / 24.0
    plan = []
    work = 0.0
    for j in range(lo, hi + 1):
        users = np.flatnonzero((j - j1 + 1 >= 0) & (j - j1 + 1 <= 4))
        if users.size == 0:
            continue
        uy, iy = np.unique(gy[users], return_inverse=True)
        # complex products: the lag rows (4 real multiply-adds each), then the columns with
        # their phase factors (a complex exponential counted as 8)
        work += 4.0 * uy.size * ry.size * dx.size + 12.0 * users.size * dx.size
        plan.append((j, users, uy, iy))
    if work > max_work:
        return None
    value = np.zeros(gx.size)
    diff4 = np.zeros(gx.size)
    noise = np.zeros(gx.size)
    eps = np.finfo(float).eps
    # the support's rows are two slices of the half plane (non-negative and negative lags):
    # views, no gathered copies
    n_rows, my, ncol = resp.field.heights_m.shape[0], resp.fft_shape[0], dx.size
    parts = (slice(0, n_rows), slice(my - n_rows + 1, my))
    dys = (dy[:n_rows], dy[n_rows:])
    weights = [wcol[None, :] if mu is None else mu[sl, :ncol] * wcol[None, :] for sl in parts]
    # the phase factors of the lag rows (per distinct G_y) and columns (per point) are the same
    # for every level: computed once (bounded: RESIDUAL_PHASE_CACHE_BYTES) and gathered per level
    all_y, all_iy = np.unique(gy, return_inverse=True)
    cache_phases = (all_y.size * dy.size + gx.size * ncol) * 16 <= RESIDUAL_PHASE_CACHE_BYTES
    if cache_phases:
        row_phase = [np.exp(-1j * np.outer(all_y, dyp)) for dyp in dys]
        col_phase = np.exp(-1j * np.outer(gx, dx))
    for j, users, uy, iy in plan:
        acorr = resp.residual_autocorrelation(j)
        ystage = np.zeros((uy.size, ncol), dtype=complex)  # (distinct G_y, lag columns)
        norm2 = 0.0
        if cache_phases:  # the rows of all_y that are this level's uy (both sorted)
            which = np.unique(all_iy[users])
        for part, (sl, dyp, wp) in enumerate(zip(parts, dys, weights, strict=True)):
            m = acorr[sl, :ncol] * wp
            ey = row_phase[part][which] if cache_phases else np.exp(-1j * np.outer(uy, dyp))
            # (m^T ey^T)^T: the same product with the long dimension first, which the BLAS
            # runs several times faster for few distinct G_y (round-off order only differs)
            ystage += (m.T @ ey.T).T
            norm2 += float(np.vdot(m, m).real)
        s_j = np.empty(users.size)
        for a in range(0, users.size, 512):
            sl = slice(a, a + 512)
            phase = (col_phase[users[sl]] if cache_phases
                     else np.exp(-1j * np.outer(gx[users[sl]], dx)))
            s_j[sl] = np.einsum("nk,nk->n", ystage[iy[sl]], phase).real
        off = j - j1[users] + 1
        inner = off <= 3
        pts = users[inner]
        value[pts] += lw[off[inner], pts] * s_j[inner]
        diff4[users] += _kernels.FOURTH_DIFFERENCE[off] * s_j
        bound = 4 * eps * math.sqrt(math.log2(ry.size * ncol)) * math.sqrt(norm2)
        noise[pts] += np.abs(lw[off[inner], pts]) * bound
    return value, np.abs(diff4) * omega, noise


def _coherent_direct_at(resp: FrequencyResponse, mu: np.ndarray | None, gx: np.ndarray,
                        gy: np.ndarray, max_work: float,
                        ) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`_coherent_direct` at the points (gx, gy), over the tensor grid of their distinct
    coordinates when that is cheaper; None if the work (multiply-adds) would exceed
    ``max_work``."""
    if gx.size == 0:
        return np.zeros(0), np.zeros(0)
    rows, cols = resp.field.heights_m.shape
    lags = (2 * rows - 1) * cols
    ux, ix = np.unique(gx, return_inverse=True)
    uy, iy = np.unique(gy, return_inverse=True)
    tensor_work = 2 * (uy.size * lags + uy.size * cols * ux.size)
    point_work = 2 * gx.size * lags
    if min(tensor_work, point_work) > max_work:
        return None
    if tensor_work <= point_work:
        val, bnd = _coherent_direct(resp, mu, ux, uy, tensor=True)
        return val[iy, ix], bnd[iy, ix]
    return _coherent_direct(resp, mu, gx, gy, tensor=False)


def _smooth_rows(acorr: np.ndarray, mu: np.ndarray | None, scratch: np.ndarray | None,
                 big: np.ndarray | None, fft_shape: tuple[int, int], rows: np.ndarray,
                 shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray | None]:
    """Rows ``rows`` of the smoothed lobe ``hfft2(acorr * mu)`` (Eq. 44), float64.

    With ``big`` (zeroed, ``refine`` times as many rows as ``acorr``, its columns) the lags are
    embedded in it first: the same lobe on a finer frequency grid (the lag columns beyond
    ``acorr``'s are zero and are not transformed along the rows). Returns the rows and the
    scratch buffer.
    """
    cmy = fft_shape[0]
    if mu is None:
        spec = acorr  # the cached level itself: not to be overwritten
    else:
        if scratch is None:
            scratch = np.empty_like(acorr)
        spec = _kernels.scale_by_coherence(acorr, mu, scratch)
    if big is not None:  # embed the lags in a larger box: a finer frequency grid
        my = big.shape[0]
        half = cmy // 2
        big[:half] = spec[:half]
        big[half:my - (cmy - half)] = 0.0  # the previous transform ran in place
        big[my - (cmy - half):] = spec[half:]
        spec = big  # the columns beyond the stored lags are zero: hfft2_rows pads them
    # scratch and big are this route's own buffers, rewritten before every use: transformed
    # in place
    return _fft.hfft2_rows(spec, shape, rows, overwrite_x=spec is not acorr), scratch


def _evaluate_levels(
    resp: FrequencyResponse,
    *,
    ratio: float,
    wavelengths_m: np.ndarray,
    ex: np.ndarray,
    ey: np.ndarray,
    eps: np.ndarray,
    kernel: str,
    model: str,
    progress: Any = None,
    interpolation: str = "cubic",
    refine: int = 1,
    polarization: str = "church",
) -> tuple[np.ndarray, np.ndarray, dict]:
    r"""Fast route: the lobe split into its coherent part and the levels' residual part.

    With :math:`c(\gamma)` the coherent mean (:meth:`FrequencyResponse.coherent_mean_at`) the
    smoothed lobe is

    .. math:: S_\gamma(\mathbf G_0) = |c(\gamma)|^2\,\mathcal F\{\mathcal A_w\mu\}(\mathbf G_0)
              + \sum_l L_l(\gamma)\,\mathcal F\{\mathcal R_l\mu\}(\mathbf G_0),

    :math:`\mathcal A_w` the window's autocorrelation and :math:`\mathcal R_l` the residual
    autocorrelation of level l (:meth:`FrequencyResponse.residual_autocorrelation`).

    - The coherent part uses each direction's own :math:`\gamma`. For sources small enough
      (:data:`POINTWISE_COHERENT_MAX_B`) and a separable window (no missing points) it is
      evaluated at each direction's own :math:`\mathbf G_0` from a series in the source
      size (:func:`_coherent_series`); otherwise on the FFT grid (one float64 Hermitian FFT
      per wavelength) and interpolated in its logarithm.
    - For every wavelength the propagating bins of the zero-padded FFT grid get their own
      :math:`\gamma`; the residual lobes of the levels whose cubic stencil covers them are
      combined with Lagrange weights into one grid (a box around the propagating disk),
      integrated over the hemisphere (albedo) and interpolated at the directions (Keys).
      Near the horizon each level is interpolated at the direction and combined there.
    - Everything is float64.

    Besides the BRDF and the albedo it returns ``rel_error`` (an estimate of
    :math:`|f - f_{exact}|/f` at each point: the difference between the cubic and a quintic
    interpolant, the fourth difference over the levels times the cubic Lagrange error factor,
    the round-off floor of each transform, the error of :math:`c` and of the truncated series)
    and counts of the fallbacks and clamps.

    ``refine = 2`` evaluates the smoothed lobes on a grid twice as fine (zero-padding the lag
    domain only): the lobe is critically sampled on the stored grid, so when the coherence
    radius is not much smaller than the patch the interpolation to arbitrary directions needs
    it.
    """
    fld = resp.field
    cmy, cmx = resp.fft_shape
    my, mx = refine * cmy, refine * cmx
    theta_i = resp.theta_i_rad
    cos_i = math.cos(theta_i)
    omega_t, u_hat, v_hat = _frame(theta_i, resp.phi_i_rad)
    g0, dg = float(resp.gamma_levels_per_m[0]), resp.gamma_step_per_m
    n_levels = resp.n_levels
    dfx, dfy = 1.0 / (mx * fld.pitch_x_m), 1.0 / (my * fld.pitch_y_m)
    lag_radius = resp.lag_radius() if ratio > 0 else None
    n_wl, n_pts = wavelengths_m.size, ex.size
    out = np.full((n_wl, n_pts), np.nan)
    rel_error = np.full((n_wl, n_pts), np.nan)
    albedo = np.zeros(n_wl)
    white = np.zeros(n_wl)  # the same lobe's albedo for a perfect conductor (white furnace)
    facet = np.zeros(n_wl)  # ... with Fresnel's reflectance at the facet (half vector)
    r2 = ex * ex + ey * ey
    prop = r2 < 1.0
    guard = 3  # the cubic interpolation reaches two bins beyond the disk
    counts = {"clamped_negative": 0, "coherent_pointwise_wavelengths": 0,
              "residual_direct_points": 0, "residual_interpolated_points": 0,
              "coherent_direct_points": 0, "coherent_grid_points": 0,
              "coherent_grid_reason": ""}
    eps64 = np.finfo(float).eps
    fft_noise = 4.0 * eps64 * math.sqrt(math.log2(my * mx))
    separable = fld.window_x is not None and fld.window_y is not None
    cphi, sphi = math.cos(resp.phi_i_rad), math.sin(resp.phi_i_rad)
    quad = (cos_i**2 * cphi**2 + sphi**2, (cos_i**2 - 1.0) * cphi * sphi,
            cos_i**2 * sphi**2 + cphi**2)
    # largest lag |Omega' x d| over the window's autocorrelation (a corner of the lag box)
    lx, ly = fld.heights_m.shape[1] * fld.pitch_x_m, fld.heights_m.shape[0] * fld.pitch_y_m
    l_max = max(math.sqrt(max(quad[0] * lx * lx + 2 * quad[1] * lx * sy * ly
                              + quad[2] * ly * ly, 0.0)) for sy in (1.0, -1.0))
    wa = resp.window_autocorrelation()
    wspec = resp.window_spectrum()
    w_rms = float(np.linalg.norm(np.abs(wspec) ** 2)) / math.sqrt(wspec.size)
    # polarisation treatment (issue 15): "church" keeps the code below as it is
    treat = _Treatment(resp, polarization, model, u_hat, v_hat)
    first_part = None if polarization == "church" else np.full((n_wl, n_pts), np.nan)
    parts = np.zeros((4, n_wl))
    for il, lam in enumerate(wavelengths_m):
        k = 2 * math.pi / lam
        rows = _disk_box(my, dfy, lam, omega_t[1], guard)
        cols = _disk_box(mx, dfx, lam, omega_t[0], guard)
        fy = np.where(rows < my / 2, rows, rows - my) * dfy
        fx = np.where(cols < mx / 2, cols, cols - mx) * dfx
        bey = (lam * fy - omega_t[1])[:, None]
        bex = (lam * fx - omega_t[0])[None, :]
        br2 = bex * bex + bey * bey
        inside = br2 < 1.0
        bgamma = k * (cos_i + np.sqrt(np.clip(1.0 - br2, 0.0, None)))
        pos = (bgamma - g0) / dg
        # the stencil base of every bin, within the range the wavelength needs (level_pairs)
        base_lo = max(math.floor((k * cos_i - g0) / dg), 1)
        base_hi = min(math.floor((k * (cos_i + 1.0) - g0) / dg), n_levels - 4)
        j1 = np.clip(np.floor(pos), base_lo, base_hi)
        tb = pos - j1
        lw = np.ascontiguousarray(_lagrange4(tb))  # (4, box)
        omega_b = np.abs((tb + 1) * tb * (tb - 1) * (tb - 2)) / 24.0
        j1 = j1.astype(np.int32)
        # the lobe is continued a few bins past the horizon (gamma frozen at k cos theta_i), so
        # that directions near grazing interpolate a continuous field; further out, nothing
        ring = (1.0 + guard * lam * max(dfx, dfy)) ** 2
        j1[br2 >= ring] = -10
        mu = None
        if lag_radius is not None:
            mu = _coherence_on_lags(kernel, lag_radius, k * ratio)
        lo, hi = base_lo - 1, base_hi + 3
        # the requested directions, in box coordinates
        fx0 = (ex + omega_t[0]) / lam
        fy0 = (ey + omega_t[1]) / lam
        ok = prop & (np.abs(fx0) <= 0.5 / fld.pitch_x_m) & (np.abs(fy0) <= 0.5 / fld.pitch_y_m)
        idx = np.flatnonzero(ok)
        py = (fy0[idx] - fy[0]) / dfy
        px = (fx0[idx] - fx[0]) / dfx
        gamma_pt = k * (cos_i + np.sqrt(1.0 - r2[idx]))
        # near the horizon gamma changes like sqrt(1 - |e|^2) across a bin: there each level
        # is interpolated at the direction and combined with the direction's own weights
        grazing = np.flatnonzero(r2[idx] > GRAZING_R2)
        gpos = (gamma_pt[grazing] - g0) / dg
        gj1 = np.clip(np.floor(gpos), base_lo, base_hi).astype(np.int64)
        gt = gpos - gj1
        glw = _lagrange4(gt)
        gomega = np.abs((gt + 1) * gt * (gt - 1) * (gt - 2)) / 24.0
        gpx = fx0[idx][grazing] / dfx  # full-grid column index (the level lobes keep all columns)
        gacc = np.zeros(grazing.size)
        gacc6 = np.zeros(grazing.size)
        gdiff4 = np.zeros(grazing.size)
        combined = np.zeros(inside.shape)
        diff4 = np.zeros(inside.shape)
        local_rows = np.arange(rows.size)
        scratch = None
        big = None if refine == 1 else np.zeros((my, cmx // 2 + 1), dtype=complex)

        for j in range(lo, hi + 1):
            smooth, scratch = _smooth_rows(resp.residual_autocorrelation(j), mu, scratch, big,
                                           resp.fft_shape, rows, (my, mx))
            _kernels.accumulate_level_with_error(combined, diff4, smooth, local_rows, cols, j1,
                                                 lw, j)
            gsel = np.flatnonzero((j - gj1 >= -1) & (j - gj1 <= 3))
            if gsel.size:
                off = j - gj1[gsel] + 1
                v6, v4, _ = _kernels.interpolate_pair(smooth, py[grazing[gsel]], gpx[gsel], False)
                use = off <= 3
                gacc[gsel[use]] += glw[off[use], gsel[use]] * v4[use]
                gacc6[gsel[use]] += glw[off[use], gsel[use]] * v6[use]
                gdiff4[gsel] += _kernels.FOURTH_DIFFERENCE[off] * v4
            if progress is not None:
                progress()
        # work limits of the direct sums: a fraction of this wavelength's transforms
        fft_work = (hi - lo + 1) * 1.25 * my * mx * math.log2(my * mx)
        budget_r = max(DIRECT_RESIDUAL_MIN_WORK, DIRECT_WORK_FRACTION * fft_work)
        budget_c = max(DIRECT_COHERENT_MIN_WORK, DIRECT_WORK_FRACTION * fft_work)
        # round-off floor of the levels' transforms, weighted as each bin uses them
        rms = np.array([resp.residual_rms(j) if lo <= j <= hi else 0.0
                        for j in range(n_levels)])
        jb = np.clip(j1, 1, n_levels - 3)
        floor_box = fft_noise * sum(np.abs(lw[m]) * rms[jb - 1 + m] for m in range(4))
        # -- the coherent part: |c(gamma)|^2 F{A_w mu}
        c2_box, c_bound = resp.coherent_power_at(bgamma)
        c2_pt, _ = resp.coherent_power_at(gamma_pt)
        b_scale = k * ratio
        # -- the residual part at the directions
        res_pt, res_err = _interpolate_with_error(combined, py, px, interpolation)
        gam_err = _interpolate(np.abs(diff4) * omega_b, py, px, "linear")
        floor_pt = _interpolate(floor_box, py, px, "linear")
        res_pt[grazing] = gacc6
        res_err[grazing] = np.abs(gacc - gacc6)
        gam_err[grazing] = np.abs(gdiff4) * gomega
        # -- the coherent part at the directions and on the bins
        series = separable and b_scale * l_max <= POINTWISE_COHERENT_MAX_B and (
            (np.unique(fx0[idx]).size + cols.size) * fld.heights_m.shape[1]
            + (np.unique(fy0[idx]).size + rows.size) * fld.heights_m.shape[0]
        ) * 40 <= POINTWISE_COHERENT_MAX_WORK
        if series:
            counts["coherent_pointwise_wavelengths"] += 1
            coh_box, _ = _coherent_series(fld, 2 * math.pi * fx, 2 * math.pi * fy, b_scale,
                                          quad, kernel, b_scale * l_max, grid=True)
            coh_pt, coh_err = _coherent_series(fld, 2 * math.pi * fx0[idx],
                                               2 * math.pi * fy0[idx], b_scale, quad, kernel,
                                               b_scale * l_max)
        else:
            # on the bins (albedo): one float64 Hermitian FFT, exact there; at the directions
            # its log-interpolation, replaced by the direct lag sum wherever its error estimate
            # matters against the whole value
            coh_grid, scratch = _smooth_rows(wa, mu, scratch, big, resp.fft_shape, rows,
                                             (my, mx))
            coh_box = coh_grid[:, cols]
            coh_pt, coh_4, null = _kernels.interpolate_pair(coh_box, py, px, True)
            if grazing.size:  # the box stops a few bins past the horizon: use the full rows
                coh_pt[grazing], coh_4[grazing], null[grazing] = _kernels.interpolate_pair(
                    coh_grid, py[grazing], gpx, True)
            coh_err = np.abs(coh_pt - coh_4) + fft_noise * w_rms
            # where the log-linear interpolant differs too (an under-resolved flank, where the
            # two higher-order rules can agree and both be wrong) or a tap is at a null, the
            # direct sum is taken: the grid is kept only where even the linear rule is good
            lin = np.exp(_interpolate(np.log(np.maximum(coh_box, np.finfo(float).tiny)), py,
                                      px, "linear"))
            if grazing.size:
                lin[grazing] = coh_pt[grazing]
                null[grazing] = True
            suspect = np.maximum(coh_err, np.abs(lin - coh_pt))
        # where the interpolation of the residual grid is not good enough (the sidelobes of
        # the specular beam in the interference term, speckle), direct lag sums per level
        need_r = np.flatnonzero(ERROR_SAFETY * res_err > DIRECT_RESIDUAL_FRACTION * (
            np.abs(res_pt) + c2_pt * np.abs(coh_pt)))
        # worst first; as many as the work limit allows
        need_r = need_r[np.argsort(-res_err[need_r] / np.maximum(
            np.abs(res_pt[need_r]) + c2_pt[need_r] * np.abs(coh_pt[need_r]), 1e-300))]
        take = need_r.size
        while take:
            sel = need_r[:take]
            done_r = _residual_direct(resp, mu, 2 * math.pi * fx0[idx][sel],
                                      2 * math.pi * fy0[idx][sel], gamma_pt[sel], (lo, hi),
                                      budget_r)
            if done_r is not None:
                counts["residual_direct_points"] += int(sel.size)
                res_pt[sel], gam_err[sel], floor_pt[sel] = done_r
                res_err[sel] = 0.0
                break
            take //= 2
        counts["residual_interpolated_points"] += int(need_r.size - take)
        if not series:
            need = np.flatnonzero(null | (ERROR_SAFETY * c2_pt * suspect
                                          > DIRECT_COHERENT_FRACTION
                                          * (np.abs(c2_pt * coh_pt) + np.abs(res_pt))))
            need = need[np.argsort(-c2_pt[need] * suspect[need] / np.maximum(
                np.abs(c2_pt[need] * coh_pt[need]) + np.abs(res_pt[need]), 1e-300))]
            take = need.size
            while take:
                sel = need[:take]
                done = _coherent_direct_at(resp, mu, 2 * math.pi * fx0[idx][sel],
                                           2 * math.pi * fy0[idx][sel], budget_c)
                if done is not None:
                    counts["coherent_direct_points"] += int(sel.size)
                    coh_pt[sel], coh_err[sel] = done
                    break
                take //= 2
            if take < need.size:
                counts["coherent_grid_points"] += int(need.size - take)
                counts["coherent_grid_reason"] = (
                    f"the direct lag sum at all {need.size} directions would exceed "
                    f"{budget_c:.2g} multiply-adds per wavelength")
        coh_err = coh_err + (2.0 * np.sqrt(c2_pt) * c_bound + c_bound**2) * np.abs(coh_pt) / (
            np.maximum(c2_pt, 1e-300))
        total_box = combined + c2_box * coh_box
        np.maximum(total_box, 0.0, out=total_box)  # round-off and interpolation undershoot
        sh_box = sh_pt = sh_err = None
        if treat.height_acorr is not None:  # "auto": the first-order spectrum S_h (no gamma)
            sh_grid, scratch = _smooth_rows(treat.height_acorr, mu, scratch, big, resp.fft_shape,
                                            rows, (my, mx))
            sh_box = sh_grid[:, cols]
            sh_pt, sh_err = _interpolate_with_error(sh_box, py, px, interpolation)
            if grazing.size:
                g6, g4, _ = _kernels.interpolate_pair(sh_grid, py[grazing], gpx, False)
                sh_pt[grazing], sh_err[grazing] = g6, np.abs(g6 - g4)
        # hemispherical integral: the obliquity factor is smooth, take it per tile of at most
        # 0.03 in direction cosine (it is linear to 1e-4 there)
        block = int(min(8, max(1, 0.03 // (lam * max(dfx, dfy)))))
        sums = _block_sum(total_box * inside, block)
        tey = _block_sum(np.broadcast_to(bey, inside.shape) * inside, block)
        tex = _block_sum(np.broadcast_to(bex, inside.shape) * inside, block)
        cnt = _block_sum(inside.astype(float), block)
        tiles = np.nonzero((sums > 0) & (cnt > 0))
        tx_ = tex[tiles] / cnt[tiles]
        ty_ = tey[tiles] / cnt[tiles]
        tfac = _obliquity_factor(model, theta_i, tx_, ty_, complex(eps[il]), u_hat, v_hat)
        albedo[il] = float(np.sum(tfac * sums[tiles])) * dfx * dfy / fld.area_w_m2
        wfac = _obliquity_factor(model, theta_i, tx_, ty_, PEC_EPS, u_hat, v_hat) * sums[tiles]
        white[il] = float(np.sum(wfac)) * dfx * dfy / fld.area_w_m2
        facet[il] = float(np.sum(wfac * facet_reflectance(omega_t, tx_, ty_, complex(eps[il])))
                          ) * dfx * dfy / fld.area_w_m2
        if treat.name != "church":  # the treatment's albedo, its parts per tile
            one_b, rest_b = treat.split(total_box, treat.first(sh_box, bgamma))
            one_t = 0.0 if np.isscalar(one_b) else _block_sum(one_b * inside, block)[tiles]
            rest_t = _block_sum(rest_b * inside, block)[tiles]
            gam_t = k * (cos_i + np.sqrt(np.clip(1.0 - tx_ * tx_ - ty_ * ty_, 0.0, None)))
            parts[:, il] = treat.albedo_parts(one_t, rest_t, gam_t, tx_, ty_, complex(eps[il])
                                              ) * dfx * dfy / fld.area_w_m2
            albedo[il] = parts[0, il] + parts[3, il]
            white[il] = parts[1, il] + parts[2, il]
        vals = c2_pt * coh_pt + res_pt
        err = (ERROR_SAFETY * (c2_pt * coh_err + res_err + np.abs(gam_err))
               + np.abs(floor_pt) + eps64 * (np.abs(c2_pt * coh_pt) + np.abs(res_pt)))
        counts["clamped_negative"] += int(np.sum(vals < 0))
        factor = _obliquity_factor(model, theta_i, ex[idx], ey[idx], complex(eps[il]),
                                   u_hat, v_hat) / (lam * lam * fld.area_w_m2)
        vals = np.maximum(vals, 0.0)
        out[il, idx] = factor * vals
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(vals > 0, err / vals, np.inf)
        # a value clamped at zero: the error is at most the estimate itself
        rel_error[il, idx] = rel
        if treat.name != "church":
            if sh_pt is not None:  # "auto": direct sums where S_h's interpolation matters
                fow = first_order_weight(gamma_pt, treat.sigma)
                need_h = np.flatnonzero(ERROR_SAFETY * fow * sh_err
                                        > DIRECT_RESIDUAL_FRACTION * np.maximum(vals, 1e-300))
                take = need_h.size
                while take:
                    sel = need_h[:take]
                    done_h = _lag_sum_at(resp, treat.height_acorr, mu, fx0[idx][sel],
                                         fy0[idx][sel], budget_r)
                    if done_h is not None:
                        sh_pt[sel], sh_err[sel] = done_h, 0.0
                        counts["first_order_direct_points"] = counts.get(
                            "first_order_direct_points", 0) + int(sel.size)
                        break
                    take //= 2
            first = treat.first(sh_pt, gamma_pt)
            val, one, d_s, d_1 = treat.values(vals, first, gamma_pt, ex[idx], ey[idx],
                                              complex(eps[il]))
            scale_pt = lam * lam * fld.area_w_m2
            out[il, idx] = val / scale_pt
            first_part[il, idx] = one / scale_pt
            err_v = d_s * err + (0.0 if first is None else
                                 d_1 * first_order_weight(gamma_pt, treat.sigma) * sh_err)
            with np.errstate(divide="ignore", invalid="ignore"):
                rel_error[il, idx] = np.where(val > 0, err_v / val, np.inf)
    extras = {"rel_error": rel_error, "counts": counts, "white_albedo": white,
              "facet_albedo": facet}
    if treat.name != "church":
        extras.update(first_part=first_part, albedo_parts=parts)
    return out, albedo, extras


# -- brute force ------------------------------------------------------------------------------
#: Terms of the Taylor series of the field in gamma used by the exact albedo (with
#: |gamma - gamma_c| H <= 1/2 the remainder is below 0.5^16 / 16! = 7e-19 of sum |t|).
EXACT_ALBEDO_TERMS = 16

#: Largest FFT work (transforms x points) of the exact albedo; above it the albedo is NaN and
#: the reason is reported (the exact method is meant for small maps).
EXACT_ALBEDO_MAX_WORK = 4e9


def _exact_albedo(resp: FrequencyResponse, *, ratio: float, wavelengths_m: np.ndarray,
                  eps: np.ndarray, kernel: str, model: str, treat: _Treatment | None = None,
                  parts: np.ndarray | None = None,
                  ) -> tuple[np.ndarray, str, np.ndarray, np.ndarray]:
    r"""Directional-hemispherical reflectance with each FFT bin at its own :math:`\gamma`.

    :math:`\int f\cos\theta_o\,d\Omega_o = \sum_b \mathcal O(\hat e_b)\,S_{\gamma_b}(\mathbf G_b)
    \,\delta f_x\delta f_y / A_w` over the bins of the zero-padded grid inside the unit disk,
    with the per-bin obliquity factor and, unlike the fast route, no gamma levels: around
    centres :math:`\gamma_c` spaced :math:`1/H` the field is the Taylor series
    :math:`T_\gamma = \sum_{n<N} \delta^n F_n`, :math:`F_n = \mathcal F\{w(-ih)^n e^{-i\gamma_c h}\}
    /n!`, :math:`\delta = \gamma-\gamma_c`, so that :math:`|T_\gamma|^2 = \sum_p \delta^p B_p`
    with real :math:`B_p = \sum_{n+m=p} F_n\bar F_m` and
    :math:`S_\gamma = \sum_p \delta^p\,\mathcal F\{\mu\,\mathcal F^{-1}B_p\}` exactly to the
    truncation (physics.md 9.2, route 2 with the polynomial of route 3). float64 throughout.

    Returns the albedo per wavelength, the reason if it was not computed (else ""), the
    albedo of the same lobe for a perfect conductor (white furnace) and that lobe weighted
    by Fresnel's reflectance at the facet (NaN if skipped). With a treatment other than
    Church's (``treat``) the albedo and the white albedo are the treatment's, and ``parts``
    (4, n_wavelengths) receives its first-order and other albedos
    (:meth:`_Treatment.albedo_parts`).
    """

    fld = resp.field
    my, mx = resp.fft_shape
    cos_i = math.cos(resp.theta_i_rad)
    omega_t, u_hat, v_hat = _frame(resp.theta_i_rad, resp.phi_i_rad)
    ks = 2 * math.pi / wavelengths_m
    g_lo, g_hi = float(ks.min()) * cos_i, float(ks.max()) * (1 + cos_i)
    n_c = max(1, math.ceil((g_hi - g_lo) * fld.half_range_m))  # spacing at most 1/H
    spacing = (g_hi - g_lo) / n_c
    centres = g_lo + spacing * (0.5 + np.arange(n_c))
    nt = EXACT_ALBEDO_TERMS
    n_ffts = centres.size * (nt + 2 * nt - 1) + centres.size * wavelengths_m.size * (2 * nt - 1)
    if n_ffts * my * mx * math.log2(my * mx) > EXACT_ALBEDO_MAX_WORK:
        if parts is not None:
            parts[:] = np.nan
        return (np.full(wavelengths_m.size, np.nan),
                f"exact albedo skipped: {n_ffts} transforms of {my}x{mx} exceed the limit",
                np.full(wavelengths_m.size, np.nan), np.full(wavelengths_m.size, np.nan))
    cell = fld.pitch_x_m * fld.pitch_y_m
    fy = _fft.fftfreq(my, fld.pitch_y_m)[:, None]
    fx = _fft.fftfreq(mx, fld.pitch_x_m)[None, :]
    rad = resp.lag_radius() if ratio > 0 else None
    albedo = np.zeros(wavelengths_m.size)
    white = np.zeros(wavelengths_m.size)
    facet = np.zeros(wavelengths_m.size)
    other = treat is not None and treat.name != "church"
    sh_full: dict[int, np.ndarray] = {}  # "auto": the first-order spectrum per wavelength
    hpow = [np.ones_like(fld.heights_m)]
    for n in range(1, nt):
        hpow.append(hpow[-1] * (-1j * fld.heights_m) / n)
    for gc in centres:
        base = fld.weights * np.exp(-1j * gc * fld.heights_m)
        fields = [_fft.fft2(base * hp, s=(my, mx)) * cell for hp in hpow]
        acorrs = []
        for p in range(2 * nt - 1):
            bp = np.zeros((my, mx))
            for n in range(max(0, p - nt + 1), min(p, nt - 1) + 1):
                m = p - n
                if n < m:
                    continue
                prod = fields[n] * np.conj(fields[m])
                bp += prod.real if n == m else 2.0 * prod.real
            acorrs.append(_fft.ihfft2(bp))
        del fields
        for il, lam in enumerate(wavelengths_m):
            k = ks[il]
            ex_b = lam * fx - omega_t[0]
            ey_b = lam * fy - omega_t[1]
            r2 = ex_b * ex_b + ey_b * ey_b
            gam = k * (cos_i + np.sqrt(np.clip(1.0 - r2, 0.0, None)))
            mine = (r2 < 1.0) & (np.abs(gam - gc) <= 0.5 * spacing * (1 + 1e-12))
            if not mine.any():
                continue
            # a bin on the boundary of two centres is counted once: by the lower centre
            mine &= ~((gam - gc) > 0.5 * spacing * (1 - 1e-12)) | (gc == centres[-1])
            mu = None if rad is None else _coherence_on_lags(kernel, rad, k * ratio)
            delta = (gam - gc)[mine]
            s_val = np.zeros(delta.size)
            dp = np.ones(delta.size)
            for acorr in acorrs:
                spec = acorr if mu is None else acorr * mu
                s_val += dp * _fft.hfft2(spec, s=(my, mx))[mine]
                dp = dp * delta
            bx = np.broadcast_to(ex_b, r2.shape)[mine]
            by = np.broadcast_to(ey_b, r2.shape)[mine]
            fac = _obliquity_factor(model, resp.theta_i_rad, bx, by, complex(eps[il]),
                                    u_hat, v_hat)
            albedo[il] += float(np.sum(fac * np.maximum(s_val, 0.0)))
            wfac = _obliquity_factor(model, resp.theta_i_rad, bx, by, PEC_EPS, u_hat,
                                     v_hat) * np.maximum(s_val, 0.0)
            white[il] += float(np.sum(wfac))
            facet[il] += float(np.sum(wfac * facet_reflectance(omega_t, bx, by,
                                                               complex(eps[il]))))
            if other:
                first = None
                if treat.height_acorr is not None:
                    if il not in sh_full:
                        ha = treat.height_acorr
                        sh_full[il] = _fft.hfft2(ha if mu is None else ha * mu, s=(my, mx))
                    first = treat.first(sh_full[il][mine], gam[mine])
                one, rest = treat.split(s_val, first)
                parts[:, il] += treat.albedo_parts(one, rest, gam[mine], bx, by, complex(eps[il]))
    dfx, dfy = 1.0 / (mx * fld.pitch_x_m), 1.0 / (my * fld.pitch_y_m)
    norm = dfx * dfy / fld.area_w_m2
    if other:
        parts *= norm
        return parts[0] + parts[3], "", parts[1] + parts[2], facet * norm
    return albedo * norm, "", white * norm, facet * norm


def _evaluate_exact(
    resp: FrequencyResponse,
    *,
    ratio: float,
    wavelengths_m: np.ndarray,
    ex: np.ndarray,
    ey: np.ndarray,
    eps: np.ndarray,
    kernel: str,
    model: str,
    progress: Any = None,
    interpolation: str = "cubic",
    refine: int = 1,
    polarization: str = "church",
) -> tuple[np.ndarray, np.ndarray]:

    from .source import coherence_function

    del interpolation, refine  # exact: no grid, no interpolation
    fld = resp.field
    my, mx = resp.fft_shape
    n_work = wavelengths_m.size * ex.size * my * mx
    if n_work > 2e9:
        raise ScatterkitValueError(
            f"the exact method would take {n_work:.2g} operations; use it on small maps "
            "and few directions (it is the reference for the fast 'levels' method)"
        )
    theta_i = resp.theta_i_rad
    cos_i = math.cos(theta_i)
    omega_t, u_hat, v_hat = _frame(theta_i, resp.phi_i_rad)
    # lags: rows in FFT order, non-negative columns (the other half is the conjugate mirror)
    dy = _fft.fftfreq(my, 1.0 / (my * fld.pitch_y_m))
    dx = np.arange(mx // 2 + 1) * fld.pitch_x_m
    cphi, sphi = math.cos(resp.phi_i_rad), math.sin(resp.phi_i_rad)
    rad = np.sqrt((cos_i * (dx[None, :] * cphi + dy[:, None] * sphi)) ** 2
                  + (-dx[None, :] * sphi + dy[:, None] * cphi) ** 2)
    # columns 1 .. mx/2 - 1 stand for themselves and their mirror images
    col_weight = np.full(dx.size, 2.0)
    col_weight[0] = 1.0
    if mx % 2 == 0:
        col_weight[-1] = 1.0
    out = np.full((wavelengths_m.size, ex.size), np.nan)
    rel_error = np.full((wavelengths_m.size, ex.size), np.nan)
    r2 = ex * ex + ey * ey
    cell = fld.pitch_x_m * fld.pitch_y_m
    treat = _Treatment(resp, polarization, model, u_hat, v_hat)  # issue 15
    first_part = (None if polarization == "church"
                  else np.full((wavelengths_m.size, ex.size), np.nan))
    for il, lam in enumerate(wavelengths_m):
        k = 2 * math.pi / lam
        mu = np.ones_like(rad) if ratio == 0 else coherence_function(k * ratio * rad,
                                                                      method=kernel)
        for ip in range(ex.size):
            if r2[ip] >= 1.0:
                continue
            fx0 = (ex[ip] + omega_t[0]) / lam
            fy0 = (ey[ip] + omega_t[1]) / lam
            if abs(fx0) > 0.5 / fld.pitch_x_m or abs(fy0) > 0.5 / fld.pitch_y_m:
                continue
            ez = math.sqrt(1.0 - r2[ip])
            gamma = k * (cos_i + ez)
            # float64 throughout: T at this direction's own gamma, its autocorrelation, and the
            # direct (separable) Fourier sum of A mu at this direction's own G0
            t = fld.weights * np.exp(-1j * gamma * fld.heights_m)
            spec = _fft.fft2(t, s=(my, mx))
            power = spec.real * spec.real + spec.imag * spec.imag
            acorr = _fft.ihfft2(power) * (cell * cell)
            phase_y = np.exp(-2j * math.pi * fy0 * dy)
            phase_x = np.exp(-2j * math.pi * fx0 * dx) * col_weight
            s_val = float(np.real(phase_y @ (acorr * mu) @ phase_x))
            fac = _obliquity_factor(model, theta_i, ex[ip:ip + 1], ey[ip:ip + 1],
                                    complex(eps[il]), u_hat, v_hat)[0]
            out[il, ip] = fac * max(s_val, 0.0) / (lam * lam * fld.area_w_m2)
            if treat.name != "church":
                first = None
                if treat.height_acorr is not None:
                    sh = float(np.real(phase_y @ (treat.height_acorr * mu) @ phase_x))
                    first = treat.first(np.array([sh]), np.array([gamma]))
                val, one, _, _ = treat.values(np.array([max(s_val, 0.0)]), first,
                                              np.array([gamma]), ex[ip:ip + 1], ey[ip:ip + 1],
                                              complex(eps[il]))
                out[il, ip] = val[0] / (lam * lam * fld.area_w_m2)
                first_part[il, ip] = one[0] / (lam * lam * fld.area_w_m2)
            # round-off of the three float64 transforms: eps sqrt(log2 n) times the rms of
            # the power spectrum (Parseval), a few times over
            noise = 4.0 * np.finfo(float).eps * math.sqrt(math.log2(my * mx)) * float(
                np.linalg.norm(power)) / math.sqrt(power.size) * cell * cell * my * mx
            rel_error[il, ip] = noise / s_val if s_val > 0 else np.inf
        if progress is not None:
            progress()
    parts = np.zeros((4, wavelengths_m.size))
    albedo, reason, white, facet = _exact_albedo(resp, ratio=ratio, wavelengths_m=wavelengths_m,
                                                 eps=eps, kernel=kernel, model=model,
                                                 treat=treat, parts=parts)
    extras = {"rel_error": rel_error, "counts": {"albedo_skipped": reason},
              "white_albedo": white, "facet_albedo": facet}
    if treat.name != "church":
        extras.update(first_part=first_part, albedo_parts=parts)
    return out, albedo, extras


#: Evaluation methods of the lobe (see the module docstring).
BRDF_METHODS = {"levels": _evaluate_levels, "exact": _evaluate_exact}


def evaluate(
    response: FrequencyResponse,
    *,
    source_ratio: float,
    wavelengths_m: Any,
    directions: tuple[np.ndarray, np.ndarray],
    eps: Any,
    kernel: str = "ball",
    model: str = "rr",
    method: str = "levels",
    interpolation: str = "cubic",
    refine: int | None = None,
    progress: Any = None,
    normalise_energy: bool = False,
    curvature: str = "auto",
    source_distance_m: float | None = None,
    polarization: str = "church",
) -> Lobe:
    """Evaluate the BRDF of a prepared patch for one source at a list of directions.

    Parameters
    ----------
    response : FrequencyResponse
        Source-independent part (surface, incidence, window, levels).
    source_ratio : float
        :math:`\\rho/s`, the source radius over its distance (0 = a point source, coherent).
    wavelengths_m : (n_wavelengths,) array_like
        Vacuum wavelengths, metres, inside ``response.wavelength_range_m``.
    directions : (ex, ey)
        Direction cosines of the outgoing directions in the map frame, each (n_directions,).
    eps : (n_wavelengths,) array_like of complex
        Relative permittivity of the material at each wavelength.
    kernel : {"ball", "disk"}
        Source model.
    model : {"rr", "paper"}
        Normalised (default) or paper-literal obliquity (module docstring).
    method : {"levels", "exact"}
        Evaluation route (:data:`BRDF_METHODS`).
    interpolation : {"cubic", "linear"}
        Interpolation of the smoothed lobe from the FFT grid to the directions.
    refine : {1, 2}, optional
        Evaluate the smoothed lobe on a twice finer grid (4x the FFT work). Default: 2 when the
        source kernel spans fewer than :data:`REFINE_BELOW_BINS` bins of a twice-padded grid
        at the longest wavelength (see :func:`_evaluate_levels`).
    normalise_energy : bool
        Where the same lobe's albedo for a perfect conductor exceeds 1, give the lobe the
        energy of the tangent-plane model (:func:`scatterkit.regime.energy_normalisation`).
        Default False
        here (the discretised Eq. 44 itself); :func:`brdf` does it by default. The white
        albedo is in ``diagnostics["white_albedo"]`` either way. With the treatments other
        than ``"church"`` it is the energy compensation of
        :func:`scatterkit.treatment.energy_compensation` instead (the flatland engine's rule,
        applied to the non-first-order part; ``diagnostics["energy_compensation"]``).
    polarization : {"church", "auto", "kirchhoff"}
        Polarisation and obliquity treatment (:mod:`scatterkit.treatment`): Church's
        :math:`C\\bar Q` (default here: Eq. 44 as the paper writes it), the tangent-plane factor
        with the patch's Smith shadowing-masking, or their bridge by the Rayleigh parameter
        (the default of :func:`brdf`).
    curvature : {"auto", "on", "off"}
        Wavefront curvature of the source at ``source_distance_m`` (:mod:`scatterkit.curvature`,
        registry ``CURVATURE_MODES``): ``"auto"`` applies it where its phase at the patch edge
        exceeds ``AUTO_PHASE_RAD`` (0.1 rad) at the shortest wavelength; without a distance
        "auto" leaves it off. Both methods carry it. The
        decision is in ``diagnostics`` (``curvature_applied``, ``curvature_phase_edge_rad``,
        ``curvature_reason``).
    source_distance_m : float, optional
        Distance of the source centre, m (only the curvature uses it; the far-field lobe
        depends on ``source_ratio`` alone).

    Returns
    -------
    Lobe
    """
    if model not in MODELS:
        raise ScatterkitValueError(f"unknown model {model!r}; expected one of {MODELS}")
    if method not in BRDF_METHODS:
        raise ScatterkitValueError(f"unknown method {method!r}; expected {tuple(BRDF_METHODS)}")
    check_treatment(polarization)
    ratio = float(source_ratio)
    if not (0.0 <= ratio < 1.0):
        raise ScatterkitValueError(
            f"source radius / distance must lie in [0, 1): the source must not enclose the "
            f"surface (got {ratio})"
        )
    wl = np.atleast_1d(np.asarray(wavelengths_m, dtype=float))
    lo, hi = response.wavelength_range_m
    if wl.min() < lo * (1 - 1e-9) or wl.max() > hi * (1 + 1e-9):
        raise ScatterkitValueError(
            f"wavelengths {wl.min():.4g}..{wl.max():.4g} m lie outside the range "
            f"{lo:.4g}..{hi:.4g} m the frequency response was computed for"
        )
    ex = np.asarray(directions[0], dtype=float).ravel()
    ey = np.asarray(directions[1], dtype=float).ravel()
    eps_arr = np.broadcast_to(np.asarray(eps, dtype=complex), wl.shape)
    if refine is None:
        refine = _auto_refine(response, ratio, float(wl.max()), kernel)
    if refine not in (1, 2):
        raise ScatterkitValueError(f"refine must be 1 or 2, got {refine!r}")
    t0 = time.perf_counter()
    # -- issue 15: the wavefront curvature of a near source (scatterkit.curvature) ---------------
    from .curvature import curvature_decision, evaluate_curved

    fld0 = response.field
    bend = curvature_decision(
        curvature, size_m=(fld0.heights_m.shape[1] * fld0.pitch_x_m,
                           fld0.heights_m.shape[0] * fld0.pitch_y_m),
        theta_i_rad=response.theta_i_rad, phi_i_rad=response.phi_i_rad,
        wavelength_min_m=float(wl.min()), distance_m=source_distance_m, source_ratio=ratio)
    if bend.applied:
        values, albedo, extras = evaluate_curved(
            BRDF_METHODS[method], response, distance_m=float(bend.distance_m),
            wavelengths_m=wl, eps=eps_arr, ratio=ratio, ex=ex, ey=ey, kernel=kernel,
            model=model, progress=progress, interpolation=interpolation, refine=refine,
            polarization=polarization)
    else:
        values, albedo, extras = BRDF_METHODS[method](
            response, ratio=ratio, wavelengths_m=wl, ex=ex, ey=ey, eps=eps_arr, kernel=kernel,
            model=model, progress=progress, interpolation=interpolation, refine=refine,
            polarization=polarization,
        )
    # -- end of issue 15
    from .polarization import fresnel_reflectance

    gamma_s = 4 * math.pi / wl * math.cos(response.theta_i_rad)
    coh = response.coherent_mean(gamma_s)
    spec = fresnel_reflectance(response.theta_i_rad, eps_arr) * np.abs(coh) ** 2
    counts = dict(extras["counts"])
    white = np.asarray(extras.get("white_albedo", np.full(wl.size, np.nan)), dtype=float)
    facet = np.asarray(extras.get("facet_albedo", np.full(wl.size, np.nan)), dtype=float)
    if polarization == "church":
        scale = (energy_normalisation(albedo, white, facet) if normalise_energy
                 else np.ones(wl.size))
        values = values / scale[:, None]
        albedo = albedo / scale
        spec = spec / scale  # the coherent part of the lobe is scaled with it
    else:  # issue 15: the flatland engine's compensation of the non-first-order part
        raw = values
        values, albedo, spec, comp = _compensate(extras, values, albedo, spec,
                                                 normalise_energy)
        scale = comp.pop("energy_normalisation")
        counts.update(comp)
        counts["kirchhoff_share"] = _kirchhoff_share(
            response, polarization, model, raw, extras, comp["energy_compensation"], wl, ex,
            ey, eps_arr)
    counts.update(white_albedo=white, facet_albedo=facet, energy_normalisation=scale,
                  energy_normalised_wavelengths=int(np.sum(scale > 1.0)),
                  polarization_treatment=polarization)
    counts.update(curvature_applied=bool(bend.applied),
                  curvature_phase_edge_rad=float(bend.phase_edge_rad),
                  curvature_reason=bend.reason, curvature_decision=bend)
    rel = extras["rel_error"]
    spec = np.asarray(spec, dtype=float)
    clipped = np.asarray(counts.get("energy_compensation_clipped", False), dtype=bool)
    if polarization == "auto" and normalise_energy and clipped.any():
        # issue 15: where the compensation reaches its bound, the bridge's split has failed
        # (Church's first-order factor alone carries about all the energy a conductor has, or
        # more: rough metals near grazing incidence, where its p factor grows like
        # 1/cos theta_i); those wavelengths take the tangent-plane treatment instead, whose
        # energy is right there (docs/regime-map.md 2b), counted and warned
        sel = np.flatnonzero(np.broadcast_to(clipped, wl.shape))
        alt = evaluate(response, source_ratio=ratio, wavelengths_m=wl[sel],
                       directions=(ex, ey), eps=eps_arr[sel], kernel=kernel, model=model,
                       method=method, interpolation=interpolation, refine=refine,
                       normalise_energy=True, curvature=curvature,
                       source_distance_m=source_distance_m, polarization="kirchhoff")
        values, albedo = values.copy(), np.asarray(albedo, dtype=float).copy()
        values[sel], albedo[sel], spec[sel] = alt.brdf, alt.albedo, alt.albedo_specular
        if rel is not None and alt.rel_error is not None:
            rel = rel.copy()
            rel[sel] = alt.rel_error
        for key, val in alt.diagnostics.items():
            mine = counts.get(key)
            if (key != "energy_compensation_clipped" and isinstance(mine, np.ndarray)
                    and isinstance(val, np.ndarray) and mine.ndim >= 1
                    and mine.shape[0] == wl.size and val.shape[0] == sel.size):
                mine = mine.astype(np.result_type(mine, val), copy=True)
                mine[sel] = val
                counts[key] = mine
        counts["treatment_fallback"] = np.isin(np.arange(wl.size), sel)
        counts["treatment_fallback_wavelengths"] = int(sel.size)
    return Lobe(brdf=values, albedo=albedo, albedo_specular=spec,
                valid=np.isfinite(values), seconds=time.perf_counter() - t0,
                rel_error=rel, diagnostics=counts)


def _kirchhoff_share(resp: FrequencyResponse, polarization: str, model: str, raw: np.ndarray,
                     extras: dict, factor: np.ndarray, wl: np.ndarray, ex: np.ndarray,
                     ey: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Fraction of each value carried by the tangent-plane term, (n_wavelengths, n_directions).

    With ``"auto"`` a value is :math:`F_C\\min(I_1,S)+\\nu[(1-w_K)F_C+w_KF_KG]\\max(S-I_1,0)`
    (``raw`` holds it with :math:`\\nu=1`, ``extras["first_part"]`` its first term); the share
    is :math:`\\nu w_KF_KG\\max(S-I_1,0)` over the value, the weight the polarimetric output
    (:mod:`scatterkit.mueller`) gives the Kirchhoff Mueller factor. 1 for ``"kirchhoff"``.
    A whole-lobe normalisation scales both and leaves it unchanged.
    """
    if polarization == "kirchhoff":
        return np.ones_like(raw)
    _, u_hat, v_hat = _frame(resp.theta_i_rad, resp.phi_i_rad)
    treat = _Treatment(resp, polarization, model, u_hat, v_hat)
    cos_o = np.sqrt(np.clip(1.0 - ex * ex - ey * ey, 0.0, None))
    first = np.nan_to_num(np.asarray(extras["first_part"], dtype=float), nan=0.0)
    share = np.zeros_like(raw)
    for il in range(wl.size):
        church, kirch = treat.factors(ex, ey, complex(eps[il]))
        gamma = 2.0 * math.pi / wl[il] * (math.cos(resp.theta_i_rad) + cos_o)
        wk = treat.weight(gamma)
        mix = (1.0 - wk) * church + wk * kirch
        rest = factor[il] * np.clip(raw[il] - first[il], 0.0, None)
        value = first[il] + rest
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(mix > 0, wk * kirch / mix, 0.0)
            share[il] = np.where(value > 0, rest * frac / value, 0.0)
    return np.clip(np.nan_to_num(share, nan=0.0), 0.0, 1.0)


def _compensate(extras: dict, values: np.ndarray, albedo: np.ndarray, spec: np.ndarray,
                enabled: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Energy compensation of a non-Church lobe (:func:`scatterkit.treatment.
    energy_compensation`): the first-order part as it is, the rest times the factor.

    Where the factor's clip range leaves the perfect conductor's lobe above 1 (its first-order
    part alone, Church's factor, carries nearly all the energy or more: rough surfaces near
    grazing incidence, where that factor for p light grows like 1/cos(theta_i)), the whole lobe
    is divided by what remains (``energy_normalisation``, counted and warned as the white
    furnace of Church's treatment is).
    """
    from .treatment import COMPENSATION_RANGE, energy_compensation

    parts = extras["albedo_parts"]
    comp = energy_compensation(parts[1], parts[2], parts[3])
    factor = comp["factor"] if enabled else np.ones(albedo.size)
    first = np.nan_to_num(extras["first_part"], nan=0.0)
    values = first + factor[:, None] * (values - first)
    albedo = parts[0] + factor * (albedo - parts[0])
    white_after = parts[1] + np.where(np.isfinite(comp["nu"]), factor, 1.0) * parts[2]
    # (1e-9: the rounding of a compensated conductor, exactly 1 otherwise)
    scale = np.where(enabled & np.isfinite(white_after) & (white_after > 1.0 + 1e-9),
                     white_after, 1.0)
    nu = comp["nu"]
    clipped = enabled & np.isfinite(nu) & ((nu <= COMPENSATION_RANGE[0])
                                           | (nu >= COMPENSATION_RANGE[1]))
    # albedo_specular stays the coherent reflectance R |c|^2 (source-independent, as the tables
    # store it), divided only where the whole lobe is
    return values / scale[:, None], albedo / scale, spec / scale, {
        "energy_compensation": factor, "energy_compensation_nu": nu,
        "energy_compensation_clipped": clipped, "energy_normalisation": scale,
        "mean_reflectance": comp["mean_reflectance"], "first_order_albedo": parts[0]}


def level_pairs(resp: FrequencyResponse, wavelengths_m: Any) -> np.ndarray:
    """Number of gamma levels (hence Hermitian FFTs) each wavelength needs in the fast route.

    A wavelength's directions span :math:`\\gamma \\in [k\\cos\theta_i, k(1+\\cos\theta_i)]`; each
    needs the cubic stencil around it.
    """
    wl = np.atleast_1d(np.asarray(wavelengths_m, dtype=float))
    k = 2 * np.pi / wl
    ci = math.cos(resp.theta_i_rad)
    g0, dg = float(resp.gamma_levels_per_m[0]), resp.gamma_step_per_m
    lo = np.maximum(np.floor((k * ci - g0) / dg), 1) - 1
    # the cubic stencil j1 - 1 .. j1 + 2 and one level more for the error estimate
    hi = np.minimum(np.floor((k * (ci + 1) - g0) / dg), resp.n_levels - 4) + 3
    return (hi - lo + 1).astype(int)


#: Factor on the embedded estimates (interpolant differences, fourth differences) in
#: ``brdf_rel_error``: each estimates the error of the lower-order rule, and the value uses the
#: higher-order one; measured against the exact evaluation, a factor 2 brings the coverage of
#: the contract cases from 80-93 % to above 95 % (docs/brdf-accuracy.md).
ERROR_SAFETY = 2.0

#: Directions with |e_perp|^2 above this (theta_o > 63 deg) combine the gamma levels at the
#: direction itself rather than on the grid (see _evaluate_levels).
GRAZING_R2 = 0.8

#: The finer smoothing grid is used when the source kernel's radius spans fewer than this many
#: bins of the stored (twice-padded) grid at the longest wavelength: its sharp edge is then
#: under-sampled for the cubic interpolation (relative L1 error 2.9 % at 3.8 bins, 0.14 % at
#: 5.6 bins, 0.05 % at 11 bins; 0.2 % or less with the finer grid; bench_brdf_accuracy.py).
REFINE_BELOW_BINS = 6.0


def _auto_refine(resp: FrequencyResponse, ratio: float, wavelength_max_m: float,
                 kernel: str) -> int:
    del kernel  # both kernels have a sharp edge
    rows, cols = resp.field.heights_m.shape
    pad = min(resp.fft_shape[0] / rows, resp.fft_shape[1] / cols)
    if pad >= 3.5:
        return 1  # the stored grid is already oversampled
    span = min(resp.fft_shape[1] * resp.field.pitch_x_m, resp.fft_shape[0] * resp.field.pitch_y_m)
    # the source image is foreshortened by cos(theta_i) along the plane of incidence
    kernel_bins = ratio * math.cos(resp.theta_i_rad) * span / wavelength_max_m
    return 2 if kernel_bins < REFINE_BELOW_BINS else 1


def check_patch_vs_coherence(hm_size_m: tuple[float, float], coherence_radius_m: float) -> None:
    """Warn when the patch is smaller than about 5 coherence radii (a speckle pattern)."""
    size = min(hm_size_m)
    if coherence_radius_m > 0 and size < 5 * coherence_radius_m:
        warnings.warn(
            f"the patch ({size * 1e6:.3g} um) is smaller than 5 coherence radii "
            f"({coherence_radius_m * 1e6:.3g} um each): the result is the speckle pattern of "
            "this patch, not a representative BRDF; use a larger patch or average several",
            SamplingWarning,
            stacklevel=3,
        )


# -- the one-call API: scatterkit.brdf -------------------------------------------------------
def _progress_bar(total: int, enabled: bool):
    if not enabled or total < 8:
        return None, lambda: None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(TextColumn("BRDF"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                   TimeRemainingColumn(), transient=True)
    task = bar.add_task("lobe", total=total)
    bar.start()
    return (lambda: bar.advance(task)), bar.stop


def brdf(
    surface: Any,
    source: Any,
    *,
    material: Any = "aluminium",
    wavelengths: Any = None,
    resolution: int = 256,
    directions: tuple[np.ndarray, np.ndarray] | None = None,
    model: str = "rr",
    window: str = "hann",
    rtol: float = 0.01,
    method: str = "levels",
    refine: int | None = None,
    response: FrequencyResponse | None = None,
    progress: bool = False,
    normalise_energy: bool = True,
    polarimetric: bool = False,
    stokes: Any = None,
    curvature: str = "auto",
    polarization: str = DEFAULT_POLARIZATION,
) -> Any:
    """BRDF of a surface patch under a natural source, as an xarray Dataset (Eqs. 42-44).

    Parameters
    ----------
    surface : HeightMap or path
        The measured patch (a path is read with :func:`scatterkit.data_formats.read`).
    source : NaturalSource
        Radius and distance (metres), incidence ``theta_i_rad`` and ``phi_i_rad`` (azimuth of
        the direction toward the source from the map's +x axis: with ``phi_i_rad = 0`` the
        source is on the +x side and the mirror direction is ``u = -sin(theta_i)``, ``v = 0``),
        spectrum (default D65) and kernel (``"ball"`` default, ``"disk"``).
    material : Material, str, complex or float
        Anything :meth:`scatterkit.materials.Material.resolve` accepts (name, index, CSV).
    wavelengths : SpectralSampling, str, float or array, optional
        Spectral sampling: default 32 bins over 380-730 nm; ``"400nm:700nm:16"``; one
        wavelength in metres; or an array of wavelengths in metres.
    resolution : int
        Samples per axis of the direction-cosine grid over [-1, 1]^2 (ignored when
        ``directions`` is given).
    directions : (u, v), optional
        Explicit outgoing directions (direction cosines, e.g. a goniometer's), each (n,).
    model : {"rr", "paper"}
        Normalised form (default) or the paper-literal obliquity, for comparison.
    window : {"hann", "blackman-harris", "tukey", "rectangular"}
        Window of the reflected field (the illuminated footprint).
    rtol : float
        Target relative error of the fast route against the exact evaluation at the 95th
        percentile of directions (sets the spacing of the gamma levels); the error actually
        reached at each direction is ``brdf_rel_error``.
    method : {"levels", "exact", "geometric"}
        Fast route (default) or brute force (small maps only) of the wave optics, or the
        geometric-optics (facet) route of :mod:`scatterkit.geometric`; a wave method falls back
        to the geometric route when the map cannot sample the reflected field (the ``route``
        and ``route_reason`` attributes say which route ran and why).
    refine : {1, 2}, optional
        Smoothing grid of the fast route (see :func:`evaluate`); default automatic. 2 costs
        four times the FFTs and reduces the interpolation error in steep parts of the lobe
        (the edge of the source image) by about five.
    response : FrequencyResponse, optional
        A precomputed source-independent part for this surface and incidence (reuse it across
        sources; see :class:`scatterkit.response.FrequencyResponse`).
    progress : bool
        Show a progress bar on long runs.
    normalise_energy : bool
        White-furnace normalisation (default True): where the albedo the same lobe has for a
        perfect conductor exceeds 1 (Church's factor beyond its validity), the lobe keeps its
        shape and takes the energy of the tangent-plane model, Fresnel's reflectance at the
        facet averaged over the conductor's normalised lobe (:func:`scatterkit.regime.
        energy_normalisation`; variables ``white_albedo``, ``energy_normalisation``). With
        the treatments other than ``"church"``: the energy compensation of the flatland
        engine (:func:`scatterkit.treatment.energy_compensation`; variable
        ``energy_compensation``).
    polarization : {"auto", "church", "kirchhoff"}
        Polarisation and obliquity treatment (:mod:`scatterkit.treatment`, default
        :data:`DEFAULT_POLARIZATION`): ``"church"`` is the paper's first-order factor
        :math:`C\\bar Q`, ``"kirchhoff"`` the tangent-plane factor (Fresnel at the half-vector
        facet) with the patch's own Smith shadowing-masking, ``"auto"`` their bridge by the
        Rayleigh parameter (Church's factor on the first-order part of the spectrum). Attribute
        ``polarization_treatment``; measured in docs/regime-map.md.
    polarimetric : bool
        Also the 4x4 Mueller-matrix BRDF ``mueller`` (``wavelength``, ``v``, ``u``, ``row``,
        ``col``) in 1/sr, SCATMECH's Stokes convention in the s/p frames of
        :mod:`scatterkit.polarization`; ``mueller[..., 0, 0]`` is ``brdf`` (default False;
        :func:`scatterkit.mueller.add_polarimetric`, docs/polarimetric.md).
    stokes : (4,) sequence of float, optional
        An incident Stokes vector (S0, S1, S2, S3): adds ``brdf_stokes`` (``wavelength``,
        ``v``, ``u``, ``stokes``) in 1/sr, the scattered Stokes BRDF per unit incident
        irradiance (the vector is normalised to S0 = 1).
    curvature : {"auto", "on", "off"}
        Wavefront curvature of the source at its distance (:mod:`scatterkit.curvature`):
        ``"auto"`` (default) applies the phase k|Omega' x r|^2/2s where it exceeds
        ``AUTO_PHASE_RAD`` (0.1 rad) at the middle of the patch edges; attributes
        ``curvature_applied``, ``curvature_phase_edge_rad``, ``curvature_reason`` and a
        summary line say what was done.

    Returns
    -------
    xarray.Dataset
        ``brdf`` (``wavelength``, ``v``, ``u``) in 1/sr for natural incident light and
        polarisation-blind detection, NaN where the direction is not propagating or not
        resolvable; ``brdf_rel_error`` (same dimensions, dimensionless): the route's estimate
        of :math:`|f - f_{exact}|/f` at each direction and wavelength, where :math:`f_{exact}`
        is ``method="exact"`` on the same discretised Eq. 44 (it does not include the modelling
        error of Eq. 44 itself; inf where the value is 0; measured coverage and over-estimate
        in docs/brdf-accuracy.md), with its median, 95th percentile and maximum in the
        attributes ``error_rel_*`` and the counts of the route's fallbacks and clamps
        (``clamped_negative_count``, ``coherent_*``, ``residual_*``);
        ``XYZ`` and ``sRGB`` (``v``, ``u``, ``channel``) under the source spectrum;
        ``brdf_luminance`` (``v``, ``u``) in 1/sr; ``albedo`` and ``albedo_specular``
        (``wavelength``); ``n`` and ``kappa`` of the material; attributes with the geometry,
        source, sampling and provenance. With explicit ``directions`` the angular dimensions
        are replaced by ``direction``.
    """
    # -- polarimetric output (issue 15, scatterkit.mueller): the scalar lobe, then its Mueller
    # form (every other parameter passed on as it came) ---------------------------------------
    if polarimetric or stokes is not None:
        scalar_kw = {k: v for k, v in locals().items()  # the parameters, nothing else yet
                     if k not in ("surface", "source", "polarimetric", "stokes")}
        from .mueller import add_polarimetric, check_stokes

        if stokes is not None:
            check_stokes(stokes)  # refused before the run
        return add_polarimetric(brdf(surface, source, **scalar_kw), polarimetric=polarimetric,
                                stokes=stokes)
    # -- end of polarimetric output -------------------------------------------------------------
    # -- route hook (issue 19, scatterkit.geometric): method="geometric", and the geometric
    # route when the wave route cannot run (SteepSurfaceError); None continues below ---------
    from .geometric import route

    check_treatment(polarization)
    routed = route(brdf, surface, source, method=method, response=response, material=material,
                   wavelengths=wavelengths, resolution=resolution, directions=directions,
                   model=model, window=window, rtol=rtol, refine=refine, progress=progress,
                   normalise_energy=normalise_energy, curvature=curvature,
                   polarization=polarization)
    if routed is not None:
        return routed
    # -- end of the route hook ------------------------------------------------------------------
    import xarray as xr

    from . import __version__
    from .materials import Material
    from .measurement import brdf_luminance, brdf_to_xyz, xyz_to_srgb
    from .spectra import SpectralSampling, resolve_spectrum

    t_start = time.perf_counter()
    if not isinstance(surface, HeightMap):
        from scatterkit.data_formats import read

        surface = read(surface)
    sampling = SpectralSampling.coerce(wavelengths)
    wl = np.asarray(sampling.wavelengths_m, dtype=float)
    mat = Material.resolve(material)
    index = np.asarray(mat.index(wl), dtype=complex)
    eps = index**2
    ratio = float(source.radius_m) / float(source.distance_m)
    theta_i, phi_i = float(source.theta_i_rad), float(source.phi_i_rad)
    d_c = float(source.coherence_radius(550e-9))
    check_patch_vs_coherence(surface.size_m, d_c)
    if response is None:
        response = FrequencyResponse.compute(
            surface, theta_i_rad=theta_i, phi_i_rad=phi_i,
            wavelength_range_m=(float(wl.min()), float(wl.max())), window=window, rtol=rtol,
            precompute=False,
        )
    elif (abs(response.theta_i_rad - theta_i) > 1e-12 or abs(response.phi_i_rad - phi_i) > 1e-12):
        raise ScatterkitValueError(
            "the precomputed response was made for another incidence; compute one for "
            f"theta_i = {math.degrees(theta_i):.4g} deg, phi_i = {math.degrees(phi_i):.4g} deg"
        )
    if directions is None:
        u, v = direction_grid(resolution)
        uu, vv = np.meshgrid(u, v)
        ex, ey = uu.ravel(), vv.ravel()
    else:
        ex = np.asarray(directions[0], dtype=float).ravel()
        ey = np.asarray(directions[1], dtype=float).ravel()
        u = v = np.empty(0)  # no grid axes
        if ex.shape != ey.shape:
            raise ScatterkitValueError("directions must be two arrays (u, v) of equal length")
    if refine is None and method == "levels":
        refine = _auto_refine(response, ratio, float(wl.max()), source.kernel)
    total = int(level_pairs(response, wl).sum()) if method == "levels" else wl.size
    tick, stop = _progress_bar(total, progress)
    try:
        lobe = evaluate(response, source_ratio=ratio, wavelengths_m=wl, directions=(ex, ey),
                        eps=eps, kernel=source.kernel, model=model, method=method,
                        refine=refine, progress=tick, normalise_energy=normalise_energy,
                        curvature=curvature, source_distance_m=float(source.distance_m),
                        polarization=polarization)
    finally:
        stop()
    resolvable = _resolvable_fraction(lobe.valid, ex, ey)
    _sampling_warnings(surface, resolvable, wl, theta_i, window)
    regime = lobe_regime_checked(surface, theta_i, wl, lobe, height_rms_m=response.field.sigma_m,
                                 source=source, treatment=polarization,
                                 curvature_applied=lobe.diagnostics.get("curvature_applied"))
    spectrum = resolve_spectrum(source.spectrum if source.spectrum is not None else "D65")
    values = lobe.brdf.T  # (n_dir, n_wl) for the colour functions
    xyz = brdf_to_xyz(values, sampling, spectrum)
    lum = brdf_luminance(values, sampling, spectrum)
    peak_y = np.nanmax(xyz[..., 1]) if np.isfinite(xyz[..., 1]).any() else 1.0
    srgb = xyz_to_srgb(xyz / (peak_y if peak_y > 0 else 1.0), encode=True, clip=True)
    fld = response.field
    attrs = {
        "theta_i_rad": theta_i,
        "phi_i_rad": phi_i,
        "source_radius_m": float(source.radius_m),
        "source_distance_m": float(source.distance_m),
        "source_kernel": source.kernel,
        "source_solid_angle_sr": float(source.solid_angle_sr),
        "coherence_radius_550nm_m": d_c,
        "material": mat.name,
        "model": model,
        "polarization_treatment": polarization,
        "method": method,
        "window": window,
        "rtol": rtol,
        "refine": int(refine or 1),
        "pixel_pitch_x_m": surface.pitch_x_m,
        "pixel_pitch_y_m": surface.pitch_y_m,
        "patch_size_x_m": surface.size_m[0],
        "patch_size_y_m": surface.size_m[1],
        "illuminated_area_m2": fld.area_w_m2,
        "height_rms_m": fld.sigma_m,
        "phase_upsampling": fld.upsampling,
        "gamma_levels": response.n_levels,
        "fft_shape": list(response.fft_shape),
        "error_estimate": "brdf_rel_error: estimated |brdf - exact| / brdf per direction "
                          "(see docs/brdf-accuracy.md)",
        "error_rel_median": _finite_stat(lobe.rel_error, np.median),
        "error_rel_p95": _finite_stat(lobe.rel_error, lambda a: np.percentile(a, 95)),
        "error_rel_max": _finite_stat(lobe.rel_error, np.max),
        "error_infinite_count": int(np.sum(np.isinf(lobe.rel_error)))
        if lobe.rel_error is not None else 0,
        "clamped_negative_count": int(lobe.diagnostics.get("clamped_negative", 0)),
        "coherent_pointwise_wavelengths": int(
            lobe.diagnostics.get("coherent_pointwise_wavelengths", 0)),
        "coherent_direct_points": int(lobe.diagnostics.get("coherent_direct_points", 0)),
        "coherent_grid_points": int(lobe.diagnostics.get("coherent_grid_points", 0)),
        "residual_direct_points": int(lobe.diagnostics.get("residual_direct_points", 0)),
        "residual_interpolated_points": int(
            lobe.diagnostics.get("residual_interpolated_points", 0)),
        "coherent_grid_reason": str(lobe.diagnostics.get("coherent_grid_reason", "")),
        **energy_attrs(lobe.diagnostics, lobe.albedo),
        **regime,
        **lobe.diagnostics["curvature_decision"].attrs(),
        "surface_file": str(surface.source or ""),
        "surface_sha256": source_sha256(surface),
        "spectrum": str(getattr(spectrum, "name", "")),
        "scatterkit_version": __version__,
        "runtime_s": 0.0,
        "Conventions": "u = e_x (map columns), v = e_y (map rows); SI units",
    }
    shape, dims3, dims_img, coords, img_shape = dataset_layout(
        wl, u, v, ex, ey, gridded=directions is None)
    ds = xr.Dataset(
        {
            "brdf": (dims3, lobe.brdf.reshape(shape),
                     {"units": "1/sr", "long_name": "BRDF, natural light, polarisation-blind"}),
            "XYZ": ((*dims_img, "channel"), xyz.reshape((*img_shape, 3)),
                    {"units": "1", "long_name": "relative CIE 1931 XYZ (white Lambertian Y=1)"}),
            "sRGB": ((*dims_img, "channel"), srgb.reshape((*img_shape, 3)),
                     {"units": "1", "long_name": "encoded sRGB, brightest direction Y = 1"}),
            "brdf_rel_error": (dims3, (lobe.rel_error if lobe.rel_error is not None else
                                       np.full(lobe.brdf.shape, np.nan)).reshape(shape),
                               {"units": "1", "long_name": "estimated relative error of brdf",
                                "description": ERROR_DESCRIPTION}),
            "brdf_luminance": (dims_img, lum.reshape(img_shape),
                               {"units": "1/sr", "long_name": "luminance-weighted BRDF"}),
            "albedo": ("wavelength", lobe.albedo,
                       {"units": "1", "long_name": "directional-hemispherical reflectance"}),
            "albedo_specular": ("wavelength", lobe.albedo_specular,
                                {"units": "1", "long_name": "specular (coherent) reflectance"}),
            **energy_variables(lobe.diagnostics),
            **({} if lobe.diagnostics.get("kirchhoff_share") is None else {
                "kirchhoff_share": (dims3, np.asarray(lobe.diagnostics["kirchhoff_share"],
                                                      dtype=np.float32).reshape(shape),
                                    {"units": "1", "long_name": "share of brdf carried by "
                                     "the tangent-plane (Kirchhoff) term of the treatment"})}),
            "resolvable_fraction": ("wavelength", resolvable,
                                    {"units": "1", "long_name": "fraction of the propagating "
                                     "directions inside the resolvable cone"}),
            "n": ("wavelength", index.real, {"units": "1", "long_name": "refractive index"}),
            "kappa": ("wavelength", index.imag, {"units": "1", "long_name": "extinction"}),
        },
        coords=coords,
        attrs=attrs,
    )
    from .products import patch_preview  # what a viewer needs to draw the patch
    ds = ds.assign(patch_preview(surface))
    ds.attrs["runtime_s"] = time.perf_counter() - t_start
    return ds


#: What ``brdf_rel_error`` bounds (written into the variable's attributes).
ERROR_DESCRIPTION = (
    "estimate of |brdf - brdf_exact| / brdf, where brdf_exact is method='exact' on the same "
    "discretised Eq. 44 (same map, window, padding and source model; not the modelling error "
    "of Eq. 44 itself); sum of the interpolation error between directions (quintic minus cubic "
    "interpolant), the gamma-interpolation error (fourth difference over the levels), the "
    "float64 round-off floors of the transforms and the error of the coherent part; inf where "
    "the value is 0; NaN where brdf is NaN. Measured coverage in docs/brdf-accuracy.md"
)


def _finite_stat(a: np.ndarray | None, fn: Any) -> float:
    if a is None:
        return float("nan")
    v = a[np.isfinite(a)]
    return float(fn(v)) if v.size else float("nan")


#: Equivalent noise bandwidth of the windows (in bins of the unpadded grid).
_WINDOW_BANDWIDTH = {"rectangular": 1.0, "tukey": 1.2, "hann": 1.5, "blackman-harris": 2.0}


def _sampling_warnings(surface: HeightMap, frac: np.ndarray, wl: np.ndarray, theta_i: float,
                       window: str) -> None:
    """Warn when the pitch cuts the hemisphere or the patch is too small for grazing light."""
    if frac.size and float(frac.min()) < 0.99:
        need = float(wl.min()) / (2.0 * (1.0 + math.sin(theta_i)))
        warnings.warn(
            f"the pixel pitch ({max(surface.pitch_m) * 1e6:.3g} um) resolves only "
            f"{100 * float(frac.min()):.1f} % of the hemisphere at {float(wl.min()) * 1e9:.0f} nm: "
            "scatter beyond the resolvable cone is missing (NaN in the lobe, absent from the "
            f"albedo); the whole hemisphere needs a pitch of {need * 1e9:.0f} nm or finer",
            SamplingWarning,
            stacklevel=3,
        )
    size = min(surface.size_m)
    spread = _WINDOW_BANDWIDTH.get(window, 1.5) * float(wl.max()) / size
    if spread > 1.0 - math.sin(theta_i):
        warnings.warn(
            f"at {math.degrees(theta_i):.3g} deg the window's diffraction width "
            f"({spread:.3g} in direction cosine for a {size * 1e6:.3g} um patch) reaches past the "
            "horizon: part of the specular lobe is lost and the albedo is low; use a larger patch",
            SamplingWarning,
            stacklevel=3,
        )


def _resolvable_fraction(valid: np.ndarray, ex: np.ndarray, ey: np.ndarray) -> np.ndarray:
    prop = (ex * ex + ey * ey) < 1.0
    n = max(int(prop.sum()), 1)
    return valid[:, prop].sum(axis=1) / n


def dataset_layout(wavelengths_m: np.ndarray, u: np.ndarray, v: np.ndarray, ex: np.ndarray,
                   ey: np.ndarray, *, gridded: bool) -> tuple[tuple[int, ...], tuple[str, ...],
                                                            tuple[str, ...], dict, tuple[int, ...]]:
    """Dimensions and coordinates of a lobe Dataset (the wave and geometric routes share them).

    Parameters
    ----------
    wavelengths_m : (n_wavelengths,) ndarray
        Vacuum wavelengths, metres.
    u, v : (nu,), (nv,) ndarray
        Direction-cosine axes of a gridded lobe (``gridded=True``).
    ex, ey : (n_directions,) ndarray
        Direction cosines of a lobe at explicit directions (``gridded=False``).

    Returns
    -------
    shape, dims3, dims_img, coords, img_shape
        Shape and dimensions of the spectral variables (``brdf``), dimensions of the per-direction
        images (``brdf_luminance``), the coordinates (with ``channel``) and the image shape.
    """
    wl_coord = ("wavelength", wavelengths_m, {"units": "m", "long_name": "vacuum wavelength"})
    if gridded:
        shape = (wavelengths_m.size, v.size, u.size)
        dims3 = ("wavelength", "v", "u")
        dims_img = ("v", "u")
        coords = {"wavelength": wl_coord,
                  "u": ("u", u, {"units": "1", "long_name": "direction cosine e_x"}),
                  "v": ("v", v, {"units": "1", "long_name": "direction cosine e_y"})}
        img_shape = (v.size, u.size)
    else:
        shape = (wavelengths_m.size, ex.size)
        dims3 = ("wavelength", "direction")
        dims_img = ("direction",)
        coords = {"wavelength": wl_coord,
                  "u": ("direction", ex, {"units": "1", "long_name": "direction cosine e_x"}),
                  "v": ("direction", ey, {"units": "1", "long_name": "direction cosine e_y"})}
        img_shape = (ex.size,)
    coords["channel"] = ("channel", ["R", "G", "B"])
    return shape, dims3, dims_img, coords, img_shape


def lobe_summary(ds: Any) -> str:
    """A few human-readable lines about a lobe Dataset from :func:`brdf`."""
    wl = ds.wavelength.values
    mid = int(np.argmin(np.abs(wl - 550e-9)))
    albedo = float(ds.albedo[mid])
    spec = float(ds.albedo_specular[mid])
    d_c = ds.attrs["coherence_radius_550nm_m"]
    size = min(ds.attrs["patch_size_x_m"], ds.attrs["patch_size_y_m"])
    lines = [
        f"wrote lobe: {ds.brdf.shape} (wavelength x v x u), model {ds.attrs['model']}, "
        + (f"polarisation treatment {ds.attrs['polarization_treatment']}, "
           if "polarization_treatment" in ds.attrs else "")
        + f"window {ds.attrs['window']}",
        f"albedo at {wl[mid] * 1e9:.0f} nm: {albedo:.4f} (specular {spec:.4f}, "
        f"{100 * spec / albedo if albedo else 0:.1f} %)",
        f"albedo over the band: {float(ds.albedo.min()):.4f} .. {float(ds.albedo.max()):.4f}",
        f"coherence radius at 550 nm {d_c * 1e6:.3g} um vs patch {size * 1e6:.3g} um "
        f"({size / d_c:.1f} coherence radii)",
        f"resolvable cone: {100 * float(ds.resolvable_fraction.min()):.1f} % of the hemisphere "
        f"at the shortest wavelength",
    ]
    if "error_rel_median" in ds.attrs:
        lines.append(
            f"estimated relative error (brdf_rel_error): median {ds.attrs['error_rel_median']:.2g}"
            f", 95th percentile {ds.attrs['error_rel_p95']:.2g}; "
            f"{ds.attrs.get('clamped_negative_count', 0)} values clamped at 0")
    lines.extend(energy_summary(ds.attrs))
    lines.extend(regime_summary(ds.attrs))
    if "mueller" in ds or "brdf_stokes" in ds:  # issue 15: polarimetric output
        from .mueller import polarimetric_summary

        lines.extend(polarimetric_summary(ds))
    from .curvature import curvature_summary

    lines.extend(curvature_summary(ds.attrs))
    lines.append(f"runtime {ds.attrs['runtime_s']:.2f} s")
    return "\n".join(lines)
