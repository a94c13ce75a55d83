"""Compiled inner loops of the BRDF engine (numba), where NumPy would make several passes.

Each kernel has a plain NumPy twin in the same module, used when numba is absent or when
``SCATTERKIT_NO_NUMBA`` is set, and tested against it.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["abs2_from_table", "accumulate_level", "accumulate_level_with_error",
           "coherent_sums", "interpolate_pair", "mu_ball", "residual_power",
           "scale_by_coherence", "tabulated"]

#: Forward fourth difference over the levels j1-1 .. j1+3 (the cubic stencil and one more).
FOURTH_DIFFERENCE = np.array([1.0, -4.0, 6.0, -4.0, 1.0])

_USE_NUMBA = not os.environ.get("SCATTERKIT_NO_NUMBA")

try:  # pragma: no cover - exercised through the public functions
    if not _USE_NUMBA:
        raise ImportError
    import numba

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _accumulate_numba(combined, smooth, rows, cols, j1, lw, level):
        nr, nc = combined.shape
        for a in numba.prange(nr):
            r = rows[a]
            for b in range(nc):
                off = level - j1[a, b] + 1
                if 0 <= off <= 3:
                    combined[a, b] += lw[off, a, b] * smooth[r, cols[b]]

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _accumulate_err_numba(combined, diff4, smooth, rows, cols, j1, lw, level):
        nr, nc = combined.shape
        for a in numba.prange(nr):
            r = rows[a]
            for b in range(nc):
                off = level - j1[a, b] + 1
                if 0 <= off <= 4:
                    value = smooth[r, cols[b]]
                    if off <= 3:
                        combined[a, b] += lw[off, a, b] * value
                    if off == 0 or off == 4:
                        diff4[a, b] += value
                    elif off == 2:
                        diff4[a, b] += 6.0 * value
                    else:
                        diff4[a, b] -= 4.0 * value

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _scale_numba(acorr, mu, out):
        n0, n1 = acorr.shape
        for a in numba.prange(n0):
            for b in range(n1):
                out[a, b] = acorr[a, b] * mu[a, b]

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _table_numba(radius, scale, table, inv_step, out):
        n0, n1 = radius.shape
        top = table.size - 1
        for a in numba.prange(n0):
            for b in range(n1):
                pos = radius[a, b] * scale * inv_step
                if pos > top:
                    pos = top
                i = int(pos)
                if i > top - 1:
                    i = top - 1
                t = pos - i
                out[a, b] = table[i] + t * (table[i + 1] - table[i])


    @numba.njit(cache=True, fastmath=False, inline="always")
    def _keys1(t, k):
        t2 = t * t
        t3 = t2 * t
        if k == 0:
            return -0.5 * t3 + t2 - 0.5 * t
        if k == 1:
            return 1.5 * t3 - 2.5 * t2 + 1.0
        if k == 2:
            return -1.5 * t3 + 2.0 * t2 + 0.5 * t
        return 0.5 * t3 - 0.5 * t2

    @numba.njit(cache=True, fastmath=False, inline="always")
    def _lag6(t, k):
        w = 1.0
        a = k - 2
        for b in range(-2, 4):
            if b != a:
                w *= (t - b) / (a - b)
        return w

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _interp_pair_numba(grid, pos_y, pos_x, use_log, v6, v4, fallback):
        my, mx = grid.shape
        tiny = 2.2250738585072014e-308
        for n in numba.prange(pos_y.size):
            y0 = int(np.floor(pos_y[n]))
            x0 = int(np.floor(pos_x[n]))
            ty = pos_y[n] - y0
            tx = pos_x[n] - x0
            wy6 = np.empty(6)
            wx6 = np.empty(6)
            for k in range(6):
                wy6[k] = _lag6(ty, k)
                wx6[k] = _lag6(tx, k)
            log_here = use_log
            if use_log:
                for a in range(6):
                    r = (y0 - 2 + a) % my
                    for b in range(6):
                        if not grid[r, (x0 - 2 + b) % mx] > tiny:
                            log_here = False
            fallback[n] = use_log and not log_here
            s6 = 0.0
            s4 = 0.0
            for a in range(6):
                r = (y0 - 2 + a) % my
                acc6 = 0.0
                acc4 = 0.0
                for b in range(6):
                    g = grid[r, (x0 - 2 + b) % mx]
                    if log_here:
                        g = np.log(g)
                    acc6 += wx6[b] * g
                    if 1 <= b <= 4:
                        acc4 += _keys1(tx, b - 1) * g
                s6 += wy6[a] * acc6
                if 1 <= a <= 4:
                    s4 += _keys1(ty, a - 1) * acc4
            v6[n] = s6
            v4[n] = s4
            if log_here:
                v6[n] = np.exp(s6)
                v4[n] = np.exp(s4)

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _abs2_table_numba(vals, g0, step, mean_h, g, out):
        top = vals.size - 3
        for n in numba.prange(g.size):
            pos = (g[n] - g0) / step
            j1 = int(np.floor(pos))
            if j1 < 1:
                j1 = 1
            if j1 > top:
                j1 = top
            t = pos - j1
            c = (-t * (t - 1) * (t - 2) / 6.0 * vals[j1 - 1]
                 + (t + 1) * (t - 1) * (t - 2) / 2.0 * vals[j1]
                 - (t + 1) * t * (t - 2) / 2.0 * vals[j1 + 1]
                 + (t + 1) * t * (t - 1) / 6.0 * vals[j1 + 2])
            out[n] = c.real * c.real + c.imag * c.imag

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _mu_ball_numba(radius, scale, out):
        n0, n1 = radius.shape
        for a in numba.prange(n0):
            for b in range(n1):
                x = abs(radius[a, b] * scale)
                if x < 0.1:  # the series of source._mu_ball (relative error < 1e-18)
                    x2 = x * x
                    out[a, b] = 1.0 + x2 * (-1.0 / 10 + x2 * (1.0 / 280 + x2 * (
                        -1.0 / 15120 + x2 * (1.0 / 1330560 + x2 * (-1.0 / 172972800)))))
                else:
                    out[a, b] = 3.0 * (np.sin(x) - x * np.cos(x)) / (x * x * x)

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _residual_power_numba(d, wspec, c, out):
        # per-row sums, added in row order afterwards: the total does not depend on how many
        # threads ran the rows (a prange reduction would, in its last bits)
        n0, n1 = d.shape
        rows = np.empty(n0)
        for a in numba.prange(n0):
            row = 0.0
            for b in range(n1):
                cw = c * wspec[a, b]
                dv = d[a, b]
                v = (2.0 * (cw.real * dv.real + cw.imag * dv.imag)
                     + (dv.real * dv.real + dv.imag * dv.imag))
                out[a, b] = v
                row += v * v
            rows[a] = row
        total = 0.0
        for a in range(n0):
            total += rows[a]
        return total

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _coherent_sums_numba(h, w2, gammas, out_re, out_im):
        # fixed chunks of 4096 points summed in parallel, the chunks then added in order: the
        # sums do not depend on the number of threads
        chunk = 4096
        nc = (h.size + chunk - 1) // chunk
        part_re = np.empty(nc)
        part_im = np.empty(nc)
        for g in range(gammas.size):
            gam = gammas[g]
            for c in numba.prange(nc):
                sr = 0.0
                si = 0.0
                for n in range(c * chunk, min(h.size, (c + 1) * chunk)):
                    ph = gam * h[n]
                    sr += w2[n] * np.cos(ph)
                    si -= w2[n] * np.sin(ph)
                part_re[c] = sr
                part_im[c] = si
            sr = 0.0
            si = 0.0
            for c in range(nc):
                sr += part_re[c]
                si += part_im[c]
            out_re[g] = sr
            out_im[g] = si

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False


def _accumulate_numpy(combined: np.ndarray, smooth: np.ndarray, rows: np.ndarray,
                      cols: np.ndarray, j1: np.ndarray, lw: np.ndarray, level: int) -> None:
    box = smooth[np.ix_(rows, cols)]
    off = level - j1 + 1
    for n in range(4):
        hit = off == n
        combined[hit] += lw[n][hit] * box[hit]


def accumulate_level(combined: np.ndarray, smooth: np.ndarray, rows: np.ndarray,
                     cols: np.ndarray, j1: np.ndarray, lw: np.ndarray, level: int) -> None:
    """``combined += L_level(gamma) * smooth[rows, cols]`` on a box of the FFT grid, in place.

    Parameters
    ----------
    combined : (nr, nc) float32 ndarray
        Accumulator on the box of bins (modified in place).
    smooth : (My, Mx) float32 ndarray
        The smoothed lobe of one gamma level on the whole FFT grid (FFT order).
    rows, cols : int arrays
        FFT indices of the box's rows and columns.
    j1 : (nr, nc) int32 ndarray
        Index of the level just below each bin's gamma (the cubic stencil is j1-1 .. j1+2).
    lw : (4, nr, nc) float32 ndarray
        The four Lagrange weights of each bin.
    level : int
        The level whose lobe ``smooth`` is.
    """
    if HAVE_NUMBA:
        _accumulate_numba(combined, smooth, rows.astype(np.int64), cols.astype(np.int64),
                          j1, lw, int(level))
    else:  # pragma: no cover
        _accumulate_numpy(combined, smooth, rows, cols, j1, lw, level)


def _accumulate_err_numpy(combined: np.ndarray, diff4: np.ndarray, smooth: np.ndarray,
                          rows: np.ndarray, cols: np.ndarray, j1: np.ndarray, lw: np.ndarray,
                          level: int) -> None:
    box = smooth[np.ix_(rows, cols)]
    off = level - j1 + 1
    for n in range(5):
        hit = off == n
        if n < 4:
            combined[hit] += lw[n][hit] * box[hit]
        diff4[hit] += FOURTH_DIFFERENCE[n] * box[hit]


def accumulate_level_with_error(combined: np.ndarray, diff4: np.ndarray, smooth: np.ndarray,
                                rows: np.ndarray, cols: np.ndarray, j1: np.ndarray,
                                lw: np.ndarray, level: int) -> None:
    """As :func:`accumulate_level` (float64), and the fourth difference over the levels.

    ``diff4 += d[level - j1 + 1] * smooth[rows, cols]`` with ``d`` = (1, -4, 6, -4, 1) over the
    levels ``j1 - 1 .. j1 + 3``: after all levels, :math:`\\Delta^4 S` at each bin, which
    estimates the error of the cubic interpolation in :math:`\\gamma`.
    """
    if HAVE_NUMBA:
        _accumulate_err_numba(combined, diff4, smooth, rows.astype(np.int64),
                              cols.astype(np.int64), j1, lw, int(level))
    else:  # pragma: no cover
        _accumulate_err_numpy(combined, diff4, smooth, rows, cols, j1, lw, level)


def scale_by_coherence(acorr: np.ndarray, mu: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out = acorr * mu`` (complex times real, any precision) in one pass; returns ``out``."""
    if HAVE_NUMBA:
        _scale_numba(acorr, mu, out)
    else:  # pragma: no cover
        np.multiply(acorr, mu, out=out)
    return out


def tabulated(radius: np.ndarray, scale: float, table: np.ndarray, step: float) -> np.ndarray:
    """Linear interpolation of ``table`` (sampled every ``step``) at ``scale * radius``.

    Arguments beyond the table are clamped to its last value; the caller handles them.
    """
    out = np.empty(radius.shape, dtype=np.float32)
    if HAVE_NUMBA:
        _table_numba(radius, np.float32(scale), table, np.float32(1.0 / step), out)
    else:  # pragma: no cover
        pos = np.minimum(radius * np.float32(scale / step), np.float32(table.size - 1))
        i0 = np.minimum(pos.astype(np.int32), table.size - 2)
        out[...] = table[i0] + (pos - i0) * (table[i0 + 1] - table[i0])
    return out


def interpolate_pair(grid: np.ndarray, pos_y: np.ndarray, pos_x: np.ndarray, use_log: bool,
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic Lagrange (36 taps) and Keys cubic (16 taps) interpolants of a periodic grid.

    Parameters
    ----------
    grid : (my, mx) float64 ndarray
        Values on the grid (FFT order, periodic).
    pos_y, pos_x : (n,) float64 ndarray
        Fractional indices.
    use_log : bool
        Interpolate the logarithm (where all 36 taps are positive; elsewhere the values, and
        ``fallback`` is True there).

    Returns
    -------
    v6, v4 : (n,) ndarray
        The two interpolants (back from the logarithm where it was used).
    fallback : (n,) bool ndarray
    """
    pos_y = np.ascontiguousarray(pos_y, dtype=float)
    pos_x = np.ascontiguousarray(pos_x, dtype=float)
    v6, v4 = np.empty(pos_y.size), np.empty(pos_y.size)
    fallback = np.zeros(pos_y.size, dtype=bool)
    if HAVE_NUMBA:
        _interp_pair_numba(np.ascontiguousarray(grid, dtype=float), pos_y, pos_x, bool(use_log),
                           v6, v4, fallback)
        return v6, v4, fallback
    from .lobe.interpolation import _interpolate  # pragma: no cover

    if use_log:  # pragma: no cover
        tiny = np.finfo(float).tiny
        positive = grid > tiny
        my, mx = grid.shape
        y0, x0 = np.floor(pos_y).astype(np.intp), np.floor(pos_x).astype(np.intp)
        for oy in range(-2, 4):
            for ox in range(-2, 4):
                fallback |= ~positive[(y0 + oy) % my, (x0 + ox) % mx]
        lg = np.log(np.where(positive, grid, tiny))
        v6 = np.exp(_interpolate(lg, pos_y, pos_x, "lagrange6"))
        v4 = np.exp(_interpolate(lg, pos_y, pos_x, "cubic"))
        if fallback.any():
            v6[fallback] = _interpolate(grid, pos_y[fallback], pos_x[fallback], "lagrange6")
            v4[fallback] = _interpolate(grid, pos_y[fallback], pos_x[fallback], "cubic")
        return v6, v4, fallback
    return (_interpolate(grid, pos_y, pos_x, "lagrange6"),  # pragma: no cover
            _interpolate(grid, pos_y, pos_x, "cubic"), fallback)


def abs2_from_table(vals: np.ndarray, g0: float, step: float, mean_h: float,
                    g: np.ndarray) -> np.ndarray:
    """:math:`|c(\\gamma)|^2` from the cubic Lagrange table of :math:`c\\,e^{i\\gamma\\bar h}`."""
    g = np.asarray(g, dtype=float)
    flat = np.ascontiguousarray(g.ravel())
    out = np.empty(flat.size)
    if HAVE_NUMBA:
        _abs2_table_numba(vals, float(g0), float(step), float(mean_h), flat, out)
    else:  # pragma: no cover
        pos = (flat - g0) / step
        j1 = np.clip(np.floor(pos).astype(np.int64), 1, vals.size - 3)
        t = pos - j1
        w = [-t * (t - 1) * (t - 2) / 6.0, (t + 1) * (t - 1) * (t - 2) / 2.0,
             -(t + 1) * t * (t - 2) / 2.0, (t + 1) * t * (t - 1) / 6.0]
        out = np.abs(sum(w[m] * vals[j1 - 1 + m] for m in range(4))) ** 2
    return out.reshape(g.shape)


def mu_ball(radius: np.ndarray, scale: float) -> np.ndarray:
    """:math:`3 j_1(b)/b` at ``b = scale * radius`` (float64, the series of
    :func:`scatterkit.source._mu_ball` below b = 0.1), in one pass."""
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    if HAVE_NUMBA and radius.ndim == 2:
        out = np.empty(radius.shape)
        _mu_ball_numba(radius, float(scale), out)
        return out
    from .source import _mu_ball  # pragma: no cover

    return _mu_ball(radius * scale)  # pragma: no cover


def residual_power(d: np.ndarray, wspec: np.ndarray, c: complex) -> tuple[np.ndarray, float]:
    """``2 Re(conj(c W) D) + |D|^2`` (float64) and the sum of its squares, in one pass.

    Parameters
    ----------
    d, wspec : (my, mx) complex128 ndarray
        :math:`D` and :math:`W` on the FFT grid.
    c : complex
        The coherent factor.
    """
    if HAVE_NUMBA:
        out = np.empty(d.shape)
        total = _residual_power_numba(d, wspec, complex(c), out)
        return out, float(total)
    cw = c * wspec  # pragma: no cover
    out = 2.0 * (cw.real * d.real + cw.imag * d.imag) + (d.real * d.real + d.imag * d.imag)
    return out, float(np.sum(out * out))  # pragma: no cover


def coherent_sums(h: np.ndarray, w2: np.ndarray, gammas: np.ndarray) -> np.ndarray:
    """:math:`\\sum_n w^2_n e^{-i\\gamma h_n}` for each :math:`\\gamma` (complex, float64 sums)."""
    h = np.ascontiguousarray(h, dtype=np.float64).ravel()
    w2 = np.ascontiguousarray(w2, dtype=np.float64).ravel()
    g = np.ascontiguousarray(np.atleast_1d(gammas), dtype=np.float64).ravel()
    if HAVE_NUMBA:
        re, im = np.empty(g.size), np.empty(g.size)
        _coherent_sums_numba(h, w2, g, re, im)
        return re + 1j * im
    return np.array([np.dot(np.exp(-1j * gi * h), w2) for gi in g])  # pragma: no cover
