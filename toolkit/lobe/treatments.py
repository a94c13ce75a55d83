"""Polarisation treatments of the 2-D engine: per-direction factors, first-order part, energy."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import _fft
from ..regime import PEC_EPS
from ..response import FrequencyResponse
from ..treatment import (
    SurfaceShadowing,
    check_treatment,
    combine,
    first_order_part,
    first_order_weight,
    kirchhoff_weight,
    outgoing_angles,
    window_height_statistics,
)
from .grid import _frame, _obliquity_factor
from .sums import _lag_sum_setup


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
        from ..polarization import kirchhoff_factor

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
    from ..treatment import COMPENSATION_RANGE, energy_compensation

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
