"""Coherence on the lag grid, the coherent series and the direct lag sums of the levels route."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import _fft, _kernels
from ..response import FrequencyResponse
from .interpolation import _lagrange4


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
    from ..source import coherence_function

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
