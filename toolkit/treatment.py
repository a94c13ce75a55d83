"""Polarisation and obliquity treatments by roughness regime: Church, Kirchhoff, and their bridge.

The phase-screen methods (flatland, and the 2-D engine of Steinberg & Yan 2021, Eq. 42) write the
BRDF as an angular factor times the phase-screen spectrum :math:`S_\\gamma` of the windowed
surface. Which angular factor is right depends on the regime (physics reference Sec. 11):

``"church"``
    Church's first-order (Rayleigh–Rice) factor :math:`C\\bar Q` (App. D): exact for
    small heights (:math:`\\gamma\\sigma\\ll1`, any slope below about 0.3), wrong for tilted
    facets of a rough surface.
``"kirchhoff"``
    The tangent-plane factor: Fresnel reflection at the specular facet (the half vector) with the
    geometric factor :math:`|\\mathbf q|^4/(4k^2q_z^2\\cos\\theta_i\\cos\\theta_o)`, times Smith's
    shadowing-masking for the surface's own slope distribution: right where the surface is
    locally flat on the scale of the wavelength (:math:`k\\ell\\gtrsim6`), wrong for wide-angle
    first-order (Bragg) scattering from small heights.
``"auto"`` (default)
    The bridge: the phase-screen spectrum is split into its first-order part and the rest,
    :math:`S=I_1+(S-I_1)`, with :math:`I_1=e^{-g}\\gamma^2S_h` (:math:`S_h` the spectrum of the
    windowed heights, :math:`g=\\gamma^2\\sigma^2`, the window-weighted rms height
    :math:`\\sigma`); the first-order part takes Church's factor, the rest is shared between
    the two factors by the Rayleigh parameter, a fraction :math:`w_K=1-e^{-g}` to Kirchhoff's:

    .. math:: F\\,S\\;\\to\\;F_C\\min(I_1,S)+[(1-w_K)F_C+w_KF_KG]\\max(S-I_1,0).

    For a Gaussian surface :math:`\\langle|T|^2\\rangle=e^{-g}\\sum_n\\frac{g^n}{n!}P_n` and
    :math:`I_1` is exactly its :math:`n=1` term: single Bragg scattering keeps the first-order
    factor that is exact for it. The rest holds the low orders (double Bragg, which dominates
    the far tails of a smooth surface and is no facet reflection) when :math:`g\\ll1` and the
    many-order facet scattering when :math:`g\\gg1`, hence the weight. Smooth surfaces
    (:math:`g\\to0`) reduce to Rayleigh–Rice, rough ones (:math:`e^{-g}\\to0`) to Kirchhoff
    with shadowing. Measured against the exact solver in ``docs/regime-map.md``.

Everything here broadcasts: factors may be scalars, arrays over directions, or Mueller matrices
(``matrix=True``: trailing (4, 4) axes); the 3-D factors are in :mod:`scatterkit.polarization`
(:func:`~scatterkit.polarization.church_factor_mueller`,
:func:`~scatterkit.polarization.kirchhoff_factor_mueller`), the in-plane (flatland) ones here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import ScatterkitValueError
from .polarization import (
    church_q,
    fresnel_coefficients,
    kirchhoff_geometric_factor,
    obliquity_c,
    shadowing_masking,
    smith_lambda,
)

__all__ = [
    "COMPENSATION_RANGE",
    "POLARIZATION_STATES",
    "TREATMENTS",
    "SurfaceShadowing",
    "check_treatment",
    "combine",
    "energy_compensation",
    "factors_3d",
    "first_order_part",
    "first_order_weight",
    "in_plane_factors",
    "in_plane_shadowing",
    "kirchhoff_weight",
    "outgoing_angles",
    "window_height_statistics",
]

#: Treatments (colour-science ``*_METHODS`` pattern): see the module notes.
TREATMENTS = ("auto", "church", "kirchhoff")
#: Incident polarisation states of the flatland factors (natural: the mean of s and p).
POLARIZATION_STATES = ("s", "p", "natural")


def check_treatment(treatment: str) -> None:
    """Raise one clear error naming the valid treatments when ``treatment`` is not one."""
    _check(treatment)


def _check(treatment: str, state: str | None = None) -> None:
    if treatment not in TREATMENTS:
        raise ScatterkitValueError(
            f"unknown polarisation treatment {treatment!r}; expected one of "
            f"{', '.join(TREATMENTS)}")
    if state is not None and state not in POLARIZATION_STATES:
        raise ScatterkitValueError(
            f"unknown polarisation state {state!r}; expected one of {POLARIZATION_STATES}")


def in_plane_factors(theta_i_rad: Any, theta_o_rad: Any, eps: Any,
                     state: str = "s") -> tuple[np.ndarray, np.ndarray]:
    """Church and Kirchhoff factors in the plane of incidence (flatland, signed angles).

    Parameters
    ----------
    theta_i_rad : array_like of float
        Incidence angle in [0, pi/2) rad (source on the +x side).
    theta_o_rad : array_like of float
        Signed outgoing angle in (-pi/2, pi/2) rad; specular at ``-theta_i``; negative angles
        are the forward half-plane (azimuth 0), positive the backward one (azimuth pi).
    eps : array_like of complex
        Relative permittivity (``inf``: perfect conductor). All inputs broadcast.
    state : {"s", "p", "natural"}
        Incident polarisation (s and p do not mix in the plane of incidence).

    Returns
    -------
    church, kirchhoff : ndarray of float
        :math:`C|q_{ss}|^2` (or :math:`|q_{pp}|^2`) and :math:`K|r_{s,p}(\\theta_d)|^2`,
        :math:`\\theta_d=|\\theta_i-\\theta_o|/2`; both :math:`|r|^2` at specular.
    """
    _check("auto", state)
    ti = np.asarray(theta_i_rad, dtype=np.float64)
    to = np.asarray(theta_o_rad, dtype=np.float64)
    ato = np.abs(to)
    phi = np.where(to > 0, np.pi, 0.0)
    q = church_q(ti, ato, phi, eps)
    c = obliquity_c(ti, ato)
    kgeo = kirchhoff_geometric_factor(ti, ato, phi)
    rs, rp = fresnel_coefficients(0.5 * np.abs(ti - to), eps)
    fc_s, fc_p = c * np.abs(q[..., 0, 0]) ** 2, c * np.abs(q[..., 1, 1]) ** 2
    fk_s, fk_p = kgeo * np.abs(rs) ** 2, kgeo * np.abs(rp) ** 2
    if state == "s":
        return fc_s, fk_s
    if state == "p":
        return fc_p, fk_p
    return 0.5 * (fc_s + fc_p), 0.5 * (fk_s + fk_p)


def in_plane_shadowing(theta_i_rad: Any, theta_o_rad: Any, slopes: Any,
                       weights: Any = None) -> np.ndarray:
    """Smith shadowing-masking of a profile for in-plane directions (signed angles).

    The source is on the +x side, so the incident direction is shadowed by slopes rising
    towards +x (:math:`m=h'`); a viewer at :math:`\\theta_o>0` by the same slopes, one at
    :math:`\\theta_o<0` by :math:`-h'`. Same side: fully correlated, :math:`G=1/(1+\\max)`;
    opposite sides: :math:`G=1/(1+\\Lambda_i+\\Lambda_o)` (:func:`~scatterkit.polarization.
    shadowing_masking`), with :math:`\\Lambda` from the profile's own (weighted) slopes.

    Returns
    -------
    ndarray of float
        Broadcast shape of the angles, values in (0, 1].
    """
    ti = np.asarray(theta_i_rad, dtype=np.float64)
    to = np.asarray(theta_o_rad, dtype=np.float64)
    m = np.asarray(slopes, dtype=np.float64)
    with np.errstate(divide="ignore"):
        mu_i = 1.0 / np.tan(ti)
        mu_o = 1.0 / np.tan(np.abs(to))
    lam_i = smith_lambda(mu_i, m, weights)
    lam_o = np.where(to > 0, smith_lambda(mu_o, m, weights), smith_lambda(mu_o, -m, weights))
    return shadowing_masking(lam_i, lam_o, np.where(to > 0, 0.0, 1.0))


def window_height_statistics(heights: np.ndarray, window: np.ndarray) -> tuple[float, float]:
    """Window-weighted mean height (weights :math:`w`) and rms height (weights :math:`w^2`).

    The mean makes the first-order spectrum free of the window's own specular peak; the rms
    (over the illuminated intensity) sets the Rayleigh parameter :math:`g=\\gamma^2\\sigma^2`.
    Units of ``heights``.
    """
    h = np.asarray(heights, dtype=np.float64)
    w = np.asarray(window, dtype=np.float64)
    mean = float(np.sum(w * h) / np.sum(w))
    rms = float(np.sqrt(np.sum(w * w * (h - mean) ** 2) / np.sum(w * w)))
    return mean, rms


def first_order_weight(gamma: Any, sigma: float) -> np.ndarray:
    """:math:`\\gamma^2e^{-\\gamma^2\\sigma^2}`: the factor taking the height spectrum to the
    first-order part :math:`I_1` of the phase-screen spectrum (units of gamma squared)."""
    g = np.asarray(gamma, dtype=np.float64)
    return g * g * np.exp(-(g * sigma) ** 2)


def kirchhoff_weight(gamma: Any, sigma: float) -> np.ndarray:
    """:math:`w_K=1-e^{-\\gamma^2\\sigma^2}`: the Kirchhoff share of the non-first-order part."""
    g = np.asarray(gamma, dtype=np.float64)
    return -np.expm1(-((g * sigma) ** 2))


def combine(treatment: str, total: Any, first: Any, church: Any, kirchhoff: Any,
            shadowing: Any = 1.0, *, weight: Any = 1.0, matrix: bool = False) -> np.ndarray:
    """Angular factor times phase-screen spectrum for a treatment.

    Parameters
    ----------
    treatment : {"auto", "church", "kirchhoff"}
    total : array_like of float
        Phase-screen spectrum :math:`S` (any shape, e.g. (wavelength, direction)).
    first : array_like of float or None
        Its first-order part :math:`I_1=e^{-g}\\gamma^2S_h` (needed for ``"auto"``).
    church, kirchhoff : array_like of float
        The two angular factors, broadcastable with ``total`` (or, with ``matrix=True``,
        with trailing (4, 4) Mueller axes).
    shadowing : array_like of float
        Smith factor applied to the Kirchhoff part.
    weight : array_like of float
        Kirchhoff share :math:`w_K` of the non-first-order part (``"auto"``;
        :func:`kirchhoff_weight`).

    Returns
    -------
    ndarray of float
        ``church * S``, ``kirchhoff * G * S``, or
        ``church * min(I1, S) + (church (1 - w) + kirchhoff G w) * max(S - I1, 0)``.
    """
    _check(treatment)
    s = np.clip(np.asarray(total, dtype=np.float64), 0.0, None)
    g = np.asarray(shadowing, dtype=np.float64)
    if matrix:
        s = s[..., None, None]
        g = g[..., None, None] if g.ndim else g
    if treatment == "church":
        return church * s
    if treatment == "kirchhoff":
        return kirchhoff * g * s
    if first is None:
        raise ScatterkitValueError("the 'auto' treatment needs the first-order spectrum")
    i1 = np.clip(np.asarray(first, dtype=np.float64), 0.0, None)
    wk = np.asarray(weight, dtype=np.float64)
    if matrix:
        i1 = i1[..., None, None]
        wk = wk[..., None, None] if wk.ndim else wk
    rest = np.maximum(s - i1, 0.0)
    return church * (np.minimum(i1, s) + (1.0 - wk) * rest) + kirchhoff * g * wk * rest


def first_order_part(treatment: str, total: Any, first: Any, church: Any) -> np.ndarray:
    """The first-order part :math:`F_C\\min(I_1,S)` of :func:`combine`'s result (0 unless
    ``"auto"``): the part the energy compensation leaves as it is."""
    s = np.clip(np.asarray(total, dtype=np.float64), 0.0, None)
    if treatment != "auto" or first is None:
        return np.zeros_like(s)
    return church * np.minimum(np.clip(np.asarray(first, dtype=np.float64), 0.0, None), s)


# -- the 2-D engine: factors per direction of the hemisphere -----------------------------------
#: Bounds of the energy compensation factor :math:`\nu` (the flatland engine's, issue 15).
COMPENSATION_RANGE = (0.5, 2.0)


def outgoing_angles(ex: Any, ey: Any, u_hat: Any, v_hat: Any) -> tuple[np.ndarray, np.ndarray]:
    """Polar angle and azimuth (from the forward plane of incidence) of outgoing directions.

    Parameters
    ----------
    ex, ey : array_like of float
        Direction cosines in the map frame.
    u_hat, v_hat : (2,) array_like of float
        Forward (away from the source) and transverse unit vectors of the plane of incidence
        in the map frame (:func:`scatterkit.lobe.grid._frame`).

    Returns
    -------
    theta_o, phi_o : ndarray of float
        Radians; :math:`\\phi_o=0` forward, :math:`\\pi` towards the source.
    """
    ex = np.asarray(ex, dtype=np.float64)
    ey = np.asarray(ey, dtype=np.float64)
    ez = np.sqrt(np.clip(1.0 - ex * ex - ey * ey, 0.0, None))
    theta_o = np.arccos(np.clip(ez, -1.0, 1.0))
    phi_o = np.arctan2(ex * v_hat[0] + ey * v_hat[1], ex * u_hat[0] + ey * u_hat[1])
    return theta_o, phi_o


def factors_3d(theta_i_rad: Any, theta_o_rad: Any, phi_o_rad: Any,
               eps: Any) -> tuple[np.ndarray, np.ndarray]:
    """Natural-light Church and Kirchhoff factors of the 2-D engine (no shadowing).

    The 3-D counterpart of :func:`in_plane_factors`: Church's :math:`C\\bar Q`
    (:func:`~scatterkit.polarization.church_factor`) and the tangent-plane
    :math:`K R(\\theta_d)` (:func:`~scatterkit.polarization.kirchhoff_factor`: Fresnel at the
    half-vector facet times the normalised geometric factor), which multiply
    :math:`S_\\gamma/(\\lambda^2A_w)`. Both equal :math:`R(\\theta_i)` at specular; in the plane
    of incidence (:math:`\\phi_o\\in\\{0,\\pi\\}`) they are the mean of the s and p factors of
    :func:`in_plane_factors`. Their Mueller forms are
    :func:`~scatterkit.polarization.church_factor_mueller` and
    :func:`~scatterkit.polarization.kirchhoff_factor_mueller`. Angles in radians, broadcast.
    """
    from .polarization import church_factor, kirchhoff_factor

    return (church_factor(theta_i_rad, theta_o_rad, phi_o_rad, eps),
            kirchhoff_factor(theta_i_rad, theta_o_rad, phi_o_rad, eps))


def _tail_means(m: np.ndarray, w: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """:math:`\\mathbb E_w[(m-\\mu)_+]` for sampled slopes at thresholds ``mu`` (>= 0)."""
    order = np.argsort(m)
    m, w = m[order], w[order] / w.sum()
    t0 = np.concatenate([np.cumsum(w[::-1])[::-1], [0.0]])
    t1 = np.concatenate([np.cumsum((w * m)[::-1])[::-1], [0.0]])
    j = np.searchsorted(m, mu, side="right")
    with np.errstate(invalid="ignore"):
        out = t1[j] - np.where(np.isfinite(mu), mu, 0.0) * t0[j]
    return np.where(np.isfinite(mu), np.clip(out, 0.0, None), 0.0)


class SurfaceShadowing:
    """Smith shadowing-masking of a 2-D height map from its own (window-weighted) slopes.

    For a direction with polar angle :math:`\\theta` and horizontal azimuth :math:`\\psi`
    (map frame, towards the source or the viewer), :math:`\\Lambda=\\mathbb E[(m-\\mu)_+]/\\mu`
    with :math:`\\mu=\\cot\\theta` and :math:`m=\\nabla h\\cdot(\\cos\\psi,\\sin\\psi)` the slope
    rising towards the direction (:func:`~scatterkit.polarization.smith_lambda`, no Gaussian
    assumption). :math:`\\mathbb E[(m-\\mu)_+]` is tabulated once on ``n_azimuth`` azimuths
    (starting at ``azimuth0_rad``, the source's, so that the plane of incidence lies on nodes)
    times ``n_theta + 1`` polar angles uniform over [0, pi/2] and interpolated bilinearly
    (in-plane: linearly in theta only; measured against the exact sum in
    ``tests/test_lobe_treatment.py``). The bidirectional factor is
    :func:`~scatterkit.polarization.shadowing_masking` with the azimuthal correlation of
    van Ginneken et al. (:func:`~scatterkit.polarization.azimuthal_correlation`: 0 on the
    source's side of the plane of incidence, 0.93 opposite it; flatland's 1-D rule uses 1).

    Parameters
    ----------
    heights_m : (rows, cols) ndarray of float
        Heights, metres (rows along y).
    weights : (rows, cols) ndarray of float
        Window times validity mask; samples whose 4-neighbourhood is not all measured are left
        out (their finite differences would straddle a gap); slopes are weighted by
        ``weights**2`` (the illuminated intensity).
    pitch_x_m, pitch_y_m : float
        Sample spacing, metres.
    azimuth0_rad : float
        First tabulated azimuth (the source's, map frame).
    n_azimuth, n_theta : int
        Table size (72 azimuths: 5 degrees; 2048 polar steps).
    max_samples : int
        At most this many slope samples (a fixed-seed random subset beyond it: the table's
        cost, 72 sorts, stays below a second for any map).
    """

    def __init__(self, heights_m: np.ndarray, weights: np.ndarray, pitch_x_m: float,
                 pitch_y_m: float, *, azimuth0_rad: float = 0.0, n_azimuth: int = 72,
                 n_theta: int = 2048, max_samples: int = 2**16) -> None:
        h = np.asarray(heights_m, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64)
        if h.ndim != 2 or h.shape != w.shape or min(h.shape) < 2:
            raise ScatterkitValueError(
                "shadowing needs a 2-D height map and weights of the same shape, at least 2x2")
        gy, gx = np.gradient(h, float(pitch_y_m), float(pitch_x_m))
        ok = w > 0
        inner = ok.copy()
        inner[1:, :] &= ok[:-1, :]
        inner[:-1, :] &= ok[1:, :]
        inner[:, 1:] &= ok[:, :-1]
        inner[:, :-1] &= ok[:, 1:]
        idx = np.flatnonzero(inner)
        if idx.size == 0:
            # a patch a few points across whose window leaves no weighted point with weighted
            # neighbours (a Hann window is zero on the border): the weighted points' own
            # gradients (one-sided at the border, from the window's zero-weight neighbours)
            idx = np.flatnonzero(ok)
        if idx.size == 0:
            raise ScatterkitValueError("shadowing: no point with non-zero weight")
        if idx.size > max_samples:
            idx = np.sort(np.random.default_rng(0).choice(idx, max_samples, replace=False))
        sx, sy, sw = gx.ravel()[idx], gy.ravel()[idx], (w * w).ravel()[idx]
        self.azimuth0_rad = float(azimuth0_rad)
        self.n_azimuth = int(n_azimuth)
        self.d_theta = 0.5 * np.pi / int(n_theta)
        theta = np.arange(int(n_theta) + 1) * self.d_theta
        with np.errstate(divide="ignore"):
            mu = np.where(theta > 0, 1.0 / np.tan(theta), np.inf)
        mu[-1] = 0.0  # grazing: cot(pi/2) exactly
        psi = self.azimuth0_rad + 2.0 * np.pi * np.arange(self.n_azimuth) / self.n_azimuth
        table = np.stack([_tail_means(np.cos(p) * sx + np.sin(p) * sy, sw, mu) for p in psi])
        self.table = np.concatenate([table, table[:1]])  # periodic in azimuth
        self.samples = int(idx.size)

    def lam(self, theta_rad: Any, psi_rad: Any) -> np.ndarray:
        """Smith's :math:`\\Lambda` of directions (polar angle, horizontal azimuth), >= 0."""
        th = np.clip(np.asarray(theta_rad, dtype=np.float64), 0.0, 0.5 * np.pi)
        ps = np.asarray(psi_rad, dtype=np.float64)
        th, ps = np.broadcast_arrays(th, ps)
        a = np.mod(ps - self.azimuth0_rad, 2.0 * np.pi) * (self.n_azimuth / (2.0 * np.pi))
        ja = np.minimum(np.floor(a).astype(np.int64), self.n_azimuth - 1)
        ta = a - ja
        b = th / self.d_theta
        jb = np.minimum(np.floor(b).astype(np.int64), self.table.shape[1] - 2)
        tb = b - jb
        t = self.table
        tail = ((1 - ta) * ((1 - tb) * t[ja, jb] + tb * t[ja, jb + 1])
                + ta * ((1 - tb) * t[ja + 1, jb] + tb * t[ja + 1, jb + 1]))
        cot = np.cos(th) / np.maximum(np.sin(th), 1e-300)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(th > 0, tail / cot, 0.0)
        return np.where(np.isfinite(out), out, np.inf)

    def factor(self, theta_i_rad: float, phi_i_rad: float, ex: Any, ey: Any) -> np.ndarray:
        """Bidirectional :math:`G` for the source at (theta_i, phi_i) (azimuth towards it, map
        frame) and outgoing direction cosines ``(ex, ey)``; values in [0, 1]."""
        from .polarization import azimuthal_correlation, shadowing_masking

        ex = np.asarray(ex, dtype=np.float64)
        ey = np.asarray(ey, dtype=np.float64)
        theta_o = np.arcsin(np.clip(np.sqrt(ex * ex + ey * ey), 0.0, 1.0))
        psi_o = np.arctan2(ey, ex)
        lam_i = self.lam(float(theta_i_rad), float(phi_i_rad))
        lam_o = self.lam(theta_o, psi_o)
        dphi = np.abs(np.angle(np.exp(1j * (psi_o - float(phi_i_rad)))))
        return shadowing_masking(lam_i, lam_o, azimuthal_correlation(dphi))


def energy_compensation(first_albedo_pec: Any, rest_albedo_pec: Any,
                        rest_albedo_material: Any) -> dict[str, np.ndarray]:
    """Energy compensation of the non-first-order part of a lobe, per wavelength (white furnace).

    The flatland engine's rule (:func:`scatterkit.flatland.flatland_brdf`,
    ``multiple_scattering=True``) for the 2-D engine: with the perfect conductor's first-order
    albedo :math:`A_1` and the albedo :math:`E` of the rest of its lobe,
    :math:`\\nu=(1-A_1)/E` (clipped to :data:`COMPENSATION_RANGE`); with the material's rest
    :math:`E_F`, :math:`\\bar F=E_F/E`. The rest is multiplied by :math:`\\nu` where
    :math:`\\nu\\le1` (second-order energy balance of specular and diffuse light) and by
    :math:`1+(\\nu-1)\\bar F` where :math:`\\nu>1` (light that shadowing or facets aimed below
    the horizon took out of single scattering, back after one more reflection). A perfect
    conductor then keeps its energy exactly (inside the clip range).

    Returns
    -------
    dict
        ``nu``, ``mean_reflectance``, ``white_albedo`` (:math:`A_1+E`), ``factor`` (1 and NaN
        diagnostics where an albedo is not finite).
    """
    a1 = np.asarray(first_albedo_pec, dtype=np.float64)
    e = np.asarray(rest_albedo_pec, dtype=np.float64)
    ef = np.asarray(rest_albedo_material, dtype=np.float64)
    ok = np.isfinite(a1) & np.isfinite(e) & np.isfinite(ef) & (e > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        nu = np.where(ok, np.clip((1.0 - a1) / np.where(ok, e, 1.0), *COMPENSATION_RANGE),
                      np.nan)
        fbar = np.where(ok, ef / np.where(ok, e, 1.0), np.nan)
    factor = np.where(ok, np.where(nu <= 1.0, nu, 1.0 + (nu - 1.0) * fbar), 1.0)
    return {"nu": nu, "mean_reflectance": fbar, "white_albedo": a1 + e, "factor": factor}
