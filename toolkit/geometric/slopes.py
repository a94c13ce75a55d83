"""The patch's facet-slope distribution: robust scales, the KDE grid and Smith's Lambda table."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ScatterkitValueError
from ..heightmap import HeightMap, level, window_2d
from .limits import (
    KDE_MAX_CELLS,
    LAMBDA_AZIMUTHS,
    LAMBDA_BINS,
    LAMBDA_MAX_SAMPLES,
    LAMBDA_POLAR,
    QUANTILE_MAX_SAMPLES,
)


# -- the slope distribution ---------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SlopeDistribution:
    """The measured facet slopes of a patch, their density and Smith's Lambda.

    Build it with :func:`slope_distribution` (from a height map) or :meth:`from_samples`.

    Attributes
    ----------
    sx, sy : (n,) ndarray of float
        Facet slopes :math:`\\partial h/\\partial x`, :math:`\\partial h/\\partial y`
        (dimensionless), one per map cell whose four corners were measured.
    weights : (n,) ndarray of float
        Facet weights (the squared window: the illuminated footprint), summing to 1.
    pdf_grid : (ny, nx) ndarray of float
        Kernel density estimate of :math:`p(\\mathbf s)` on the cell centres
        ``-s_max + (k + 1/2) ds`` of each axis (index ``[iy, ix]``).
    s_max, ds : (float, float)
        Half-range and cell size of the grid along x and y.
    covariance : (2, 2) ndarray of float
        Robust covariance of the slopes (from interquartile ranges).
    bandwidth : (2, 2) ndarray of float
        Covariance of the Gaussian kernel of the density estimate (slope units squared).
    tail_fraction : float
        Weight of the facets outside the grid: in the albedo, not in the gridded lobe.
    lambda_table : (LAMBDA_AZIMUTHS, LAMBDA_POLAR) ndarray of float
        :math:`\\langle(q-\\cot\\theta)^+\\rangle` at the azimuth nodes ``2 pi k / K`` and the
        polar nodes ``theta_nodes``.
    theta_nodes : (LAMBDA_POLAR,) ndarray of float
        Polar angles of the table, rad.
    """

    sx: np.ndarray
    sy: np.ndarray
    weights: np.ndarray
    pdf_grid: np.ndarray
    s_max: tuple[float, float]
    ds: tuple[float, float]
    covariance: np.ndarray
    bandwidth: np.ndarray
    tail_fraction: float
    lambda_table: np.ndarray
    theta_nodes: np.ndarray

    @classmethod
    def from_samples(cls, sx: Any, sy: Any, weights: Any = None) -> SlopeDistribution:
        """Density and Lambda table of given slope samples (dimensionless, any number >= 16).

        The density is a Gaussian kernel estimate with Scott's bandwidth
        :math:`H = n_{\\rm eff}^{-1/3}\\Sigma` (:math:`\\Sigma` a robust covariance from the
        interquartile ranges, :math:`n_{\\rm eff} = 1/\\sum w^2`), binned linearly on a grid
        whose cells are at most half the kernel's width and convolved by FFT.
        """
        sx = np.ascontiguousarray(np.asarray(sx, dtype=float).ravel())
        sy = np.ascontiguousarray(np.asarray(sy, dtype=float).ravel())
        w = np.ones(sx.size) if weights is None else np.asarray(weights, dtype=float).ravel()
        if sx.shape != sy.shape or sx.shape != w.shape:
            raise ScatterkitValueError("slope samples sx, sy and weights must have one length")
        ok = np.isfinite(sx) & np.isfinite(sy) & np.isfinite(w) & (w > 0)
        sx, sy, w = sx[ok], sy[ok], w[ok]
        if sx.size < 16:
            raise ScatterkitValueError(
                f"the geometric route needs at least 16 facets with measured corners, got "
                f"{sx.size}"
            )
        w = w / w.sum()
        n_eff = 1.0 / float(np.sum(w * w))
        cov = _robust_covariance(sx, sy, w)
        bw = cov * n_eff ** (-1.0 / 3.0)
        grid, s_max, ds, bw, tail = _kde_grid(sx, sy, w, bw)
        theta = np.linspace(0.0, 0.5 * math.pi, LAMBDA_POLAR)
        table = _lambda_table(sx, sy, w, theta)
        return cls(sx=sx, sy=sy, weights=w, pdf_grid=grid, s_max=s_max, ds=ds, covariance=cov,
                   bandwidth=bw,
                   tail_fraction=tail, lambda_table=table, theta_nodes=theta)

    # -- derived quantities -----------------------------------------------------------------
    @property
    def n_facets(self) -> int:
        """Number of facets."""
        return int(self.sx.size)

    @property
    def rms_slope(self) -> float:
        """:math:`\\sqrt{\\langle s_x^2 + s_y^2\\rangle_w}` (dimensionless)."""
        return math.sqrt(float(np.sum(self.weights * (self.sx**2 + self.sy**2))))

    def pdf(self, sx: Any, sy: Any) -> np.ndarray:
        """The slope density :math:`p(\\mathbf s)` (bilinear in the grid; 0 outside it)."""
        from scipy.ndimage import map_coordinates

        sx = np.asarray(sx, dtype=float)
        sy = np.asarray(sy, dtype=float)
        cx = (sx + self.s_max[0]) / self.ds[0] - 0.5
        cy = (sy + self.s_max[1]) / self.ds[1] - 0.5
        good = np.isfinite(cx) & np.isfinite(cy)
        out = np.zeros(sx.shape)
        out[good] = map_coordinates(self.pdf_grid, [cy[good], cx[good]], order=1,
                                    mode="constant", cval=0.0)
        return np.clip(out, 0.0, None)

    def smith_lambda(self, theta: Any, phi: Any) -> np.ndarray:
        """Smith's :math:`\\Lambda` of the direction (polar ``theta``, azimuth ``phi``, rad),
        from the table (bilinear in azimuth and polar angle); inf at the horizon."""
        theta = np.asarray(theta, dtype=float)
        phi = np.asarray(phi, dtype=float)
        theta, phi = np.broadcast_arrays(theta, phi)
        k = LAMBDA_AZIMUTHS
        a = np.mod(phi, 2 * math.pi) / (2 * math.pi / k)
        a0 = np.floor(a).astype(np.intp) % k
        ta = a - np.floor(a)
        jt = np.clip(theta, 0.0, 0.5 * math.pi) / (self.theta_nodes[1] - self.theta_nodes[0])
        j0 = np.clip(np.floor(jt).astype(np.intp), 0, LAMBDA_POLAR - 2)
        tj = jt - j0
        t = self.lambda_table
        val = ((1 - ta) * ((1 - tj) * t[a0, j0] + tj * t[a0, j0 + 1])
               + ta * ((1 - tj) * t[(a0 + 1) % k, j0] + tj * t[(a0 + 1) % k, j0 + 1]))
        with np.errstate(divide="ignore", invalid="ignore"):
            mu = np.cos(theta) / np.sin(theta)
            lam = np.where(theta <= 0.0, 0.0, val / mu)
        return np.where(theta >= 0.5 * math.pi, np.inf, np.clip(lam, 0.0, None))

    def smith_lambda_exact(self, theta: float, phi: float) -> float:
        """:math:`\\Lambda` of one direction straight from the facets (no table)."""
        if theta <= 0.0:
            return 0.0
        if theta >= 0.5 * math.pi:
            return math.inf
        mu = math.cos(theta) / math.sin(theta)
        q = self.sx * math.cos(phi) + self.sy * math.sin(phi)
        return float(np.sum(self.weights * np.clip(q - mu, 0.0, None)) / mu)


def _robust_covariance(sx: np.ndarray, sy: np.ndarray, w: np.ndarray) -> np.ndarray:
    """A covariance from weighted interquartile ranges (Gnanadesikan-Kettenring correlation):
    spikes that survive despiking do not widen the kernel of the whole distribution."""

    def scale(v: np.ndarray) -> float:
        q1, q3 = _weighted_quantiles(v, w, (0.25, 0.75))
        s = (q3 - q1) / 1.349
        if s <= 0:  # more than half of the slopes equal: the weighted standard deviation
            m = float(np.sum(w * v))
            s = math.sqrt(max(float(np.sum(w * (v - m) ** 2)), 0.0))
        return s

    ax, ay = scale(sx), scale(sy)
    tiny = 1e-12
    ax, ay = max(ax, tiny), max(ay, tiny)
    up, dn = scale(sx / ax + sy / ay), scale(sx / ax - sy / ay)
    rho = (up * up - dn * dn) / max(up * up + dn * dn, tiny)
    rho = float(np.clip(rho, -0.99, 0.99))
    return np.array([[ax * ax, rho * ax * ay], [rho * ax * ay, ay * ay]])


def _weighted_quantiles(v: np.ndarray, w: np.ndarray, qs: tuple[float, ...]) -> list[float]:
    if v.size > QUANTILE_MAX_SAMPLES:  # a deterministic stride: quantiles to ~1e-3
        stride = math.ceil(v.size / QUANTILE_MAX_SAMPLES)
        v, w = v[::stride], w[::stride]
    order = np.argsort(v)
    cw = np.cumsum(w[order])
    cw /= cw[-1]
    return [float(v[order][min(int(np.searchsorted(cw, q)), v.size - 1)]) for q in qs]


def _kde_grid(sx: np.ndarray, sy: np.ndarray, w: np.ndarray, bw: np.ndarray
              ) -> tuple[np.ndarray, tuple[float, float], tuple[float, float], np.ndarray, float]:
    """Binned Gaussian kernel density estimate of the slopes (unit integral over the plane,
    less the tail outside the grid)."""
    from scipy.signal import fftconvolve

    sd = np.sqrt(np.diag(bw))
    s_max, ds, n = [], [], []
    for v, h in ((sx, sd[0]), (sy, sd[1])):
        a = np.abs(v)
        top = float(a.max())
        q = _weighted_quantiles(a, w, (0.999,))[0]
        smax = top + 4 * h
        cells = math.ceil(2 * smax / (0.5 * h))
        if cells > KDE_MAX_CELLS:  # heavy tail: cut it at 1.1 x the 99.9 % point
            smax = max(1.1 * q + 4 * h, 8 * h)
            cells = math.ceil(2 * smax / (0.5 * h))
        cells = int(np.clip(cells, 32, KDE_MAX_CELLS))
        s_max.append(smax)
        ds.append(2 * smax / cells)
        n.append(cells)
    # the kernel must span at least one cell: widen it where the grid caps the resolution
    floor = np.diag([(ds[0]) ** 2, (ds[1]) ** 2])
    if bw[0, 0] < floor[0, 0] or bw[1, 1] < floor[1, 1]:
        bw = bw + np.diag(np.clip(np.diag(floor) - np.diag(bw), 0.0, None))
    nx, ny = n
    gx = (sx + s_max[0]) / ds[0] - 0.5
    gy = (sy + s_max[1]) / ds[1] - 0.5
    ix = np.floor(gx).astype(np.intp)
    iy = np.floor(gy).astype(np.intp)
    tx, ty = gx - ix, gy - iy
    grid = np.zeros(ny * nx)
    for oy, wy in ((0, 1 - ty), (1, ty)):
        for ox, wx in ((0, 1 - tx), (1, tx)):
            jx, jy = ix + ox, iy + oy
            inside = (jx >= 0) & (jx < nx) & (jy >= 0) & (jy < ny)
            grid += np.bincount(jy[inside] * nx + jx[inside], weights=(w * wx * wy)[inside],
                                minlength=ny * nx)
    grid = grid.reshape(ny, nx)
    tail = max(0.0, 1.0 - float(grid.sum()))
    inv = np.linalg.inv(bw)
    rx = math.ceil(4.5 * math.sqrt(bw[0, 0]) / ds[0])
    ry = math.ceil(4.5 * math.sqrt(bw[1, 1]) / ds[1])
    kx = np.arange(-rx, rx + 1) * ds[0]
    ky = np.arange(-ry, ry + 1) * ds[1]
    kxx, kyy = np.meshgrid(kx, ky)
    kern = np.exp(-0.5 * (inv[0, 0] * kxx**2 + 2 * inv[0, 1] * kxx * kyy + inv[1, 1] * kyy**2))
    kern /= kern.sum()
    dens = fftconvolve(grid, kern, mode="same")
    dens = np.clip(dens, 0.0, None) / (ds[0] * ds[1])
    return dens, (s_max[0], s_max[1]), (ds[0], ds[1]), bw, tail


def _lambda_table(sx: np.ndarray, sy: np.ndarray, w: np.ndarray, theta: np.ndarray
                  ) -> np.ndarray:
    """<(q - cot theta)^+> at LAMBDA_AZIMUTHS azimuths from weighted histograms of the projected
    slopes q (LAMBDA_BINS bins over their range; the mass of the bin that straddles
    cot theta is placed at the bin's mean, an error below that bin's weight times its width)."""
    if sx.size > LAMBDA_MAX_SAMPLES:
        stride = math.ceil(sx.size / LAMBDA_MAX_SAMPLES)
        sx, sy, w = sx[::stride], sy[::stride], w[::stride]
        w = w / w.sum()
    k = LAMBDA_AZIMUTHS
    nb = LAMBDA_BINS
    with np.errstate(divide="ignore"):
        mu = np.cos(theta) / np.sin(theta)
    finite = np.isfinite(mu)
    table = np.zeros((k, theta.size))
    for a in range(k // 2):
        phi = 2 * math.pi * a / k
        q = sx * math.cos(phi) + sy * math.sin(phi)
        top = float(np.abs(q).max()) * (1 + 1e-12) or 1e-300
        idx = np.minimum(((q + top) * (nb / (2 * top))).astype(np.intp), nb - 1)
        wb = np.bincount(idx, weights=w, minlength=nb)
        qb = np.bincount(idx, weights=w * q, minlength=nb)
        edges = -top + np.arange(nb + 1) * (2 * top / nb)
        for sign, row in ((1.0, a), (-1.0, a + k // 2)):
            wv, qv, ev = (wb, qb, edges) if sign > 0 else (wb[::-1], -qb[::-1], -edges[::-1])
            # suffix sums over the bins wholly above each cot(theta), plus the straddling bin
            sw = np.concatenate([np.cumsum(wv[::-1])[::-1], [0.0]])
            swq = np.concatenate([np.cumsum(qv[::-1])[::-1], [0.0]])
            m = mu[finite]
            j = np.clip(np.searchsorted(ev, m, side="right") - 1, -1, nb)
            above = np.clip(j + 1, 0, nb)
            t = swq[above] - m * sw[above]
            inside = (j >= 0) & (j < nb)
            jj = np.clip(j, 0, nb - 1)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(wv[jj] > 0, qv[jj] / wv[jj], 0.0)
            t = t + np.where(inside, wv[jj] * np.clip(mean - m, 0.0, None), 0.0)
            below = j < 0  # cot(theta) below every slope: all of the mass counts
            t = np.where(below, swq[0] - m * sw[0], t)
            out = np.zeros(theta.size)
            out[finite] = np.clip(t, 0.0, None)
            table[row] = out
    return table


def facet_slopes(hm: HeightMap, *, window: str = "hann", tukey_alpha: float = 0.25,
                 level_degree: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Slopes of the bilinear facets of a map, their weights, and the levelled heights.

    Each cell between four measured samples is a facet; its slope is the gradient of the
    bilinear patch at the cell centre (the mean of the two forward differences along each
    axis). The heights are first levelled (degree ``level_degree``, weights :math:`w^2`); the
    weighted mean slope is then removed, so that the facets' reference plane is the one of zero
    mean slope. Weights are the squared window at the cell centre.

    Returns
    -------
    sx, sy : (n,) ndarray
        Facet slopes (dimensionless).
    weights : (n,) ndarray
        :math:`w^2` at the cells (not normalised).
    heights_m : (rows, cols) ndarray
        The levelled heights (NaN where not measured), metres.
    """
    if hm.shape[0] < 2 or hm.shape[1] < 2:
        raise ScatterkitValueError(
            f"the geometric route needs an areal map; this one has shape {hm.shape} (a profile "
            "has no areal slope distribution)"
        )
    valid = hm.valid
    if not valid.any():
        raise ScatterkitValueError("the height map has no measured points (all NaN)")
    w = window_2d(hm.shape, window, alpha=tukey_alpha) * valid
    if level_degree >= 0 and np.count_nonzero(w) > 10:
        hm = level(hm, degree=level_degree, weights=w**2)
    h = hm.heights_m
    dx = 0.5 * ((h[:-1, 1:] - h[:-1, :-1]) + (h[1:, 1:] - h[1:, :-1])) / hm.pitch_x_m
    dy = 0.5 * ((h[1:, :-1] - h[:-1, :-1]) + (h[1:, 1:] - h[:-1, 1:])) / hm.pitch_y_m
    wc = 0.25 * (w[:-1, :-1] + w[:-1, 1:] + w[1:, :-1] + w[1:, 1:])
    ok = np.isfinite(dx) & np.isfinite(dy) & (wc > 0)
    sx, sy, wt = dx[ok], dy[ok], wc[ok] ** 2
    if sx.size:
        norm = wt.sum()
        sx = sx - float(np.sum(wt * sx) / norm)
        sy = sy - float(np.sum(wt * sy) / norm)
    return sx, sy, wt, np.asarray(h)


def slope_distribution(hm: HeightMap, *, window: str = "hann", tukey_alpha: float = 0.25,
                       level_degree: int = 1) -> SlopeDistribution:
    """:class:`SlopeDistribution` of a height map's facets (see :func:`facet_slopes`)."""
    sx, sy, wt, _ = facet_slopes(hm, window=window, tukey_alpha=tukey_alpha,
                                 level_degree=level_degree)
    return SlopeDistribution.from_samples(sx, sy, wt)
