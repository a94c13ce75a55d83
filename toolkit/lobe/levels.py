"""The default (levels) route of the 2-D engine: coherent part plus residual gamma levels."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import _kernels
from ..regime import (
    PEC_EPS,
    facet_reflectance,
)
from ..response import FrequencyResponse
from ..treatment import first_order_weight
from .grid import ERROR_SAFETY, GRAZING_R2, _frame, _obliquity_factor
from .interpolation import _block_sum, _interpolate, _interpolate_with_error, _lagrange4
from .sums import (
    DIRECT_COHERENT_FRACTION,
    DIRECT_COHERENT_MIN_WORK,
    DIRECT_RESIDUAL_FRACTION,
    DIRECT_RESIDUAL_MIN_WORK,
    DIRECT_WORK_FRACTION,
    POINTWISE_COHERENT_MAX_B,
    POINTWISE_COHERENT_MAX_WORK,
    _coherence_on_lags,
    _coherent_direct_at,
    _coherent_series,
    _disk_box,
    _residual_direct,
    _smooth_rows,
)
from .treatments import _lag_sum_at, _Treatment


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
    parts = np.zeros((treat.n_parts(), n_wl))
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
