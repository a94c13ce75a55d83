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

    def state_factors(self, ex: np.ndarray, ey: np.ndarray, eps: complex
                      ) -> tuple[np.ndarray, np.ndarray | None]:
        """Church's and the Kirchhoff factor (times G) for s and for p incident light, each
        (2, n_directions) (rows s, p; None for "church"): the columns of the Jones matrices
        summed over both outgoing states, :math:`C(|q_{ss}|^2+|q_{sp}|^2)` and
        :math:`C(|q_{ps}|^2+|q_{pp}|^2)` (:func:`scatterkit.polarization.church_q`, [out, in]),
        and :math:`K` times the same sums of :func:`scatterkit.polarization.kirchhoff_jones`.
        Their mean is :meth:`factors` (natural light)."""
        from ..polarization import church_q, far_field_h, kirchhoff_jones, obliquity_c

        theta_o, phi_o = outgoing_angles(ex, ey, self.u_hat, self.v_hat)
        q = church_q(self.theta_i, theta_o, phi_o, eps)
        if self.model == "rr":
            church = obliquity_c(self.theta_i, theta_o)[..., None] * np.sum(np.abs(q) ** 2,
                                                                             axis=-2)
        else:  # the paper-literal HQ form of _obliquity_factor, per incident column
            ez = np.cos(theta_o)
            hq = far_field_h(self.theta_i, theta_o, phi_o) @ q
            church = np.sum(np.abs(hq) ** 2, axis=-2) / (
                math.cos(self.theta_i) * np.maximum(ez, 1e-300))[..., None]
        church = np.moveaxis(church, -1, 0)
        if self.shadowing is None:
            return church, None
        from ..polarization import kirchhoff_geometric_factor

        jones = kirchhoff_jones(self.theta_i, theta_o, phi_o, eps)
        kgeo = kirchhoff_geometric_factor(self.theta_i, theta_o, phi_o) * self.shadowing.factor(
            self.theta_i, self.phi_i, ex, ey)
        kirch = np.moveaxis(kgeo[..., None] * np.sum(np.abs(jones) ** 2, axis=-2), -1, 0)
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
        (conductor, material), unnormalised (multiply by df_x df_y / A_w): 4 values for natural
        light, and for ``"auto"`` 4 more for s and 4 for p incident light (same order; the
        per-state energy compensation, :func:`_compensate`)."""
        wk = self.weight(gamma)
        sums = []
        for e in (eps, PEC_EPS):
            church, kirch = self.factors(ex, ey, e)
            mix = (1.0 - wk) * church + wk * kirch
            sums.append((float(np.sum(church * one)), float(np.sum(mix * rest))))
        out = [sums[0][0], sums[1][0], sums[1][1], sums[0][1]]
        if self.name == "auto":
            per = []
            for e in (eps, PEC_EPS):
                church, kirch = self.state_factors(ex, ey, e)
                mix = (1.0 - wk) * church + wk * kirch
                per.append((np.sum(church * one, axis=-1), np.sum(mix * rest, axis=-1)))
            for j in range(2):
                out += [float(per[0][0][j]), float(per[1][0][j]), float(per[1][1][j]),
                        float(per[0][1][j])]
        return np.array(out)

    def n_parts(self) -> int:
        """Length of :meth:`albedo_parts`."""
        return 12 if self.name == "auto" else 4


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


def _state_rest(resp: FrequencyResponse, polarization: str, model: str, raw: np.ndarray,
                first: np.ndarray, factors: np.ndarray, wl: np.ndarray, ex: np.ndarray,
                ey: np.ndarray, eps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The compensated rest of an ``"auto"`` lobe and its tangent-plane share, per state.

    The rest of a value is :math:`\\tfrac12(M_s+M_p)X` with :math:`X=\\max(S-I_1,0)` and
    :math:`M_{s,p}=(1-w_K)F_{C,s,p}+w_KF_{K,s,p}G` the mix for s and p incident light
    (:meth:`_Treatment.state_factors`); compensated per state (``factors`` (2, n_wl): s, p)
    it becomes :math:`\\tfrac12(\\nu_sM_s+\\nu_pM_p)X`, i.e. ``raw - first`` times
    :math:`(\\nu_sM_s+\\nu_pM_p)/(M_s+M_p)`, of which :math:`\\tfrac12w_KG(\\nu_sF_{K,s}+
    \\nu_pF_{K,p})X` is the tangent-plane part. One wavelength at a time (memory of two
    (n_directions,) factor pairs).

    Returns
    -------
    rest, kirchhoff_rest : (n_wavelengths, n_directions) ndarray
        The compensated ``raw - first`` (units of ``raw``) and the tangent-plane part of its
        positive part.
    """
    _, u_hat, v_hat = _frame(resp.theta_i_rad, resp.phi_i_rad)
    treat = _Treatment(resp, polarization, model, u_hat, v_hat)
    cos_o = np.sqrt(np.clip(1.0 - ex * ex - ey * ey, 0.0, None))
    rest = raw - first
    out, kout = np.empty_like(rest), np.empty_like(rest)
    for il in range(wl.size):
        church, kirch = treat.state_factors(ex, ey, complex(eps[il]))
        gamma = 2.0 * math.pi / wl[il] * (math.cos(resp.theta_i_rad) + cos_o)
        wk = treat.weight(gamma)
        mix = (1.0 - wk) * church + wk * kirch
        f = factors[:, il][:, None]
        tot = mix[0] + mix[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            fdir = np.where(tot > 0, np.sum(f * mix, axis=0) / tot, 0.5 * (f[0] + f[1]))
            kdir = np.where(tot > 0, wk * np.sum(f * kirch, axis=0) / tot, 0.0)
        out[il] = rest[il] * fdir
        kout[il] = np.clip(rest[il], 0.0, None) * kdir
    return out, kout


def _kirchhoff_share(polarization: str, first: np.ndarray, rest: np.ndarray,
                     kirchhoff_rest: np.ndarray) -> np.ndarray:
    """Fraction of each value carried by the tangent-plane term, (n_wavelengths, n_directions).

    With ``"auto"`` a value is the first-order part :math:`F_C\\min(I_1,S)` plus the
    compensated rest (:func:`_state_rest`); the share is the rest's tangent-plane part over the
    value, the weight the polarimetric output (:mod:`scatterkit.mueller`) gives the Kirchhoff
    Mueller factor. 1 for ``"kirchhoff"``. A whole-lobe normalisation scales both and leaves
    it unchanged.
    """
    if polarization == "kirchhoff":
        return np.ones_like(rest)
    value = first + np.clip(rest, 0.0, None)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(value > 0, kirchhoff_rest / value, 0.0)
    return np.clip(np.nan_to_num(share, nan=0.0), 0.0, 1.0)


def _compensate(resp: FrequencyResponse, polarization: str, model: str, extras: dict,
                values: np.ndarray, albedo: np.ndarray, spec: np.ndarray, enabled: bool,
                wl: np.ndarray, ex: np.ndarray, ey: np.ndarray, eps: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Energy compensation of a non-Church lobe (:func:`scatterkit.treatment.
    energy_compensation`): the first-order part as it is, the rest times the factor.

    ``"kirchhoff"`` has one factor per wavelength for natural light. ``"auto"`` is compensated
    per incident polarisation state, as flatland compensates s and p light: the factors
    :math:`\\nu_s,\\nu_p` from the s and p parts of the albedos (:meth:`_Treatment.albedo_parts`)
    and the rest of each value split by state (:func:`_state_rest`). Near grazing incidence
    Church's factor for p light grows like 1/cos(theta_i) for a conductor and carries the
    natural-light excess; one natural-light factor took it out of both states (docs/regime-map.md
    2b). ``energy_compensation`` is the factor the rest's albedo got (natural light),
    ``energy_compensation_nu`` the conductor's (:math:`(1-A_1)/E` inside the clip range), with
    the per-state ``energy_compensation_nu_s``/``_p``; ``energy_compensation_clipped`` marks a
    wavelength where either state reached the bound.

    Where the factor's clip range leaves the perfect conductor's lobe above 1 (its first-order
    part alone, Church's factor, carries nearly all the energy or more: rough surfaces near
    grazing incidence), the whole lobe is divided by what remains (``energy_normalisation``,
    counted and warned as the white furnace of Church's treatment is).

    Returns the values, albedo and specular albedo, and the diagnostics (``kirchhoff_share``
    among them).
    """
    from ..treatment import COMPENSATION_RANGE, energy_compensation

    parts = np.asarray(extras["albedo_parts"], dtype=float)
    first = np.nan_to_num(np.asarray(extras["first_part"], dtype=float), nan=0.0)
    n_wl = albedo.size
    if polarization == "auto":
        comps = [energy_compensation(parts[4 * j + 1], parts[4 * j + 2], parts[4 * j + 3])
                 for j in (1, 2)]
        fac = (np.stack([c["factor"] for c in comps]) if enabled else np.ones((2, n_wl)))
        rest, krest = _state_rest(resp, polarization, model, values, first, fac, wl, ex, ey,
                                  eps)
        mat = parts[[7, 11]]
        with np.errstate(divide="ignore", invalid="ignore"):
            factor = np.where(np.sum(mat, axis=0) > 0,
                              np.sum(fac * mat, axis=0) / np.sum(mat, axis=0),
                              0.5 * (fac[0] + fac[1]))
            nu_s, nu_p = comps[0]["nu"], comps[1]["nu"]
            nu = (0.5 * (nu_s * parts[6] + nu_p * parts[10])) / parts[2]
        fin = [np.where(np.isfinite(c["nu"]), fac[j], 1.0) for j, c in enumerate(comps)]
        white_after = 0.5 * (parts[5] + fin[0] * parts[6] + parts[9] + fin[1] * parts[10])
        clipped = np.zeros(n_wl, dtype=bool)
        for c in comps:
            clipped |= enabled & np.isfinite(c["nu"]) & ((c["nu"] <= COMPENSATION_RANGE[0])
                                                         | (c["nu"] >= COMPENSATION_RANGE[1]))
        states = {"energy_compensation_nu_s": nu_s, "energy_compensation_nu_p": nu_p}
        mean_reflectance = np.where(parts[2] > 0, parts[3] / np.where(parts[2] > 0, parts[2],
                                                                      1.0), np.nan)
    else:
        comp = energy_compensation(parts[1], parts[2], parts[3])
        factor = comp["factor"] if enabled else np.ones(n_wl)
        rest = factor[:, None] * (values - first)
        krest = np.clip(rest, 0.0, None)
        nu = comp["nu"]
        white_after = parts[1] + np.where(np.isfinite(nu), factor, 1.0) * parts[2]
        clipped = enabled & np.isfinite(nu) & ((nu <= COMPENSATION_RANGE[0])
                                               | (nu >= COMPENSATION_RANGE[1]))
        states, mean_reflectance = {}, comp["mean_reflectance"]
    share = _kirchhoff_share(polarization, first, rest, krest)
    values = first + rest
    albedo = parts[0] + factor * (albedo - parts[0])
    # (1e-9: the rounding of a compensated conductor, exactly 1 otherwise)
    scale = np.where(enabled & np.isfinite(white_after) & (white_after > 1.0 + 1e-9),
                     white_after, 1.0)
    # albedo_specular stays the coherent reflectance R |c|^2 (source-independent, as the tables
    # store it), divided only where the whole lobe is
    return values / scale[:, None], albedo / scale, spec / scale, {
        "energy_compensation": factor, "energy_compensation_nu": nu,
        "energy_compensation_clipped": clipped, "energy_normalisation": scale,
        "mean_reflectance": mean_reflectance, "first_order_albedo": parts[0],
        "kirchhoff_share": share, **states}
