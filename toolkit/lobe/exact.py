"""The brute-force (exact) route: a fresh autocorrelation and a direct Fourier sum per direction."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import _fft
from ..errors import ScatterkitValueError
from ..regime import (
    PEC_EPS,
    facet_reflectance,
)
from ..response import FrequencyResponse
from .grid import _frame, _obliquity_factor
from .sums import _coherence_on_lags
from .treatments import _Treatment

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

    from ..source import coherence_function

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
    parts = np.zeros((treat.n_parts(), wavelengths_m.size))
    albedo, reason, white, facet = _exact_albedo(resp, ratio=ratio, wavelengths_m=wavelengths_m,
                                                 eps=eps, kernel=kernel, model=model,
                                                 treat=treat, parts=parts)
    extras = {"rel_error": rel_error, "counts": {"albedo_skipped": reason},
              "white_albedo": white, "facet_albedo": facet}
    if treat.name != "church":
        extras.update(first_part=first_part, albedo_parts=parts)
    return out, albedo, extras
