"""Geometric-optics BRDF of a measured surface: the facet limit of Eq. 42.

When the pixel pitch is far above the wavelength, the map cannot sample the phase of the
reflected field and the wave route (:mod:`scatterkit.lobe`, Eqs. 42-44) cannot run; on a rough
surface it also has nothing to add, because the structure that diffracts light is below what
the map records. (A smooth surface whose only obstacle is a few unsampleable steps keeps the
wave route with those points masked; :func:`route`.)
The physics that applies is then geometric optics (the Kirchhoff tangent-plane limit evaluated
by stationary phase; docs/physics.md, "The geometric route"): every facet of the measured map
is a small mirror, and the BRDF is the microfacet form

.. math::

    f(\\Omega', \\hat e, \\lambda) = \\frac{F(\\theta_d, \\lambda)\\,D(\\hat m)\\,
    G_2(\\Omega', \\hat e)}{4\\cos\\theta_i\\cos\\theta_o},\\qquad
    D(\\hat m) = \\frac{p(\\mathbf s)}{m_z^4},\\qquad
    \\hat m = \\frac{\\Omega' + \\hat e}{|\\Omega' + \\hat e|},\\qquad
    \\mathbf s = -\\frac{\\hat m_\\perp}{m_z}

(1/sr), with :math:`p` the density of the measured slopes :math:`\\mathbf s = \\nabla h` (per
unit projected area, weighted by the illuminated footprint :math:`w^2`), :math:`F` the Fresnel
reflectance for natural light at the facet (:math:`\\cos\\theta_d = \\Omega'\\cdot\\hat m`) and
:math:`G_2 = 1/(1+\\Lambda(\\Omega')+\\Lambda(\\hat e))` the height-correlated Smith
shadowing-masking function, with Smith's :math:`\\Lambda` computed from the measured slopes
themselves,

.. math::

    \\Lambda(\\hat\\omega) = \\frac{\\langle (q - \\mu)^+ \\rangle}{\\mu},\\qquad
    q = \\mathbf s\\cdot\\hat\\omega_\\perp/|\\hat\\omega_\\perp|,\\ \\mu = \\cot\\theta_\\omega .

For Gaussian slopes :math:`p` and :math:`\\Lambda` are Beckmann's (:func:`beckmann_brdf` gives
the closed form the tests compare with). Energy is computed independently of the gridded lobe,
from the facets themselves (:func:`facet_albedo`):

.. math::

    a(\\lambda) = \\Big\\langle F\\,G_2\\,\\Big(1 - \\frac{\\mathbf s\\cdot\\Omega'_\\perp}
    {\\cos\\theta_i}\\Big)^+ \\Big\\rangle_{\\text{mirror direction above the horizon}},

which tends to :math:`F(\\theta_i)` for small slopes.

Limits (stated in every result's ``route_limits`` attribute; figures in docs/physics.md):
single scattering only (light masked by the surface is lost, the loss is counted as
``masking_loss``), no diffraction, speckle or coherence of the source (its size enters only
as the blur of the lobe by its image, :func:`gridded_brdf`), structure finer than the pitch is
absent, and the coherent specular part that a smooth surface keeps (estimated as
:math:`F(\\theta_i)|\\langle e^{-i\\gamma h}\\rangle|^2` and reported as ``albedo_specular``) is
spread into the facet lobe instead of forming a peak.

References
----------
Beckmann, P. and Spizzichino, A. (1963). The Scattering of Electromagnetic Waves from Rough
Surfaces. Cook, R. L. and Torrance, K. E. (1982). A reflectance model for computer graphics.
ACM TOG 1(1). Smith, B. G. (1967). Geometrical shadowing of a random rough surface. IEEE TAP
15(5). Heitz, E. (2014). Understanding the masking-shadowing function in microfacet-based BRDFs.
JCGT 3(2). Steinberg, S. and Yan, L.-Q. (2021), Sec. 8.1 (the wave route this one replaces).
"""

from __future__ import annotations

import contextvars
import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ScatterkitValueError, ScatterkitWarning, SteepSurfaceError
from .heightmap import HeightMap, level, window_2d
from .regime import energy_variables

__all__ = [
    "COHERENT_FRACTION_LIMIT",
    "GEOMETRIC_UPSAMPLING_MIN",
    "LAMBDA_AZIMUTHS",
    "ROUTE_LIMITS",
    "SOURCE_BLUR_LIMIT",
    "STEP_MASK_FRACTION",
    "WAVE_FFT_BYTES_LIMIT",
    "SlopeDistribution",
    "beckmann_brdf",
    "beckmann_lambda",
    "brdf",
    "facet_albedo",
    "facet_brdf",
    "gridded_brdf",
    "route",
    "route_summary",
    "slope_distribution",
]

#: What the geometric route neglects, as stored in ``route_limits``.
ROUTE_LIMITS = (
    "geometric optics (Kirchhoff tangent plane, stationary phase), single scattering: valid "
    "when the rms height and the radii of curvature are well above the wavelength; no "
    "diffraction, speckle or source coherence (the source's size enters only as the blur by "
    "its image); light masked by the surface is lost (masking_loss), not scattered again; "
    "slopes finer than the pitch absent"
)
#: Azimuth nodes of the Smith Lambda table (over 2 pi).
LAMBDA_AZIMUTHS = 128
#: Polar nodes of the Smith Lambda table (over [0, pi/2]).
LAMBDA_POLAR = 1025
#: Largest number of facets used for the Lambda table (a deterministic stride beyond it).
LAMBDA_MAX_SAMPLES = 1 << 20
#: Histogram bins of the projected slopes behind the Lambda table.
LAMBDA_BINS = 8192
#: Largest number of facets used for the quantiles (robust scales, grid range).
QUANTILE_MAX_SAMPLES = 1 << 18
#: Facets per chunk of :func:`facet_albedo` (bounds its temporaries to about 250 MB).
ALBEDO_CHUNK = 1 << 21
#: Largest number of KDE grid cells along an axis.
KDE_MAX_CELLS = 1024
#: Warn when the coherent (specular) part exceeds this fraction of the albedo.
COHERENT_FRACTION_LIMIT = 0.01
#: A smooth map keeps the wave route with the points at unsampleable steps masked when they are
#: at most this fraction of rtol of its measured points (their scatter is then below rtol / 10).
STEP_MASK_FRACTION = 0.1
#: A smooth map that the wave route would upsample into FFT arrays larger than this (bytes,
#: complex64; the route then needs several times that and recomputes its levels) has the
#: points at its few unsampleable steps masked instead, when they are few (STEP_MASK_FRACTION).
WAVE_FFT_BYTES_LIMIT = 5e8
#: Warn when the source's angular radius exceeds this fraction of the lobe's width.
SOURCE_BLUR_LIMIT = 0.25
#: A rough map (coherent fraction at 550 nm below COHERENT_FRACTION_LIMIT) that the wave route
#: could only sample by spline upsampling of at least this factor takes the geometric route:
#: at 4x, 15 of every 16 samples of the reflected field would be made of interpolated heights
#: (detail the instrument did not measure), the pitch is several times coarser than the field
#: needs, and the cost grows as the factor to the fourth power (levels x FFT size; a 64^2 map
#: at 2.5 um pitch and 1 um rms needs 29x: over 10 minutes). There the Rayleigh parameter is
#: far above 1 and no specular part is left: geometric optics is the limit of the wave physics.
GEOMETRIC_UPSAMPLING_MIN = 4

_IN_WAVE_ROUTE: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "scatterkit_in_wave_route", default=False)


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


# -- the BRDF and its energy ------------------------------------------------------------------
def _incident(theta_i: float, phi_i: float) -> np.ndarray:
    st = math.sin(theta_i)
    return np.array([st * math.cos(phi_i), st * math.sin(phi_i), math.cos(theta_i)])


def _facet_geometry(dist: SlopeDistribution, theta_i_rad: float, phi_i_rad: float,
                    ex: np.ndarray, ey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(p G2 / (4 cos_i cos_o m_z^4), cos theta_d) at propagating directions (ex, ey)."""
    wi = _incident(theta_i_rad, phi_i_rad)
    ez = np.sqrt(np.clip(1.0 - ex * ex - ey * ey, 0.0, None))
    hx, hy, hz = ex + wi[0], ey + wi[1], ez + wi[2]
    norm = np.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx / norm, hy / norm, hz / norm
    cos_d = np.clip(wi[0] * hx + wi[1] * hy + wi[2] * hz, 0.0, 1.0)
    p = dist.pdf(-hx / hz, -hy / hz)
    theta_o = np.arccos(np.clip(ez, -1.0, 1.0))
    lam_o = dist.smith_lambda(theta_o, np.arctan2(ey, ex))
    lam_i = dist.smith_lambda_exact(theta_i_rad, phi_i_rad)
    g2 = 1.0 / (1.0 + lam_i + lam_o)
    base = p * g2 / (4.0 * wi[2] * np.maximum(ez, 1e-300) * hz**4)
    return np.where(ez > 0, base, 0.0), cos_d


def facet_brdf(dist: SlopeDistribution, theta_i_rad: float, phi_i_rad: float, ex: Any, ey: Any,
               eps: Any) -> np.ndarray:
    """The facet BRDF (1/sr) for a point source at outgoing direction cosines ``(ex, ey)``
    and permittivities ``eps`` (n_wl,): shape (n_wl, n_dir), NaN where the direction does not
    propagate.

    :math:`f = F(\\theta_d)\\,p(\\mathbf s)\\,G_2 / (4\\cos\\theta_i\\cos\\theta_o m_z^4)`
    (module docstring). Reciprocal in :math:`\\Omega'` and :math:`\\hat e` by construction.
    """
    from .polarization import fresnel_reflectance

    if not 0.0 <= theta_i_rad < 0.5 * math.pi:
        raise ScatterkitValueError(
            f"theta_i must lie in [0, 90) degrees, got {math.degrees(theta_i_rad):.3g} deg")
    ex = np.asarray(ex, dtype=float).ravel()
    ey = np.asarray(ey, dtype=float).ravel()
    eps = np.atleast_1d(np.asarray(eps, dtype=complex))
    prop = ex * ex + ey * ey < 1.0
    out = np.full((eps.size, ex.size), np.nan)
    base, cos_d = _facet_geometry(dist, theta_i_rad, phi_i_rad, ex[prop], ey[prop])
    fres = fresnel_reflectance(np.arccos(cos_d)[None, :], eps[:, None])
    out[:, prop] = fres * base[None, :]
    return out


#: Largest side of the supersampled direction grid of :func:`gridded_brdf`.
FINE_GRID_MAX = 2048


def gridded_brdf(dist: SlopeDistribution, source: Any, resolution: int, eps: Any
                 ) -> tuple[np.ndarray, dict[str, Any]]:
    """The facet BRDF (1/sr) on the direction grid of :func:`scatterkit.lobe.direction_grid`,
    under the source: the point-source lobe convolved with the source's image.

    Under a source of angular radius :math:`\\alpha` every facet mirrors the source's image, so
    the lobe is the point-source lobe convolved, in direction cosines, with the source's
    angular brightness :math:`k^2 W(k\\,\\delta\\hat e_\\perp)` (an ellipse of semi-axes
    :math:`\\alpha\\cos\\theta_i` and :math:`\\alpha`; the kernel of Eq. 44), with the
    obliquity factors frozen at the source centre as in the wave route. The geometric part is
    evaluated on a grid supersampled until it resolves the lobe's narrowest width, convolved,
    and averaged over each output cell; Fresnel is applied at the cell centre. Energy is
    conserved by the convolution (except for light moved past the horizon).

    Returns
    -------
    values : (n_wl, resolution**2) ndarray
        Cell averages of the BRDF in 1/sr (NaN outside the unit disk), rows of v then u.
    info : dict
        ``supersampling`` (fine cells per output cell and axis) and ``source_blur``
        (``"convolved"`` or why not).
    """
    from scipy.signal import fftconvolve

    from .lobe import direction_grid
    from .polarization import fresnel_reflectance
    from .source import angular_kernel

    eps = np.atleast_1d(np.asarray(eps, dtype=complex))
    theta_i, phi_i = float(source.theta_i_rad), float(source.phi_i_rad)
    cell = 2.0 / resolution
    # the lobe's narrowest width in direction cosine: about twice the smallest slope spread
    width = 2.0 * math.sqrt(max(float(np.linalg.eigvalsh(dist.covariance + dist.bandwidth
                                                         ).min()), 0.0))
    ratio = float(source.radius_m) / float(source.distance_m)
    cap = max(1, FINE_GRID_MAX // resolution)
    needed = math.ceil(3.0 * cell / max(width, 1e-12))
    sup = int(min(max(needed, 1), cap))
    fine = resolution * sup
    fcell = 2.0 / fine
    if needed <= cap:  # the lobe is resolved on the fine grid: sample it there
        c = -1.0 + (np.arange(fine) + 0.5) * fcell
        fx, fy = np.meshgrid(c, c)
        fx, fy = fx.ravel(), fy.ravel()
        inside = fx * fx + fy * fy < 1.0
        base = np.zeros(fine * fine)
        base[inside] = _facet_geometry(dist, theta_i, phi_i, fx[inside], fy[inside])[0]
        base = base.reshape(fine, fine)
        mode = "sampled"
    else:  # narrower than the grid: carry the density's mass to the mirror directions
        base = _splat(dist, theta_i, phi_i, fine)
        mode = "mass-conserving deposit of the slope density"
    fcell = 2.0 / fine
    a_along = ratio * math.cos(theta_i)
    if a_along < 0.5 * fcell:
        blur = "none: the source's image is smaller than half a grid cell"
    else:
        rad = math.ceil(ratio / fcell) + 1
        sub = 4  # cell averages of the kernel
        off = (np.arange(-rad * sub, (rad + 1) * sub) + 0.5 - sub / 2) * (fcell / sub)
        kx, ky = np.meshgrid(off, off)
        lam = 1.0  # the image is wavelength-independent in angle: q = k de with k = 2 pi
        k = 2 * math.pi / lam
        kern = angular_kernel(k * kx, k * ky, lam, source.radius_m, source.distance_m,
                              theta_i, phi_i, method=source.kernel) * k * k
        n = 2 * rad + 1
        kern = kern.reshape(n, sub, n, sub).mean(axis=(1, 3))
        if kern.sum() > 0:
            base = fftconvolve(base, kern / kern.sum(), mode="same")
            blur = "convolved with the source's image"
        else:
            blur = "none: the source's image is smaller than half a grid cell"
    base = np.clip(base, 0.0, None)
    coarse = base.reshape(resolution, sup, resolution, sup).mean(axis=(1, 3)).ravel()
    u, v = direction_grid(resolution)
    uu, vv = np.meshgrid(u, v)
    ex, ey = uu.ravel(), vv.ravel()
    prop = ex * ex + ey * ey < 1.0
    wi = _incident(theta_i, phi_i)
    ez = np.sqrt(np.clip(1.0 - ex[prop] ** 2 - ey[prop] ** 2, 0.0, None))
    hx, hy, hz = ex[prop] + wi[0], ey[prop] + wi[1], ez + wi[2]
    cos_d = np.clip((wi[0] * hx + wi[1] * hy + wi[2] * hz)
                    / np.sqrt(hx * hx + hy * hy + hz * hz), 0.0, 1.0)
    fres = fresnel_reflectance(np.arccos(cos_d)[None, :], eps[:, None])
    out = np.full((eps.size, ex.size), np.nan)
    out[:, prop] = fres * coarse[prop][None, :]
    return out, {"supersampling": sup, "source_blur": blur, "grid_mode": mode}


def _splat(dist: SlopeDistribution, theta_i: float, phi_i: float, fine: int) -> np.ndarray:
    """The geometric part of the BRDF (1/sr, without Fresnel) on a fine x fine direction grid,
    as the mass of every cell of the slope density deposited (bilinearly) at its facet's
    mirror direction: exact in energy however narrow the lobe."""
    ny, nx = dist.pdf_grid.shape
    cx = -dist.s_max[0] + (np.arange(nx) + 0.5) * dist.ds[0]
    cy = -dist.s_max[1] + (np.arange(ny) + 0.5) * dist.ds[1]
    mass = dist.pdf_grid * (dist.ds[0] * dist.ds[1])
    iy, ix = np.nonzero(mass > 0)
    sx, sy, m = cx[ix], cy[iy], mass[iy, ix]
    wi = _incident(theta_i, phi_i)
    inv = 1.0 / np.sqrt(1.0 + sx * sx + sy * sy)
    mx, my, mz = -sx * inv, -sy * inv, inv
    c = wi[0] * mx + wi[1] * my + wi[2] * mz
    proj = np.clip(1.0 - (sx * wi[0] + sy * wi[1]) / wi[2], 0.0, None)
    ox, oy, oz = 2 * c * mx - wi[0], 2 * c * my - wi[1], 2 * c * mz - wi[2]
    use = (c > 0) & (oz > 0)
    lam_o = dist.smith_lambda(np.arccos(np.clip(oz[use], -1.0, 1.0)),
                              np.arctan2(oy[use], ox[use]))
    g2 = 1.0 / (1.0 + dist.smith_lambda_exact(theta_i, phi_i) + lam_o)
    energy = (m * proj)[use] * g2
    fcell = 2.0 / fine
    gx = (ox[use] + 1.0) / fcell - 0.5
    gy = (oy[use] + 1.0) / fcell - 0.5
    jx = np.floor(gx).astype(np.intp)
    jy = np.floor(gy).astype(np.intp)
    tx, ty = gx - jx, gy - jy
    grid = np.zeros(fine * fine)
    for dy_, wy in ((0, 1 - ty), (1, ty)):
        for dx_, wx in ((0, 1 - tx), (1, tx)):
            kx, ky = np.clip(jx + dx_, 0, fine - 1), np.clip(jy + dy_, 0, fine - 1)
            grid += np.bincount(ky * fine + kx, weights=energy * wx * wy, minlength=fine * fine)
    return grid.reshape(fine, fine) / (fcell * fcell)


@dataclass(frozen=True)
class FacetEnergy:
    """Energy bookkeeping of the facets at one incidence (:func:`facet_albedo`).

    Attributes
    ----------
    albedo : (n_wl,) ndarray
        Directional-hemispherical reflectance with Fresnel and shadowing-masking.
    albedo_unmasked : (n_wl,) ndarray
        The same with Smith's shadowing :math:`G_1(\\Omega') = 1/(1+\\Lambda(\\Omega'))`
        in place of :math:`G_2`: the light the lit facets reflect above the horizon. The
        difference to ``albedo`` is the reflected light that other facets mask (it would hit
        the surface again), lost in this single-scattering model.
    lit_fraction : float
        Projected-area fraction of the facets that face the source, :math:`1 + \\Lambda` for
        zero-mean slopes (shadowed ones included).
    below_horizon_fraction : float
        Fraction of the lit, unshadowed projected area whose mirror direction is below the
        horizon (it can only hit the surface again; lost as well).
    """

    albedo: np.ndarray
    albedo_unmasked: np.ndarray
    lit_fraction: float
    below_horizon_fraction: float


def facet_albedo(dist: SlopeDistribution, theta_i_rad: float, phi_i_rad: float,
                 eps: Any) -> FacetEnergy:
    """Directional-hemispherical reflectance of the facets, summed over the facets themselves
    (exact for the measured slopes; independent of the density estimate and of any grid).

    :math:`a = \\sum_k w_k F_k G_{2,k}(1 - \\mathbf s_k\\cdot\\Omega'_\\perp/\\cos\\theta_i)^+`
    over the facets whose mirror direction is above the horizon.

    Examples
    --------
    Flat facets reflect the Fresnel reflectance (aluminium at 40 degrees, 0.918879):

    >>> import numpy as np
    >>> flat = SlopeDistribution.from_samples(np.zeros(64), np.zeros(64))
    >>> round(float(facet_albedo(flat, np.radians(40), 0.0, [(0.958 + 6.69j) ** 2]).albedo[0]), 6)
    0.918879
    """
    from .polarization import fresnel_reflectance

    eps = np.atleast_1d(np.asarray(eps, dtype=complex))
    wi = _incident(theta_i_rad, phi_i_rad)
    lam_i = dist.smith_lambda_exact(theta_i_rad, phi_i_rad)
    g1 = 1.0 / (1.0 + lam_i)
    # Fresnel on a fine grid of cos(theta_d): linear interpolation, error < 1e-7 R''
    grid = np.linspace(0.0, 1.0, 4097)
    table = fresnel_reflectance(np.arccos(grid)[None, :], eps[:, None])
    albedo = np.zeros(eps.size)
    bare = np.zeros(eps.size)
    lit_area = below = 0.0
    # in chunks of ALBEDO_CHUNK facets: about 15 float64 temporaries each (2 GB -> 250 MB)
    for k0 in range(0, dist.n_facets, ALBEDO_CHUNK):
        sx = dist.sx[k0:k0 + ALBEDO_CHUNK]
        sy = dist.sy[k0:k0 + ALBEDO_CHUNK]
        w = dist.weights[k0:k0 + ALBEDO_CHUNK]
        inv = 1.0 / np.sqrt(1.0 + sx * sx + sy * sy)
        mx, my, mz = -sx * inv, -sy * inv, inv
        c = wi[0] * mx + wi[1] * my + wi[2] * mz
        proj = np.clip(1.0 - (sx * wi[0] + sy * wi[1]) / wi[2], 0.0, None)  # c / (cos_i m_z)
        lit = c > 0
        wo_z = 2 * c * mz - wi[2]
        above = lit & (wo_z > 0)
        wox = 2 * c * mx - wi[0]
        woy = 2 * c * my - wi[1]
        lam_o = dist.smith_lambda(np.arccos(np.clip(wo_z[above], -1.0, 1.0)),
                                  np.arctan2(woy[above], wox[above]))
        g2 = 1.0 / (1.0 + lam_i + lam_o)
        ca = np.clip(c[above], 0.0, 1.0)
        wa = (w * proj)[above]
        for n in range(eps.size):
            fk = np.interp(ca, grid, table[n])
            albedo[n] += float(np.sum(wa * fk * g2))
            bare[n] += float(np.sum(wa * fk)) * g1
        lit_area += float(np.sum((w * proj)[lit]))
        below += float(np.sum((w * proj)[lit & ~above]))
    return FacetEnergy(albedo=albedo, albedo_unmasked=bare, lit_fraction=lit_area,
                       below_horizon_fraction=below / lit_area if lit_area > 0 else 0.0)


# -- closed forms (Beckmann, Cook-Torrance) ---------------------------------------------------
def beckmann_lambda(theta: Any, alpha: float) -> np.ndarray:
    """Smith's Lambda of isotropic Beckmann slopes of roughness ``alpha`` (per-component slope
    variance ``alpha^2 / 2``): :math:`(\\mathrm{erf}\\,a - 1)/2 + e^{-a^2}/(2a\\sqrt\\pi)`,
    :math:`a = \\cot\\theta/\\alpha`."""
    from scipy.special import erf

    theta = np.asarray(theta, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.cos(theta) / (alpha * np.sin(theta))
        lam = 0.5 * (erf(a) - 1.0) + np.exp(-a * a) / (2.0 * a * math.sqrt(math.pi))
    return np.where(theta <= 0, 0.0, np.where(theta >= 0.5 * math.pi, np.inf, lam))


def beckmann_brdf(theta_i_rad: float, phi_i_rad: float, ex: Any, ey: Any, eps: Any,
                  cov: Any, *, lambda_alpha: float | None = None) -> np.ndarray:
    """Closed-form Cook-Torrance BRDF (1/sr) with a Gaussian (anisotropic Beckmann) slope
    density of covariance ``cov`` (2 x 2, or a scalar per-component variance) and isotropic
    Beckmann-Smith masking of roughness ``lambda_alpha`` (default from the trace of ``cov``).
    Shape (n_wl, n_dir), NaN where not propagating. The independent reference of the tests."""
    from .polarization import fresnel_reflectance

    cov = np.asarray(cov, dtype=float)
    if cov.ndim == 0:
        cov = np.eye(2) * float(cov)
    alpha = math.sqrt(float(np.trace(cov))) if lambda_alpha is None else float(lambda_alpha)
    ex = np.asarray(ex, dtype=float).ravel()
    ey = np.asarray(ey, dtype=float).ravel()
    eps = np.atleast_1d(np.asarray(eps, dtype=complex))
    wi = _incident(theta_i_rad, phi_i_rad)
    prop = ex * ex + ey * ey < 1.0
    out = np.full((eps.size, ex.size), np.nan)
    ex, ey = ex[prop], ey[prop]
    ez = np.sqrt(1.0 - ex * ex - ey * ey)
    hx, hy, hz = ex + wi[0], ey + wi[1], ez + wi[2]
    n = np.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx / n, hy / n, hz / n
    sx, sy = -hx / hz, -hy / hz
    inv = np.linalg.inv(cov)
    p = np.exp(-0.5 * (inv[0, 0] * sx**2 + 2 * inv[0, 1] * sx * sy + inv[1, 1] * sy**2)) / (
        2 * math.pi * math.sqrt(np.linalg.det(cov)))
    g2 = 1.0 / (1.0 + beckmann_lambda(theta_i_rad, alpha)
                + beckmann_lambda(np.arccos(np.clip(ez, -1, 1)), alpha))
    cos_d = np.clip(wi[0] * hx + wi[1] * hy + wi[2] * hz, 0.0, 1.0)
    fres = fresnel_reflectance(np.arccos(cos_d)[None, :], eps[:, None])
    out[:, prop] = fres * (p * g2 / (4 * wi[2] * ez * hz**4))[None, :]
    return out


# -- the one-call API and the route -------------------------------------------------------------
def _coherent_fraction(h: np.ndarray, w2: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """:math:`|\\langle e^{-i\\gamma h}\\rangle_{w^2}|^2` per gamma (rad/m)."""
    ok = np.isfinite(h) & (w2 > 0)
    hv = h[ok] - float(np.sum(w2[ok] * h[ok]) / np.sum(w2[ok]))
    wv = w2[ok] / np.sum(w2[ok])
    out = np.empty(gamma.size)
    for n, g in enumerate(gamma):
        out[n] = abs(complex(np.dot(np.exp(-1j * g * hv), wv))) ** 2
    return out


def brdf(
    surface: Any,
    source: Any,
    *,
    material: Any = "aluminium",
    wavelengths: Any = None,
    resolution: int = 256,
    directions: tuple[np.ndarray, np.ndarray] | None = None,
    window: str = "hann",
    route_reason: str = "requested (method='geometric')",
) -> Any:
    """Geometric-optics BRDF of a surface patch, as an xarray Dataset (the layout of
    :func:`scatterkit.brdf`).

    Parameters
    ----------
    surface : HeightMap or path
        The measured patch.
    source : NaturalSource
        Incidence (``theta_i_rad``, ``phi_i_rad``) and spectrum; the radius and distance are
        recorded, and their ratio compared with the lobe's width (the route neglects it).
    material, wavelengths, resolution, directions, window
        As for :func:`scatterkit.brdf`. ``window`` weighs the facets (the illuminated
        footprint), as it weighs the field in the wave route.
    route_reason : str
        Why this route was taken (stored in the ``route_reason`` attribute).

    Returns
    -------
    xarray.Dataset
        ``brdf`` (``wavelength``, ``v``, ``u``) in 1/sr (NaN below the horizon), ``XYZ``,
        ``sRGB``, ``brdf_luminance``, ``albedo`` (from the facets, :func:`facet_albedo`),
        ``albedo_specular`` (the coherent part a wave treatment would put in a specular peak,
        included in ``albedo``), ``albedo_grid`` (the hemispherical integral of the gridded
        lobe, a check of the grid), ``albedo_unmasked``, ``resolvable_fraction`` (1: every
        direction is computed), ``n``, ``kappa``; attributes as :func:`scatterkit.brdf` plus
        ``method = "geometric"``, ``route``, ``route_reason``, ``route_limits``, ``rms_slope``,
        ``masking_loss_550nm``, ``below_horizon_fraction``, ``slope_tail_fraction``,
        ``slope_kde_bandwidth``, ``source_to_lobe_width``, ``coherent_fraction_550nm``.
    """
    import xarray as xr

    from . import __version__
    from .heightmap import source_sha256
    from .lobe import dataset_layout, direction_grid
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
    theta_i, phi_i = float(source.theta_i_rad), float(source.phi_i_rad)
    sx, sy, wt, h_lev = facet_slopes(surface, window=window)
    dist = SlopeDistribution.from_samples(sx, sy, wt)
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
    if directions is None:
        values, grid_info = gridded_brdf(dist, source, resolution, eps)
    else:
        values = facet_brdf(dist, theta_i, phi_i, ex, ey, eps)
        grid_info = {"supersampling": 1, "source_blur": "none: explicit directions (point "
                     "source)"}
    energy = facet_albedo(dist, theta_i, phi_i, eps)
    mid = int(np.argmin(np.abs(wl - 550e-9)))
    # the coherent part a wave treatment would keep in the specular peak
    from .polarization import fresnel_reflectance

    w_pix = window_2d(surface.shape, window) * surface.valid
    gamma = 4 * math.pi * math.cos(theta_i) / wl
    coherent = _coherent_fraction(h_lev, w_pix**2, gamma)
    specular = np.asarray(fresnel_reflectance(theta_i, eps), dtype=float) * coherent
    if directions is None:
        cell = (u[1] - u[0]) * (v[1] - v[0])
        albedo_grid = np.nansum(values, axis=1) * cell
    else:
        albedo_grid = np.full(wl.size, np.nan)
    alpha = float(source.angular_radius_rad)
    lobe_width = 2.0 * max(dist.rms_slope, 1e-12)
    blur = alpha / lobe_width if grid_info["source_blur"].startswith("none") else 0.0
    masking = 1.0 - float(energy.albedo[mid] / energy.albedo_unmasked[mid]) if float(
        energy.albedo_unmasked[mid]) > 0 else 0.0
    _regime_warnings(float(coherent[mid]), blur, float(albedo_grid[mid]),
                     float(energy.albedo[mid]), dist.tail_fraction, wl[mid])
    spectrum = resolve_spectrum(source.spectrum if source.spectrum is not None else "D65")
    flat = values.T
    xyz = brdf_to_xyz(flat, sampling, spectrum)
    lum = brdf_luminance(flat, sampling, spectrum)
    peak_y = np.nanmax(xyz[..., 1]) if np.isfinite(xyz[..., 1]).any() else 1.0
    srgb = xyz_to_srgb(xyz / (peak_y if peak_y > 0 else 1.0), encode=True, clip=True)
    valid_w = w_pix > 0
    w2 = w_pix[valid_w] ** 2
    hv = h_lev[valid_w]
    hv = hv - float(np.sum(w2 * hv) / np.sum(w2))
    sigma = math.sqrt(float(np.sum(w2 * hv * hv) / np.sum(w2)))
    attrs = {
        "theta_i_rad": theta_i,
        "phi_i_rad": phi_i,
        "source_radius_m": float(source.radius_m),
        "source_distance_m": float(source.distance_m),
        "source_kernel": source.kernel,
        "source_solid_angle_sr": float(source.solid_angle_sr),
        "coherence_radius_550nm_m": float(source.coherence_radius(550e-9)),
        "material": mat.name,
        "model": "facet",
        "method": "geometric",
        "route": "geometric",
        "route_reason": route_reason,
        "route_limits": ROUTE_LIMITS,
        "shadowing": "Smith, height-correlated, Lambda from the measured slopes",
        "window": window,
        "pixel_pitch_x_m": surface.pitch_x_m,
        "pixel_pitch_y_m": surface.pitch_y_m,
        "patch_size_x_m": surface.size_m[0],
        "patch_size_y_m": surface.size_m[1],
        "illuminated_area_m2": surface.pitch_x_m * surface.pitch_y_m * float(np.sum(w_pix**2)),
        "height_rms_m": sigma,
        "facets": dist.n_facets,
        "rms_slope": dist.rms_slope,
        "slope_kde_bandwidth": [float(math.sqrt(dist.bandwidth[0, 0])),
                                float(math.sqrt(dist.bandwidth[1, 1]))],
        "slope_tail_fraction": dist.tail_fraction,
        "masking_loss_550nm": masking,
        "lit_fraction": energy.lit_fraction,
        "below_horizon_fraction": energy.below_horizon_fraction,
        "source_to_lobe_width": alpha / lobe_width,
        "source_blur": grid_info["source_blur"],
        "direction_supersampling": grid_info["supersampling"],
        "direction_grid_mode": grid_info.get("grid_mode", "point values"),
        "coherent_fraction_550nm": float(coherent[mid]),
        "surface_file": str(surface.source or ""),
        "surface_sha256": source_sha256(surface),
        "spectrum": str(getattr(spectrum, "name", "")),
        "scatterkit_version": __version__,
        "runtime_s": 0.0,
        "Conventions": "u = e_x (map columns), v = e_y (map rows); SI units",
    }
    attrs.update(_preprocessing_attrs(surface))
    shape, dims3, dims_img, coords, img_shape = dataset_layout(
        wl, u, v, ex, ey, gridded=directions is None)
    ds = xr.Dataset(
        {
            "brdf": (dims3, values.reshape(shape),
                     {"units": "1/sr",
                      "long_name": "BRDF, natural light, polarisation-blind (geometric optics)"}),
            "XYZ": ((*dims_img, "channel"), xyz.reshape((*img_shape, 3)),
                    {"units": "1", "long_name": "relative CIE 1931 XYZ (white Lambertian Y=1)"}),
            "sRGB": ((*dims_img, "channel"), srgb.reshape((*img_shape, 3)),
                     {"units": "1", "long_name": "encoded sRGB, brightest direction Y = 1"}),
            "brdf_rel_error": (dims3, np.full(shape, np.nan),
                               {"units": "1", "long_name": "estimated relative error of brdf",
                                "description": "not estimated by the geometric route: its error "
                                "is that of facet optics itself (see the route_limits "
                                "attribute), not of a numerical evaluation; NaN everywhere"}),
            "brdf_luminance": (dims_img, lum.reshape(img_shape),
                               {"units": "1/sr", "long_name": "luminance-weighted BRDF"}),
            "albedo": ("wavelength", energy.albedo,
                       {"units": "1", "long_name": "directional-hemispherical reflectance "
                        "(sum over the facets)"}),
            "albedo_specular": ("wavelength", specular,
                                {"units": "1", "long_name": "specular (coherent) reflectance "
                                 "F |<exp(-i gamma h)>|^2, included in albedo"}),
            # the wave route's white-furnace variables: the facet model has Fresnel at the
            # facet and Smith's factors already, nothing to correct (scatterkit.regime)
            **energy_variables({"white_albedo": np.full(wl.size, np.nan),
                                "energy_normalisation": np.ones(wl.size)}),
            "albedo_grid": ("wavelength", albedo_grid,
                            {"units": "1", "long_name": "hemispherical integral of the gridded "
                             "lobe (a check of the grid)"}),
            "albedo_unmasked": ("wavelength", energy.albedo_unmasked,
                                {"units": "1", "long_name": "albedo without masking of the "
                                 "reflected light (shadowing of the incident light kept)"}),
            "resolvable_fraction": ("wavelength", np.ones(wl.size),
                                    {"units": "1", "long_name": "fraction of the propagating "
                                     "directions computed"}),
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


def _regime_warnings(coherent: float, blur: float, grid: float, albedo: float, tail: float,
                     wl: float) -> None:
    if coherent > COHERENT_FRACTION_LIMIT:
        warnings.warn(
            f"{100 * coherent:.3g} % of the reflectance at {wl * 1e9:.0f} nm is coherent "
            "(specular): the surface is not rough enough for geometric optics, which spreads "
            "that part into the facet lobe instead of a mirror peak; the wave route (a finer "
            "pitch) is the physics here",
            ScatterkitWarning, stacklevel=3)
    if blur > SOURCE_BLUR_LIMIT:
        warnings.warn(
            f"the source's angular radius is {blur:.2g} of the lobe's width: the geometric "
            "route does not blur the lobe by the source's image, so the lobe is too sharp",
            ScatterkitWarning, stacklevel=3)
    if math.isfinite(grid) and albedo > 0 and abs(grid / albedo - 1.0) > 0.05 + tail:
        warnings.warn(
            f"the direction grid resolves the lobe poorly: its integral is {grid:.4g} against "
            f"the facets' albedo {albedo:.4g}; use a larger --resolution",
            ScatterkitWarning, stacklevel=3)


def _preprocessing_attrs(surface: HeightMap) -> dict[str, Any]:
    meta = surface.metadata
    out: dict[str, Any] = {}
    for key in ("despiked_points", "filled_points"):
        if key in meta:
            out[key] = int(meta[key])
    return out


def _wave_reason(ds: Any, method: str) -> str:
    up = int(ds.attrs.get("phase_upsampling", 1) or 1)
    pitch = max(float(ds.attrs.get("pixel_pitch_x_m", 0.0)),
                float(ds.attrs.get("pixel_pitch_y_m", 0.0)))
    wl = float(ds.wavelength.min())
    sampled = "samples" if up == 1 else f"samples (after {up}x upsampling)"
    return (f"wave optics (Eqs. 42-44, method {method!r}): the pitch ({pitch * 1e6:.3g} um, "
            f"{pitch / wl:.3g} wavelengths at {wl * 1e9:.0f} nm) {sampled} the phase of the "
            "reflected field")


def _fallback_reason(exc: SteepSurfaceError, surface: HeightMap) -> str:
    pitch = max(surface.pitch_m)
    return (f"the wave route cannot run: the phase of the reflected field changes by up to "
            f"{exc.phase_step_rad:.4g} rad between neighbouring samples (pitch "
            f"{pitch * 1e6:.3g} um), which needs {exc.upsampling_needed}x upsampling (at most "
            f"{exc.upsampling_max}x); {exc.n_steep} of {exc.n_steps} neighbour steps are too "
            "steep, so geometric optics, the limit for a pitch far above the wavelength")


def _mask_unsampled_steps(surface: HeightMap, gamma_max_per_m: float, window: str,
                          limit_points: int) -> tuple[HeightMap, int] | None:
    """The map with the points at both ends of every neighbour step whose phase
    :math:`\\gamma_{max}|\\Delta h|` exceeds pi/2 (after the wave route's levelling) marked not
    measured, or None if that takes more than ``limit_points`` points."""
    hm = surface
    total = 0
    step = (0.5 * math.pi) / gamma_max_per_m
    for _ in range(4):  # masking moves the weighted plane a little: repeat until clean
        w = window_2d(hm.shape, window) * hm.valid
        if not np.any(w > 0):
            return None
        h = level(hm, degree=1, weights=w**2).heights_m
        bad = np.zeros(h.shape, dtype=bool)
        with np.errstate(invalid="ignore"):
            for axis in (0, 1):
                if h.shape[axis] < 2:
                    continue
                d = np.abs(np.diff(h, axis=axis)) > step
                lo = [slice(None)] * 2
                hi = [slice(None)] * 2
                lo[axis], hi[axis] = slice(None, -1), slice(1, None)
                bad[tuple(lo)] |= d
                bad[tuple(hi)] |= d
        bad &= hm.valid
        if not bad.any():
            return hm, total
        total += int(bad.sum())
        if total > limit_points:
            return None
        hm = hm.with_heights(np.where(bad, np.nan, hm.heights_m))
    return None


def _upsampling_needed(surface: HeightMap, source: Any, kwargs: dict[str, Any]
                       ) -> tuple[np.ndarray, np.ndarray, int] | None:
    """(window times validity, plane-levelled heights in metres, the upsampling factor the wave
    route's phase sampling asks for: ceil(gamma_max |dh|_max / (pi/2))), or None for a map
    without weight or under 4 points a side. Shared by the route's two upsampling rules."""
    from .spectra import SpectralSampling

    window = kwargs.get("window", "hann")
    w = window_2d(surface.shape, window) * surface.valid
    if not np.any(w > 0) or min(surface.shape) < 4:
        return None
    h = level(surface, degree=1, weights=w**2).heights_m
    step = 0.0
    for axis in (0, 1):
        d = np.abs(np.diff(h, axis=axis))
        if np.isfinite(d).any():
            step = max(step, float(np.nanmax(d)))
    wl = np.asarray(SpectralSampling.coerce(kwargs.get("wavelengths")).wavelengths_m)
    gamma_max = 2 * math.pi / float(wl.min()) * (1.0 + math.cos(float(source.theta_i_rad)))
    return w, h, max(1, math.ceil(gamma_max * step / (0.5 * math.pi)))


def _heavy_upsampling(surface: HeightMap, source: Any, kwargs: dict[str, Any]
                      ) -> tuple[int, float] | None:
    """(factor, bytes of one padded FFT array) when the wave route would upsample the map and
    one complex64 FFT of the upsampled, zero-padded field exceeds WAVE_FFT_BYTES_LIMIT; None
    otherwise (no upsampling, a moderate one, or more than the engine allows, which raises)."""
    from . import _fft
    from .response import MAX_UPSAMPLED_POINTS

    found = _upsampling_needed(surface, source, kwargs)
    if found is None or found[2] <= 2:  # a phase step of at most pi needs no upsampling
        return None
    factor = found[2]
    rows, cols = surface.shape
    if rows * cols * factor**2 > MAX_UPSAMPLED_POINTS:
        return None
    nbytes = 8.0 * _fft.next_fast_len(2 * rows * factor) * _fft.next_fast_len(2 * cols * factor)
    return (factor, nbytes) if nbytes > WAVE_FFT_BYTES_LIMIT else None


def _rough_and_upsampled(surface: HeightMap, source: Any, kwargs: dict[str, Any]
                         ) -> tuple[int, float, float] | None:
    """(upsampling factor, coherent fraction at 550 nm, Rayleigh parameter) when the wave route
    would upsample the map by at least GEOMETRIC_UPSAMPLING_MIN and the surface is rough
    (coherent fraction :math:`|\\langle e^{-i\\gamma h}\\rangle_{w^2}|^2` at
    :math:`\\gamma = 2k\\cos\\theta_i`, 550 nm, below COHERENT_FRACTION_LIMIT); else None."""
    from .response import MAX_UPSAMPLED_POINTS

    found = _upsampling_needed(surface, source, kwargs)
    if found is None:
        return None
    w, h, factor = found
    cos_i = math.cos(float(source.theta_i_rad))
    rows, cols = surface.shape
    if factor < GEOMETRIC_UPSAMPLING_MIN or rows * cols * factor**2 > MAX_UPSAMPLED_POINTS:
        return None  # sampled well enough, or beyond the limit (SteepSurfaceError decides)
    w2 = np.where(surface.valid, w * w, 0.0)
    hv = np.where(surface.valid, h, 0.0)
    gamma = 4 * math.pi / 550e-9 * cos_i
    coherent = float(abs(np.sum(w2 * np.exp(-1j * gamma * hv)) / np.sum(w2)) ** 2)
    mean = float(np.sum(w2 * hv) / np.sum(w2))
    sigma = math.sqrt(float(np.sum(w2 * (hv - mean) ** 2) / np.sum(w2)))
    if coherent >= COHERENT_FRACTION_LIMIT:
        return None
    return factor, coherent, gamma * sigma


def masked_steps_plan(surface: HeightMap, source: Any, kwargs: dict[str, Any]
                      ) -> tuple[HeightMap, int, float] | None:
    """(map with the unsampleable steep points masked, their number, coherent fraction at
    550 nm) when the wave route may run on ``surface`` with those points masked; None if the
    surface is rough (the geometric route is then the physics), has no such step, or has more
    of them than STEP_MASK_FRACTION x rtol of its measured points. Used by the route and by
    the work estimate (:mod:`scatterkit.workload`), which must size the same map."""
    from .spectra import SpectralSampling

    window = kwargs.get("window", "hann")
    theta_i = float(source.theta_i_rad)
    w = window_2d(surface.shape, window) * surface.valid
    if not np.any(w > 0):
        return None
    lev = level(surface, degree=1, weights=w**2).heights_m
    coherent = float(_coherent_fraction(lev, w**2, np.array([4 * math.pi * math.cos(theta_i)
                                                                / 550e-9]))[0])
    if coherent <= COHERENT_FRACTION_LIMIT:
        return None
    wl = np.asarray(SpectralSampling.coerce(kwargs.get("wavelengths")).wavelengths_m)
    gamma_max = 2 * math.pi / float(wl.min()) * (1.0 + math.cos(theta_i))
    rtol = float(kwargs.get("rtol", 0.01))
    limit = int(STEP_MASK_FRACTION * rtol * surface.valid.sum())
    masked = _mask_unsampled_steps(surface, gamma_max, window, limit)
    if masked is None or masked[1] == 0:
        return None
    return masked[0], masked[1], coherent


def _wave_with_masked_steps(brdf_fn: Any, surface: HeightMap, source: Any, method: str,
                            kwargs: dict[str, Any], instead: str = "") -> Any:
    """The wave route on a smooth map whose only obstacle is a few steps the pitch cannot
    sample (pits, scratches, residual spikes), with the points at those steps masked: None
    where :func:`masked_steps_plan` says it does not apply (their scatter, which the result
    lacks, is bounded by STEP_MASK_FRACTION x rtol of the albedo)."""
    plan = masked_steps_plan(surface, source, kwargs)
    if plan is None:
        return None
    hm, n, coherent = plan
    rtol = float(kwargs.get("rtol", 0.01))
    try:
        ds = brdf_fn(hm, source, method=method, response=None, **kwargs)
    except SteepSurfaceError:
        return None
    frac = n / int(surface.valid.sum())
    reason = (f"wave optics on a smooth surface ({100 * coherent:.3g} % coherent at 550 nm) "
              f"whose pitch cannot sample {n} points at steep steps ({100 * frac:.3g} % of the "
              f"measured points, below {100 * STEP_MASK_FRACTION * rtol:.3g} % = rtol/10): "
              f"they are masked{instead}, and their scatter (at most that fraction of the "
              f"albedo) is absent; {_wave_reason(ds, method)}")
    warnings.warn(f"the pitch cannot sample {n} points at steep steps ({100 * frac:.3g} % of "
                  "the map): masked, and the wave route run on the rest of this smooth "
                  "surface", ScatterkitWarning, stacklevel=4)
    ds.attrs["route"] = "wave"
    ds.attrs["route_reason"] = reason
    ds.attrs["masked_steep_points"] = n
    ds.attrs.update(_preprocessing_attrs(surface))
    return ds


def route(brdf_fn: Any, surface: Any, source: Any, *, method: str, response: Any,
          **kwargs: Any) -> Any:
    """Choose the route of :func:`scatterkit.brdf`: called by its first lines.

    ``method="geometric"`` computes this module's BRDF. For the wave methods (``"levels"``,
    ``"exact"``) without a precomputed response, the wave route is run (``brdf_fn`` called
    again, this hook then stepping aside). If it raises :class:`SteepSurfaceError` (the map
    cannot sample the reflected field):

    * a smooth surface (coherent fraction above COHERENT_FRACTION_LIMIT at 550 nm) whose steps
      of phase above pi/2 involve at most ``STEP_MASK_FRACTION * rtol`` of its measured points
      keeps the wave route with those points masked (``masked_steep_points``);
    * otherwise the geometric route is taken.

    The same masking replaces the wave route's spline upsampling, before it starts, where that
    upsampling would make FFT arrays above WAVE_FFT_BYTES_LIMIT (several GB in all: the whole
    map refined for a few pits) on a smooth surface with such few steep points.

    Either way with a ScatterkitWarning and the reason in ``route_reason``. Returns ``None``
    where :func:`scatterkit.brdf` is to continue with its own body.
    """
    geometric_kw = {k: kwargs[k] for k in ("material", "wavelengths", "resolution",
                                           "directions", "window") if k in kwargs}
    if method == "geometric":
        if response is not None:
            raise ScatterkitValueError("method 'geometric' does not use a precomputed response")
        return brdf(surface, source, **geometric_kw)
    if _IN_WAVE_ROUTE.get() or response is not None:
        return None
    if not isinstance(surface, HeightMap):
        from scatterkit.data_formats import read

        surface = read(surface)
    rough = _rough_and_upsampled(surface, source, kwargs)
    if rough is not None:
        # -- issue 13 (speed): a rough map the wave route could only sample by inventing most
        # of its heights goes to geometric optics, its physics there
        factor, coherent, rayleigh = rough
        reason = (f"the wave route would need {factor}x spline upsampling (at least "
                  f"{GEOMETRIC_UPSAMPLING_MIN}x: most of the field's samples made of "
                  f"interpolated heights) on a rough surface (Rayleigh parameter 2 k sigma "
                  f"cos(theta_i) = {rayleigh:.3g} at 550 nm, coherent fraction {coherent:.2g}), "
                  "so geometric optics, the limit of the wave physics there")
        warnings.warn(f"{reason} (route: geometric optics; --method geometric asks for it)",
                      ScatterkitWarning, stacklevel=3)
        return brdf(surface, source, route_reason=reason, **geometric_kw)
    token = _IN_WAVE_ROUTE.set(True)
    try:
        heavy = _heavy_upsampling(surface, source, kwargs)
        if heavy is not None:  # a smooth map upsampled for a few steep points: mask them
            ds = _wave_with_masked_steps(
                brdf_fn, surface, source, method, kwargs,
                instead=f" instead of upsampling the whole map {heavy[0]}x (FFTs of "
                        f"{heavy[1] / 1e9:.2g} GB per array)")
            if ds is not None:
                return ds
        ds = brdf_fn(surface, source, method=method, response=None, **kwargs)
    except SteepSurfaceError as exc:
        # a smooth surface with a few unsampleable steps stays in the wave route, masked
        ds = _wave_with_masked_steps(brdf_fn, surface, source, method, kwargs)
        if ds is not None:
            return ds
        reason = _fallback_reason(exc, surface)
        warnings.warn(f"{reason} (route: geometric optics; --method geometric asks for it)",
                      ScatterkitWarning, stacklevel=3)
        return brdf(surface, source, route_reason=reason, **geometric_kw)
    finally:
        _IN_WAVE_ROUTE.reset(token)
    ds.attrs["route"] = "wave"
    ds.attrs["route_reason"] = _wave_reason(ds, method)
    ds.attrs.update(_preprocessing_attrs(surface))
    return ds


def route_summary(ds: Any) -> str:
    """Lines for the command line: which route, why, and (geometric) its energy and limits."""
    lines = [f"route: {ds.attrs.get('route', 'wave')}: {ds.attrs.get('route_reason', '')}"]
    if "despiked_points" in ds.attrs:
        lines.append(f"despike: {ds.attrs['despiked_points']} points removed")
    if "masked_steep_points" in ds.attrs:
        lines.append(f"masked: {ds.attrs['masked_steep_points']} points at steps the pitch "
                     "cannot sample (their scatter is absent)")
    if ds.attrs.get("route") == "geometric":
        a = ds.attrs
        lines.append(
            f"facets {a['facets']}, rms slope {a['rms_slope']:.4g}; masking loss at 550 nm "
            f"{100 * a['masking_loss_550nm']:.2f} %, mirror below the horizon "
            f"{100 * a['below_horizon_fraction']:.2f} % (lost: single scattering)")
        wl = ds.wavelength.values
        mid = int(np.argmin(np.abs(wl - 550e-9)))
        lines.append(
            f"grid integral {float(ds.albedo_grid[mid]):.4f} vs facet albedo "
            f"{float(ds.albedo[mid]):.4f}; coherent part {100 * a['coherent_fraction_550nm']:.3g}"
            f" %; source radius / lobe width {a['source_to_lobe_width']:.3g}")
        lines.append(f"limits: {a['route_limits']}")
    return "\n".join(lines)
