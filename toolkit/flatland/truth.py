"""The elementary-radiator ground truth of the flatland validation (Sec. 8.2, Fig. 7)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from ..errors import ScatterkitValueError
from ..heightmap import HeightMap
from ..treatment import (
    first_order_weight,
    in_plane_factors,
    in_plane_shadowing,
    kirchhoff_weight,
    window_height_statistics,
)
from .inputs import (
    _TWO_PI,
    _check_geometry,
    _check_treatment,
    _permittivity,
    as_angles,
    as_wavelengths,
    field_window,
    profile_arrays,
)
from .method import _ms_compensation


def radiator_positions(theta_i_rad: float, radius_m: float, distance_m: float,
                       pitch_m: float = 8e-6) -> np.ndarray:
    """Elementary radiators on a square lattice filling the source disk, (J, 2) in metres.

    The lattice is aligned with the line of sight (one axis along
    :math:`(\\sin\\theta_i,\\cos\\theta_i)`), with a node at the disk centre
    :math:`s(\\sin\\theta_i,\\cos\\theta_i)`; nodes with :math:`i^2+j^2\\le(\\rho/a)^2` are kept
    (49 077 for :math:`\\rho` = 1 mm, :math:`a` = 8 um). :math:`\\rho=0` gives one radiator.

    Examples
    --------
    >>> radiator_positions(0.0, 1e-3, 0.05, 8e-6).shape
    (49077, 2)
    """
    _check_geometry(theta_i_rad, radius_m, distance_m)
    if not (math.isfinite(pitch_m) and pitch_m > 0):
        raise ScatterkitValueError(f"the radiator pitch must be positive (m), got {pitch_m!r}")
    r = math.floor(radius_m / pitch_m)
    i = np.arange(-r, r + 1)
    ii, jj = np.meshgrid(i, i, indexing="ij")
    keep = ii**2 + jj**2 <= (radius_m / pitch_m) ** 2 * (1 + 1e-12)
    u, v = ii[keep] * pitch_m, jj[keep] * pitch_m
    los = np.array([math.sin(theta_i_rad), math.cos(theta_i_rad)])
    perp = np.array([math.cos(theta_i_rad), -math.sin(theta_i_rad)])
    return distance_m * los + u[:, None] * los + v[:, None] * perp


def ground_truth_brdf(
    profile: HeightMap | np.ndarray,
    theta_i_rad: float,
    theta_o_rad: Any,
    wavelengths_m: Any,
    eps: Any,
    *,
    pitch_m: float | None = None,
    source_radius_m: float = 1e-3,
    source_distance_m: float = 0.05,
    radiator_pitch_m: float = 8e-6,
    window: str = "hann",
    block_size: int = 2048,
    precision: Literal["single", "double"] = "single",
    progress: Callable[[int, int], None] | None = None,
    polarization: Literal["auto", "church", "kirchhoff"] = "auto",
    polarization_state: Literal["s", "p", "natural"] = "s",
    multiple_scattering: bool = True,
    first_order_shadowing: bool = False,
) -> np.ndarray:
    """Flatland BRDF by incoherent summation over elementary radiators (paper Sec. 8.2).

    Parameters
    ----------
    profile, theta_i_rad, theta_o_rad, wavelengths_m, eps, pitch_m, window
        As for :func:`flatland_brdf`.
    source_radius_m, source_distance_m : float
        Source disk radius and the distance of its centre from the patch centre, m.
    radiator_pitch_m : float
        Lattice spacing of the radiators in metres (default 8 um).
    block_size : int
        Radiators per dense block; memory is about ``block_size * (N + A) * 16`` bytes.
    precision : {"single", "double"}
        Precision of the field matrices and products (phases are always reduced in double).
    progress : callable, optional
        Called as ``progress(done, total)`` after each block of radiators.
    polarization, polarization_state, multiple_scattering, first_order_shadowing
        Treatment and incident polarisation, as for :func:`flatland_brdf`; each radiator's
        angular factors are those of its own incidence angle (the multiple-scattering
        normalisation, a scalar per wavelength, is that of the source centre).

    Returns
    -------
    (L, A) ndarray of float
        BRDF in 1/rad, in the normalisation of :func:`flatland_brdf`.

    Notes
    -----
    Radiator :math:`j` at :math:`\\mathbf P_j` lights sample :math:`\\mathbf r_n=(x_n,h_n)` with
    the far form of the 2-D Green function, :math:`u_{jn}=\\sqrt{R_{j0}/R_{jn}}
    e^{ik(R_{jn}-R_{j0})}` (exact distances :math:`R_{jn}=|\\mathbf P_j-\\mathbf r_n|`,
    :math:`R_{j0}=|\\mathbf P_j|`; the factor :math:`e^{ikR_{j0}}/\\sqrt{R_{j0}}` is taken out and
    restored as the intensity weight :math:`1/R_{j0}`). Its far-field amplitude towards
    :math:`\\theta_o` is

    .. math::
        A_j(\\theta_o)=\\frac{2\\cos\\theta_j\\cos\\theta_o}{\\cos\\theta_j+\\cos\\theta_o}
        q_{ss}(\\theta_j,\\theta_o)\\,\\Delta\\sum_n u_{jn}w_ne^{-ik(x_n\\sin\\theta_o
        +h_n\\cos\\theta_o)},

    the first-order (small-slope) Kirchhoff amplitude with the Church factor at the radiator's
    own incidence angle :math:`\\theta_j`, which for a plane wave reproduces the method
    exactly. Then

    .. math::
        f=\\frac{k}{2\\pi}\\frac{\\sum_j|A_j|^2/R_{j0}}{\\cos\\theta_i\\cos\\theta_o L_w
        \\sum_j 1/R_{j0}}.

    In general the intensity of radiator j is :math:`F(\\theta_j,\\theta_o)(\\cos\\theta_j/
    \\cos\\theta_i)|T_j|^2` with the treatment's factor :math:`F` (for ``"auto"`` the split of
    :func:`scatterkit.treatment.combine` with the radiator's own first-order part, from the
    windowed heights); :math:`F` is interpolated quadratically in :math:`\\theta_j` between its
    values at the extreme and central radiator angles (relative error of order
    :math:`(\\rho/s)^3`), so the sums over radiators are moments of :math:`|T_j|^2`.

    The sum over samples is one dense complex product (radiators x samples) @ (samples x
    angles) per block and wavelength, so BLAS does the work.
    """
    h, dx = profile_arrays(profile, pitch_m)
    _check_treatment(polarization, polarization_state)
    to = as_angles(theta_o_rad)
    wl = as_wavelengths(wavelengths_m)
    e = _permittivity(eps, wl.size)
    ti = float(theta_i_rad)
    pos = radiator_positions(ti, float(source_radius_m), float(source_distance_m),
                             float(radiator_pitch_m))
    cdt = np.complex64 if precision == "single" else np.complex128
    rdt = np.float32 if precision == "single" else np.float64
    n = h.size
    w = field_window(n, window)
    x = (np.arange(n) - 0.5 * (n - 1)) * dx
    lw = dx * float(np.sum(w * w))
    k = _TWO_PI / wl
    co, so = np.cos(to), np.sin(to)
    r0 = np.hypot(pos[:, 0], pos[:, 1])
    thj = np.arctan2(pos[:, 0], pos[:, 1])
    rn2 = x * x + h * h
    auto = polarization == "auto"
    # outgoing phasors with window and pitch, (L, N, A); built once
    out = np.empty((wl.size, n, to.size), dtype=cdt)
    for il in range(wl.size):
        ph = k[il] * (np.multiply.outer(x, so) + np.multiply.outer(h, co))
        out[il] = (dx * w)[:, None] * np.exp(-1j * np.mod(ph, _TWO_PI))
    # quadratic interpolation of the angular factors in the radiator angle
    d_lo, d_hi = float(thj.min() - ti), float(thj.max() - ti)
    if d_hi - d_lo < 1e-12:
        nodes = np.array([0.5 * (d_lo + d_hi)])
    else:
        nodes = np.array([d_lo, 0.5 * (d_lo + d_hi), d_hi])
    slopes = np.gradient(h, dx)
    hbar, sigma = window_height_statistics(h, w)
    if auto:  # first order: the flat-surface fields and phasors with the windowed heights
        out1 = np.empty((wl.size, n, to.size), dtype=cdt)
        for il in range(wl.size):
            ph = k[il] * np.multiply.outer(x, so)
            out1[il] = (dx * w * (h - hbar))[:, None] * np.exp(-1j * np.mod(ph, _TWO_PI))
    norm = 1.0
    if polarization != "church" and multiple_scattering:
        norm = _ms_compensation(h, w, x, dx, ti, k, e, polarization, polarization_state,
                                first_order_shadowing)["factor"][:, None]
    fac = []  # per node: (church, kirchhoff * G) * cos(theta_q) / cos(theta_i), first-order w.
    for d in nodes:
        tq = ti + d
        fc, fk = in_plane_factors(tq, to[None, :], e[:, None], polarization_state)
        gq = in_plane_shadowing(tq, to, slopes, w * w) if polarization != "church" else 1.0
        if first_order_shadowing and polarization != "church":
            fc = fc * gq
        proj = math.cos(tq) / math.cos(ti)
        gam_q = k[:, None] * (math.cos(tq) + co[None, :])
        fac.append((fc * proj, fk * gq * proj, first_order_weight(gam_q, sigma),
                    kirchhoff_weight(gam_q, sigma)))
    n_acc = 2 if auto else 1
    moments = np.zeros((n_acc, nodes.size, wl.size, to.size))
    total = pos.shape[0]
    for start in range(0, total, int(block_size)):
        sl = slice(start, min(total, start + int(block_size)))
        p = pos[sl]
        dot = np.multiply.outer(p[:, 0], x) + np.multiply.outer(p[:, 1], h)
        rjn = np.sqrt(np.maximum(r0[sl, None] ** 2 - 2.0 * dot + rn2[None, :], 0.0))
        d_r = (rn2[None, :] - 2.0 * dot) / (rjn + r0[sl, None])  # R_jn - R_j0, no cancellation
        amp = np.sqrt(r0[sl, None] / rjn).astype(rdt)
        dj = thj[sl] - ti
        lag = np.ones((nodes.size, dj.size))
        for q in range(nodes.size):
            for r in range(nodes.size):
                if r != q:
                    lag[q] *= (dj - nodes[r]) / (nodes[q] - nodes[r])
        lag = (lag / r0[None, sl]).astype(np.float64)  # with the intensity weights 1/R_j0
        if auto:
            dot0 = np.multiply.outer(p[:, 0], x)
            rj0 = np.sqrt(np.maximum(r0[sl, None] ** 2 - 2.0 * dot0 + (x * x)[None, :], 0.0))
            d_r0 = ((x * x)[None, :] - 2.0 * dot0) / (rj0 + r0[sl, None])
            amp0 = np.sqrt(r0[sl, None] / rj0).astype(rdt)
        field = np.empty(d_r.shape, dtype=cdt)
        for il in range(wl.size):
            for acc, (dist, am, phasors) in enumerate(
                    ((d_r, amp, out), (d_r0, amp0, out1)) if auto else ((d_r, amp, out),)):
                ph = k[il] * dist
                ph -= _TWO_PI * np.rint(ph / _TWO_PI)
                ph = ph.astype(rdt)
                field.real = am * np.cos(ph)
                field.imag = am * np.sin(ph)
                m = field @ phasors[il]
                moments[acc, :, il] += lag @ (m.real**2 + m.imag**2).astype(np.float64)
        if progress is not None:
            progress(sl.stop, total)
    m_t = moments[0]
    church = sum(f[0] * m_t[q] for q, f in enumerate(fac))
    if polarization == "church":
        val = church
    else:
        kirch = sum(f[1] * m_t[q] for q, f in enumerate(fac))
        if polarization == "kirchhoff":
            val = kirch
        else:
            m_h = moments[1]
            s_tot = m_t.sum(axis=0)
            i1_tot = sum(f[2] * m_h[q] for q, f in enumerate(fac))
            # fc I1 + (fc (1 - w) + fk G w)(S - I1) = S (fc (1 - w) + fk G w) + I1 w (fc - fk G)
            mix = sum((f[0] * (1 - f[3]) + f[1] * f[3]) * m_t[q] + f[3] * (f[0] - f[1]) * f[2]
                      * m_h[q] for q, f in enumerate(fac))
            one = sum(f[0] * f[2] * m_h[q] for q, f in enumerate(fac))
            ok = s_tot >= i1_tot
            val = np.where(ok, mix, church)
            one = np.where(ok, one, church)
            return (k[:, None] / _TWO_PI) * (one + norm * (val - one)) / (
                float(np.sum(1.0 / r0)) * lw)
    return (k[:, None] / _TWO_PI) * norm * val / (float(np.sum(1.0 / r0)) * lw)
