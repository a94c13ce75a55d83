"""Facet BRDF and energy (Kirchhoff tangent plane, stationary phase); Beckmann closed forms."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ScatterkitValueError
from .limits import ALBEDO_CHUNK
from .slopes import SlopeDistribution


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
    from ..polarization import fresnel_reflectance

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

    from ..lobe import direction_grid
    from ..polarization import fresnel_reflectance
    from ..source import angular_kernel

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
    from ..polarization import fresnel_reflectance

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
    from ..polarization import fresnel_reflectance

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
