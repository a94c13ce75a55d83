"""The forward model of the fit: BRDF at measured directions as a function of rho/s.

Forward model (physics.md Secs. 5.3, 5.5 and 9.4; Steinberg & Yan 2021, Eq. 44). For each
measured direction :math:`\\hat e_j` and wavelength :math:`\\lambda_l` everything that does not
depend on the source is computed once: the autocorrelation :math:`\\mathcal A_\\gamma` at the
direction's :math:`\\gamma = k(\\cos\\theta_i+\\cos\\theta_o)` (cubic Lagrange interpolation over
the :math:`\\gamma` levels of :class:`~scatterkit.response.FrequencyResponse`, stencil
:math:`j_1-1..j_1+2`, as in the BRDF engine), the phase :math:`e^{-i\\mathbf G_0\\cdot\\mathbf d}`
with :math:`\\mathbf G_0 = k(\\hat e_\\perp+\\Omega'_\\perp)` evaluated at the direction itself
(no grid, no interpolation between directions), and the obliquity factor
:math:`C\\bar Q/(\\lambda^2A_w)`. Summing over the lags by their radius seen from the source,
:math:`r = |\\Omega'\\times\\mathbf d|`, gives the radial profile

.. math::

    F_{jl}(r_b) = \\frac{C\\bar Q}{\\lambda_l^2A_w}\\sum_{\\mathbf d} c_{\\mathbf d}\\,
    \\Lambda_b(|\\Omega'\\times\\mathbf d|)\\,\\hat w_j(\\mathbf d)\\,
    \\mathrm{Re}[\\mathcal A_\\gamma(\\mathbf d)e^{-i\\mathbf G_0\\cdot\\mathbf d}],

where :math:`c_{\\mathbf d}` is 2 for the lags whose conjugate mirror is not stored in the
half-plane and 1 otherwise, :math:`\\Lambda_b` the linear hat of radial node :math:`b`, and
:math:`\\hat w_j` the detector aperture (below; 1 for a point detector). The BRDF of a source
with :math:`u = \\rho/s` is the dot product :math:`f_{jl}(u) = \\sum_b F_{jl}(r_b)\\,\\mu(k_l u
r_b)`; a band reads :math:`m_j = \\sum_l w_l f_{jl}`.

Detector aperture. A detector accepting a cone of half-angle :math:`a` about
:math:`\\hat e_j` reports the flux over :math:`E\\,\\Omega\\cos\\theta_j`; since
:math:`\\cos\\theta\\,d\\Omega = d^2e_\\perp`, that is the mean of :math:`f` over the cone's
projection on the direction-cosine plane, an ellipse of semi-axes :math:`a\\cos\\theta_j`
(radial) and :math:`a` (azimuthal). With :math:`\\gamma` and the obliquity frozen at the centre
(their variation across the aperture averages out to second order in :math:`a`), the mean of
:math:`S(\\mathbf G_0)` over the ellipse is the transform of :math:`\\mathcal A\\mu\\hat w_j`
with :math:`\\hat w_j(\\mathbf d) = 2J_1(\\zeta)/\\zeta`,
:math:`\\zeta = k a\\sqrt{(\\cos\\theta_j d_\\rho)^2 + d_\\phi^2}` (lag components along and
across the direction's azimuth): exact for the mean, and no quadrature over the aperture.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from scatterkit.errors import ScatterkitValueError, ScatterkitWarning

from ._kernels import airy_table, ball_coherence_on_nodes, project_profiles
from .data import MeasuredLobe

__all__ = [
    "MAX_PROFILE_BYTES",
    "MODEL_TOLERANCE",
    "ForwardModel",
    "check_against_exact",
    "model_error",
    "radial_profiles",
    "tune_tiers",
]

#: Largest discretisation error of the forward model that :func:`fit` accepts, as the norm
#: ||delta m / sigma|| over the points of a data set at the best-fitting source. A model error
#: of norm e moves no parameter's estimate by more than e posterior standard deviations
#: (projection of the error onto the model's gradient), so 0.1 leaves the coverage of the
#: credible intervals at their stated levels (68 % -> 67.6 % at a worst-case 0.1-sd bias).
MODEL_TOLERANCE = 0.1
#: Coarsest node spacing :func:`tune_tiers` picks, in coherence radii of the best fit.
MAX_TIER_FRACTION = 0.25
#: Largest memory for the radial profiles of one data set (bytes) before refusing.
MAX_PROFILE_BYTES = 3e9


def _lobe_helpers() -> tuple[Any, Any, Any]:
    """The engine's frame, Lagrange weights and obliquity factor (:mod:`scatterkit.lobe`)."""
    from scatterkit.lobe import frame, lagrange4, obliquity_factor

    return frame, lagrange4, obliquity_factor


def _support(resp: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Row and column indices of the lag support in the half-plane, lags (m), weights c_d."""
    my, mx = resp.fft_shape
    ny, nx = resp.field.heights_m.shape
    rows = np.concatenate([np.arange(0, min(ny, my // 2 + 1)),
                           np.arange(max(my - ny + 1, my // 2 + 1), my)])
    cols = np.arange(0, min(nx, mx // 2 + 1))
    dy = np.where(rows < my / 2, rows, rows - my) * resp.field.pitch_y_m
    dx = cols * resp.field.pitch_x_m
    c = np.where((cols == 0) | ((mx % 2 == 0) & (cols == mx // 2)), 1.0, 2.0)
    return rows, cols, dy.astype(float), dx.astype(float), c


def radial_profiles(
    response: Any,
    *,
    wavelengths_m: Any,
    directions: tuple[np.ndarray, np.ndarray],
    eps: Any,
    radial_step_m: float | None,
    model: str = "rr",
    aperture_rad: float = 0.0,
    chunk: int = 32,
    use_numba: bool | None = None,
    basis: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Source-independent radial profiles :math:`F_{jl}(r_b)` of a surface at directions.

    Parameters
    ----------
    response : FrequencyResponse
        Levels of the patch at one incidence.
    wavelengths_m : (n_wl,) array_like of float
        Vacuum wavelengths, metres, inside ``response.wavelength_range_m``.
    directions : (u, v)
        Direction cosines in the map frame, each (n_dir,).
    eps : (n_wl,) array_like of complex
        Relative permittivity of the material.
    radial_step_m : float or None
        Spacing of the radial nodes, metres. ``None`` returns the unbinned reference instead:
        the per-lag terms (used to validate the binning; memory ``n_dir n_wl n_lags``; no
        aperture).
    model : {"rr", "paper"}
        Obliquity form (see :mod:`scatterkit.lobe`).
    aperture_rad : float
        Half-angle of the detector's acceptance cone, rad (0: a point detector).
    chunk : int
        Directions per call of the compiled kernel.
    use_numba : bool, optional
        Force the compiled or the NumPy kernel (default: compiled where available).
    basis : bool
        Return the cubic B-spline coefficients (nodes -1, 0, 1, ...) instead of the node
        weights (see :func:`node_weights`).

    Returns
    -------
    profiles : (n_dir, n_wl, n_r) ndarray of float
        Node weights in 1/sr: ``profiles @ mu(k u r_b)``, ``r_b = b * radial_step_m``, is the
        BRDF (fourth order in the node spacing, see :func:`node_weights`). With
        ``radial_step_m=None``: the per-lag terms (n_dir, n_wl, n_lags).
    radius : (n_lags,) ndarray or None
        With ``radial_step_m=None``, :math:`|\\Omega'\\times\\mathbf d|` of each lag, metres.

    Notes
    -----
    Directions outside the resolvable cone of the map (tangential frequency beyond the
    Nyquist limit of the pitch) raise ScatterkitValueError.
    """
    frame, lagrange4, obliquity_factor = _lobe_helpers()
    fld = response.field
    theta_i = response.theta_i_rad
    cos_i = math.cos(theta_i)
    omega_t, u_hat, v_hat = frame(theta_i, response.phi_i_rad)
    wl = np.atleast_1d(np.asarray(wavelengths_m, dtype=float))
    eps_arr = np.broadcast_to(np.asarray(eps, dtype=complex), wl.shape)
    ex = np.asarray(directions[0], dtype=float).ravel()
    ey = np.asarray(directions[1], dtype=float).ravel()
    rows, cols, dy, dx, c = _support(response)
    radius = response.lag_radius()[np.ix_(rows, cols)].astype(float)
    levels = np.stack([response.autocorrelation(j)[np.ix_(rows, cols)]
                       for j in range(response.n_levels)])  # (J, nr, nc) complex64
    g0, dg = float(response.gamma_levels_per_m[0]), response.gamma_step_per_m
    n_dir, n_wl = ex.size, wl.size
    ez = np.sqrt(np.clip(1.0 - ex * ex - ey * ey, 0.0, None))
    if radial_step_m is not None:
        n_nodes = math.ceil(float(radius.max()) / radial_step_m) + 4
        out = np.zeros((n_dir, n_wl, n_nodes))
    else:
        out = np.zeros((n_dir, n_wl, radius.size))
    table, table_step = None, 1.0
    aperture = None
    if aperture_rad > 0 and radial_step_m is not None:
        k_max = 2 * math.pi / float(wl.min())
        r_max = float(np.hypot(np.abs(dx).max(), np.abs(dy).max()))
        table, table_step = airy_table(k_max * math.sin(aperture_rad) * r_max)
        phi = np.arctan2(ey, ex)
        aperture = (np.zeros(n_dir), ez, np.cos(phi), np.sin(phi))
    for il, lam in enumerate(wl):
        k = 2 * math.pi / lam
        fx0 = (ex + omega_t[0]) / lam
        fy0 = (ey + omega_t[1]) / lam
        out_of_band = (np.abs(fx0) > 0.5 / fld.pitch_x_m) | (np.abs(fy0) > 0.5 / fld.pitch_y_m)
        if np.any(out_of_band):
            j = int(np.flatnonzero(out_of_band)[0])
            raise ScatterkitValueError(
                f"direction {j} (u = {ex[j]:.4g}, v = {ey[j]:.4g}) lies outside the resolvable "
                f"cone of the map at {lam * 1e9:.4g} nm (pitch {fld.pitch_x_m * 1e6:.4g} um): "
                "the surface is sampled too coarsely for it; drop it or use a finer map"
            )
        gamma = k * (cos_i + ez)
        pos = (gamma - g0) / dg
        j1 = np.clip(np.floor(pos).astype(int), 1, response.n_levels - 3)
        lw = lagrange4(pos - j1)  # (4, n_dir)
        factor = obliquity_factor(model, theta_i, ex, ey, complex(eps_arr[il]),
                                  u_hat, v_hat) / (lam * lam * fld.area_w_m2)
        if radial_step_m is None:
            _unbinned(out[:, il], levels, j1, lw, fx0, fy0, dy, dx, c, factor, chunk)
            continue
        ap = None
        if aperture is not None:
            ap = (np.full(n_dir, k * math.sin(aperture_rad)), *aperture[1:])
        for start in range(0, n_dir, chunk):
            sl = slice(start, min(start + chunk, n_dir))
            out[sl, il] = project_profiles(
                levels, j1[sl], lw[:, sl], fx0[sl], fy0[sl], dy, dx, c, radius,
                radial_step_m, n_nodes, factor[sl],
                None if ap is None else tuple(a[sl] for a in ap), table, table_step,
                use_numba=use_numba)
    if radial_step_m is None:
        return out, radius.ravel()
    return (out if basis else node_weights(out)), None


def node_weights(coef: np.ndarray) -> np.ndarray:
    """Weights of :math:`\\mu` at the nodes from the B-spline coefficients of a profile.

    The lags are projected on uniform cubic B-splines :math:`B_b` (nodes :math:`b = -1, 0,
    \\dots`; ``coef[..., 0]`` is node -1), and :math:`\\mu(kur)` is replaced by its cubic
    quasi-interpolant :math:`\\sum_b \\lambda_b B_b(r)`, :math:`\\lambda_b = (8\\mu_b -
    \\mu_{b-1} - \\mu_{b+1})/6`, which reproduces cubics: its error falls as the fourth power
    of the node spacing (against the square for linear hats). :math:`\\mu` is even, so
    :math:`\\mu_{-b} = \\mu_b`. Collecting the terms of each :math:`\\mu_j` gives the weights:
    ``(..., n) -> (..., n)``, BRDF = ``weights @ mu(k u j h)``.
    """
    from scipy import sparse

    n = coef.shape[-1]
    b = np.arange(n) - 1
    rows, cols, vals = [], [], []
    for shift, c in ((0, 8.0 / 6.0), (-1, -1.0 / 6.0), (1, -1.0 / 6.0)):
        j = np.abs(b + shift)
        ok = j < n
        rows.append(np.flatnonzero(ok))
        cols.append(j[ok])
        vals.append(np.full(int(ok.sum()), c))
    m = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(n, n))
    flat = np.ascontiguousarray(coef).reshape(-1, n)
    return np.asarray(m.T @ flat.T).T.reshape(coef.shape)


def _coarsen(coef: np.ndarray) -> np.ndarray:
    """B-spline coefficients at twice the node spacing (the two-scale relation, exact):
    :math:`B_{2h,i} = \\sum_m c_m B_{h,2i+m-2}`, :math:`c = (1, 4, 6, 4, 1)/8`."""
    n = coef.shape[-1]
    n2 = (n + 3) // 2 + 2
    pad = np.zeros((*coef.shape[:-1], 2 * n2 + 5))
    pad[..., 3:3 + n] = coef
    c = np.array([1.0, 4.0, 6.0, 4.0, 1.0]) / 8.0
    return sum(c[m] * pad[..., m:m + 2 * n2:2] for m in range(5))


def _unbinned(out: np.ndarray, levels: np.ndarray, j1: np.ndarray, lw: np.ndarray,
              fx0: np.ndarray, fy0: np.ndarray, dy: np.ndarray, dx: np.ndarray, c: np.ndarray,
              factor: np.ndarray, chunk: int) -> None:
    """Per-lag terms (the reference that the binning approximates), (n_dir, n_lags)."""
    for start in range(0, j1.size, chunk):
        sl = slice(start, min(start + chunk, j1.size))
        acc = np.zeros((sl.stop - start, *levels.shape[1:]), dtype=np.complex128)
        for m in range(4):
            acc += lw[m, sl, None, None] * levels[j1[sl] - 1 + m]
        phase_y = np.exp(-2j * math.pi * fy0[sl, None] * dy[None, :])
        phase_x = np.exp(-2j * math.pi * fx0[sl, None] * dx[None, :])
        terms = (acc * phase_y[:, :, None] * phase_x[:, None, :]).real * c[None, None, :]
        out[sl] = terms.reshape(terms.shape[0], -1) * factor[sl, None]


@dataclass(frozen=True, eq=False)
class ForwardModel:
    """Precomputed forward model of one measurement: BRDF as a function of rho/s (and offset).

    Build it with :meth:`build`. Holds the radial profiles of the measured directions at one or
    three incidences (nominal, and +/- ``incidence_step_rad`` for a small incidence offset,
    interpolated quadratically) and the spectral weights.

    Attributes
    ----------
    profiles : (n_inc, n_dir, n_wl, n_r) ndarray of float
        Cubic B-spline coefficients of the radial profiles :math:`F_{jl}` in 1/sr (n_inc = 1
        or 3; index 0 is node -1; see :func:`node_weights`).
    radial_step_m : float
        Spacing of the radial nodes :math:`r_b = b\\,\\Delta r`, metres.
    wavenumbers_per_m : (n_wl,) ndarray
        :math:`k_l = 2\\pi/\\lambda_l`, rad/m.
    spectral_weights : (n_wl,) ndarray
        Normalised band weights.
    incidence_step_rad : float
        Spacing of the incidences (0 without an incidence offset).
    kernel : str
        Source model.
    patch_size_m : float
        Smaller side of the patch, metres.
    seconds : float
        Precomputation time.
    bin_fraction : float
        Finest node spacing as a fraction of the smallest coherence radius (see :meth:`build`).
    tier_fraction : float
        Node spacing, as a fraction of the coherence radius of each source, up to which
        :meth:`brdf` coarsens the nodes by default (0: ``bin_fraction``). :func:`fit` sets it
        from the noise of the data (:func:`tune_tiers`), so that the coarsening error stays far
        below the width of the posterior.
    aperture_rad : float
        Half-angle of the detector aperture the profiles include, rad.
    """

    profiles: np.ndarray
    radial_step_m: float
    wavenumbers_per_m: np.ndarray
    spectral_weights: np.ndarray
    incidence_step_rad: float
    kernel: str
    patch_size_m: float
    seconds: float
    bin_fraction: float = 0.02
    tier_fraction: float = 0.0
    aperture_rad: float = 0.0

    @classmethod
    def build(
        cls,
        surface: Any,
        measurement: MeasuredLobe,
        *,
        material: Any = "aluminium",
        u_max: float = 0.1,
        window: str = "hann",
        rtol: float = 0.01,
        kernel: str = "ball",
        model: str = "rr",
        incidence_offset_rad: float = 0.0,
        bin_fraction: float = 0.02,
        max_nodes: int = 4096,
        responses: dict[float, Any] | None = None,
    ) -> ForwardModel:
        """Precompute everything that does not depend on the source.

        Parameters
        ----------
        surface : HeightMap
            The known patch (as measured; it is levelled and windowed like the BRDF engine).
        measurement : MeasuredLobe
            Directions, incidence, band and detector aperture.
        material : Material, str or complex
            Anything :meth:`scatterkit.materials.Material.resolve` accepts.
        u_max : float
            Largest :math:`\\rho/s` the priors allow; sets the radial node spacing.
        window, rtol : str, float
            As for :func:`scatterkit.brdf` (field window; tolerance of the gamma levels).
        kernel : {"ball", "disk"}
            Source model.
        model : {"rr", "paper"}
            Obliquity form.
        incidence_offset_rad : float
            Largest incidence offset to be fitted, rad; 0 disables it. The profiles are then
            computed at three incidences ``theta_i + (-1, 0, 1) * incidence_offset_rad``.
        bin_fraction : float
            Radial node spacing as a fraction of the smallest coherence radius
            :math:`x_0/(k_{\\max}u_{\\max})` (linear binning: relative error below 1e-3 at
            0.02, see the tests), limited below by ``bin_fraction / 0.32`` pitches (a
            sixteenth of the pitch at the default) and by ``max_nodes``.
        max_nodes : int
            Upper limit of the number of radial nodes.
        responses : dict, optional
            A cache of frequency responses keyed by incidence (rad), reused and filled.

        Returns
        -------
        ForwardModel

        Raises
        ------
        ScatterkitValueError
            If the profiles would take more than :data:`MAX_PROFILE_BYTES`, or an incidence
            leaves [0, 90) degrees.
        """
        from scatterkit.materials import Material
        from scatterkit.source import KERNELS

        t0 = time.perf_counter()
        wl = measurement.wavelengths_m
        eps = np.asarray(Material.resolve(material).index(wl), dtype=complex) ** 2
        pitch = min(surface.pitch_x_m, surface.pitch_y_m)
        d_min = KERNELS[kernel].first_zero / (2 * math.pi / float(wl.min()) * max(u_max, 1e-12))
        size = float(min(surface.size_m))
        diag = math.hypot(*surface.size_m)
        step = max(bin_fraction * d_min, pitch * bin_fraction / 0.32, diag / max_nodes)
        d_theta = float(incidence_offset_rad)
        offsets = (-d_theta, 0.0, d_theta) if d_theta > 0 else (0.0,)
        n_nodes = math.ceil(math.sqrt(2.0) * diag / step) + 2
        nbytes = 8.0 * len(offsets) * measurement.size * wl.size * n_nodes * 2  # + tiers
        if nbytes > MAX_PROFILE_BYTES:
            raise ScatterkitValueError(
                f"{measurement.name or 'data set'}: the forward model would take "
                f"{nbytes / 1e9:.2g} GB ({measurement.size} directions x {wl.size} "
                f"wavelengths x {n_nodes} radial nodes x {len(offsets)} incidences); fit fewer "
                "points or wavelengths, or narrow the priors (fewer nodes)")
        stack = []
        ap = measurement.aperture_half_angle_rad if measurement.aperture_sr > 0 else 0.0
        for off in offsets:
            th = measurement.theta_i_rad + off
            if not 0 <= th < math.pi / 2:
                raise ScatterkitValueError(
                    f"incidence offset {math.degrees(off):.3g} deg takes theta_i out of [0, 90)"
                )
            resp = _response(surface, th, measurement.phi_i_rad, wl, window, rtol, responses)
            prof, _ = radial_profiles(resp, wavelengths_m=wl,
                                      directions=(measurement.u, measurement.v), eps=eps,
                                      radial_step_m=step, model=model, aperture_rad=ap,
                                      basis=True)
            stack.append(prof)
        n_r = max(p.shape[-1] for p in stack)
        profiles = np.stack([np.pad(p, ((0, 0), (0, 0), (0, n_r - p.shape[-1])))
                             for p in stack])
        return cls(profiles=profiles, radial_step_m=step, wavenumbers_per_m=2 * np.pi / wl,
                   spectral_weights=measurement.spectral_weights, incidence_step_rad=d_theta,
                   kernel=kernel, patch_size_m=size, seconds=time.perf_counter() - t0,
                   bin_fraction=bin_fraction, aperture_rad=ap)

    def __post_init__(self) -> None:
        # tiers of coarser radial nodes (step 2^t dr): B-spline coefficients by the two-scale
        # relation (exact), then the node weights of the quasi-interpolant of mu
        coef = self.profiles.transpose(0, 2, 1, 3)
        tiers = [np.ascontiguousarray(node_weights(coef))]
        while coef.shape[-1] > 16:
            coef = _coarsen(coef)
            tiers.append(np.ascontiguousarray(node_weights(coef)))
        object.__setattr__(self, "_tiers", tiers)

    @property
    def n_nodes(self) -> int:
        """Number of radial nodes."""
        return int(self.profiles.shape[-1])

    @property
    def n_tiers(self) -> int:
        """Number of radial tiers (node spacing ``2**t`` times the finest)."""
        return len(self._tiers)

    def coherence_radius(self, ratio: float) -> float:
        """Smallest coherence radius :math:`x_0/(k_{\\max}u)` of the band, metres."""
        from scatterkit.source import KERNELS

        return KERNELS[self.kernel].first_zero / (float(self.wavenumbers_per_m.max()) * ratio)

    def accurate_below(self, fraction: float = 0.05) -> float:
        """Largest rho/s whose coherence radius spans at least ``1/fraction`` finest nodes."""
        from scatterkit.source import KERNELS

        return KERNELS[self.kernel].first_zero * fraction / (
            float(self.wavenumbers_per_m.max()) * self.radial_step_m)

    def tier(self, ratio_max: float, fraction: float | None = None) -> int:
        """Coarsest radial tier whose node spacing is within ``fraction`` d_c(ratio_max).

        ``fraction`` defaults to ``tier_fraction`` (``bin_fraction`` where that is 0).
        """
        if not ratio_max > 0:
            return len(self._tiers) - 1
        frac = fraction or self.tier_fraction or self.bin_fraction
        d_c = self.coherence_radius(ratio_max)
        t = math.floor(math.log2(max(frac * d_c / self.radial_step_m, 1.0)))
        return min(t, len(self._tiers) - 1)

    def _tier_array(self, ratio: np.ndarray) -> np.ndarray:
        """:meth:`tier` of each element of ``ratio`` (vectorised)."""
        from scatterkit.source import KERNELS

        frac = self.tier_fraction or self.bin_fraction
        k = float(self.wavenumbers_per_m.max())
        with np.errstate(divide="ignore", invalid="ignore"):
            x = frac * KERNELS[self.kernel].first_zero / (k * ratio * self.radial_step_m)
            t = np.floor(np.log2(np.maximum(np.where(ratio > 0, x, np.inf), 1.0)))
        return np.minimum(np.nan_to_num(t, posinf=len(self._tiers) - 1),
                          len(self._tiers) - 1).astype(int)

    def coherence(self, ratio: np.ndarray, tier: int = 0) -> np.ndarray:
        """:math:`\\mu(k_l u r_b)` for a batch of :math:`u`: shape (n_batch, n_wl, n_r)."""
        from scatterkit.source import coherence_function

        n_r = self._tiers[tier].shape[-1]
        step = self.radial_step_m * 2**tier
        scale = np.asarray(ratio, float)[:, None] * self.wavenumbers_per_m[None, :] * step
        if self.kernel == "ball":
            return ball_coherence_on_nodes(scale, n_r)
        return coherence_function(scale[..., None] * np.arange(n_r), method=self.kernel)

    def brdf(self, ratio: Any, offset_rad: Any = None, *, tier: int | None = None) -> np.ndarray:
        """BRDF (1/sr) at the measured directions for a batch of sources.

        Parameters
        ----------
        ratio : (n_batch,) array_like of float
            :math:`u = \\rho/s`.
        offset_rad : (n_batch,) array_like of float, optional
            Incidence offsets, rad (needs a model built with ``incidence_offset_rad``).
        tier : int, optional
            Radial tier (node spacing ``2**tier`` times the finest); by default, for each
            source of the batch separately, the coarsest that keeps the spacing within
            ``tier_fraction`` of its coherence radius (:meth:`tier`), so that small sources
            cost few nodes and the value for one source does not depend on the rest of the
            batch (a log posterior must be a function of the walker's position alone).

        Returns
        -------
        (n_batch, n_dir, n_wl) ndarray of float
        """
        ratio = np.atleast_1d(np.asarray(ratio, dtype=float))
        if tier is not None:
            return self._brdf_tier(ratio, offset_rad, int(tier))
        tiers = self._tier_array(ratio)
        if np.all(tiers == tiers[0]):
            return self._brdf_tier(ratio, offset_rad, int(tiers[0]))
        off = None if offset_rad is None else np.broadcast_to(
            np.asarray(offset_rad, float), ratio.shape)
        out = np.empty((ratio.size, *self.profiles.shape[1:3]))
        for t in np.unique(tiers):
            sel = tiers == t
            out[sel] = self._brdf_tier(ratio[sel], None if off is None else off[sel], int(t))
        return out

    def _brdf_tier(self, ratio: np.ndarray, offset_rad: Any, tier: int) -> np.ndarray:
        mu = self.coherence(ratio, tier)  # (B, L, R)
        # BLAS: (C, L, J, R) @ (L, R, B) -> (C, L, J, B), then (B, C, J, L)
        prof = self._tiers[tier]
        mu_t = np.ascontiguousarray(mu.transpose(1, 2, 0))
        s = np.empty((*prof.shape[:3], ratio.size))
        for c in range(prof.shape[0]):  # 2-D products: broadcast matmul bypasses BLAS
            for il in range(prof.shape[1]):
                np.matmul(prof[c, il], mu_t[il], out=s[c, il])
        s = s.transpose(3, 0, 2, 1)
        if self.profiles.shape[0] == 1:
            return s[:, 0]
        t = np.zeros(ratio.shape) if offset_rad is None else np.asarray(offset_rad, float)
        t = t / self.incidence_step_rad
        w = np.stack([0.5 * t * (t - 1), 1.0 - t * t, 0.5 * t * (t + 1)], axis=1)  # (B, 3)
        return np.einsum("bcjl,bc->bjl", s, w)

    def band(self, ratio: Any, offset_rad: Any = None, *, tier: int | None = None) -> np.ndarray:
        """Band-weighted BRDF :math:`m_j = \\sum_l w_l f_{jl}`, (n_batch, n_dir), 1/sr."""
        return self.brdf(ratio, offset_rad, tier=tier) @ self.spectral_weights


def _response(surface: Any, theta_i: float, phi_i: float, wl: np.ndarray, window: str,
              rtol: float, cache: dict[Any, Any] | None) -> Any:
    from scatterkit.response import FrequencyResponse

    key = (round(theta_i, 12), round(phi_i, 12), float(wl.min()), float(wl.max()), window,
           rtol)
    if cache is not None and key in cache:
        return cache[key]
    resp = FrequencyResponse.compute(
        surface, theta_i_rad=theta_i, phi_i_rad=phi_i,
        wavelength_range_m=(float(wl.min()), float(wl.max())), window=window, rtol=rtol,
        pad=2.0)
    if cache is not None:
        cache[key] = resp
    return resp


def model_error(model: ForwardModel, ratio: float, sigma: np.ndarray, *, offset_rad: Any = None,
                scale: float = 1.0, per_point: bool = False) -> np.ndarray:
    """Estimated discretisation error ||delta m / sigma|| of each radial tier at one source.

    The error of tier t is estimated as ``m_t - m_0`` plus the error of the finest tier itself,
    ``(m_1 - m_0) / 15`` (the cubic quasi-interpolation converges as the fourth power of the
    node spacing, so ``e_1 = 16 e_0`` and ``m_1 - m_0 = 15 e_0``).

    Parameters
    ----------
    model : ForwardModel
        The model.
    ratio : float
        rho/s of the source.
    sigma : (n_dir,) ndarray
        Noise standard deviation of each point (unit of ``scale * band``).
    offset_rad : float, optional
        Incidence offset.
    scale : float
        Intensity scale of the data.
    per_point : bool
        Return the per-point error bounds ``|m_t - m_0| + |m_1 - m_0| / 15`` (value units)
        instead, shape (n_tiers, n_dir).

    Returns
    -------
    (n_tiers,) ndarray of float
        The error norm of each tier (tier 0 included).
    """
    off = None if offset_rad is None else [float(offset_rad)]
    n_t = model.n_tiers
    m = np.stack([model.band([ratio], off, tier=t)[0] for t in range(n_t)]) * scale
    e0 = np.zeros(m.shape[1]) if n_t < 2 else np.abs(m[1] - m[0]) / 15.0
    if per_point:
        return np.abs(m - m[0]) + e0
    sig = np.asarray(sigma, float)
    e0n = float(np.linalg.norm(e0 / sig))
    return np.array([e0n] + [float(np.linalg.norm((m[t] - m[0]) / sig)) + e0n
                             for t in range(1, n_t)])


def tune_tiers(model: ForwardModel, ratio: float, sigma: np.ndarray, *,
               tolerance: float = MODEL_TOLERANCE, offset_rad: Any = None,
               scale: float = 1.0) -> tuple[ForwardModel, float]:
    """The model with the coarsest tiers whose error at ``ratio`` is within ``tolerance``.

    Returns the model with ``tier_fraction`` set (the node spacing, in coherence radii, of the
    chosen tier at ``ratio`` times sqrt 2; larger sources then get proportionally finer
    tiers) and the
    error norm of that tier (see :func:`model_error`); the error of the finest tier where no
    tier meets the tolerance.
    """
    err = model_error(model, ratio, sigma, offset_rad=offset_rad, scale=scale)
    ok = np.flatnonzero(err <= tolerance)
    # never coarser than a quarter of the coherence radius (there the quasi-interpolation errs
    # by ~1e-3 of the lobe): the walkers move away from ratio during the burn-in
    t = min(int(ok.max()) if ok.size else 0, model.tier(ratio, fraction=MAX_TIER_FRACTION))
    # ratio sits in the middle (in log) of the range that uses tier t, [ratio/sqrt2,
    # ratio sqrt2): the walkers, within a few per cent of it, never straddle a tier boundary
    frac = model.radial_step_m * 2**t / model.coherence_radius(ratio) * math.sqrt(2.0)
    return replace(model, tier_fraction=frac), float(err[t])


def check_against_exact(
    model: ForwardModel, surface: Any, measurement: MeasuredLobe, ratio: float, *,
    material: Any = "aluminium", window: str = "hann", rtol: float = 0.01,
    kernel: str = "ball", engine_model: str = "rr", n_points: int = 6,
    responses: dict[Any, Any] | None = None,
) -> dict[str, Any]:
    """Compare the forward model with the engine's exact route at a few measured points.

    The exact route (:func:`scatterkit.lobe.evaluate` with ``method="exact"``) computes a
    fresh autocorrelation at each direction's own :math:`\\gamma` and a direct transform at its
    own :math:`\\mathbf G_0`: it shares none of the forward model's approximations (gamma-level
    interpolation, radial binning). The points are the brightest one and points spread over
    the logarithm of the values (the tails included); at most ``n_points`` (direction,
    wavelength) pairs, each costing two FFTs of the padded map. Without aperture only (the
    exact route has no detector).

    Returns
    -------
    dict
        ``points`` (indices), ``wavelengths_m``, ``model`` and ``exact`` (1/sr),
        ``max_rel`` (largest |model/exact - 1|), ``max_abs_of_peak`` (largest |model - exact|
        over the largest model value) and ``seconds``.
    """
    from scatterkit.lobe import evaluate
    from scatterkit.materials import Material

    t0 = time.perf_counter()
    f = model.brdf([ratio], tier=0)[0]  # (n_dir, n_wl), incidence offset 0
    band = f @ model.spectral_weights
    order = np.argsort(band)[::-1]
    n = max(1, min(n_points, measurement.size))
    pick = np.unique(np.concatenate([[order[0]], order[np.round(
        np.linspace(0, order.size - 1, n)).astype(int)]]))[:n]
    wl = measurement.wavelengths_m
    lw = int(np.argmax(model.spectral_weights))
    eps = np.asarray(Material.resolve(material).index(wl[lw:lw + 1]), dtype=complex) ** 2
    resp = _response(surface, measurement.theta_i_rad, measurement.phi_i_rad, wl, window,
                     rtol, responses)
    ap_pair = None
    if model.aperture_rad > 0:
        # the exact route knows no detector: check the point-detector nodes against it, and
        # the lag-space aperture against the mean of point readings over the aperture
        point_at = _point_model(resp, model, ratio, wl[lw:lw + 1], eps, engine_model)
        f_ap = f[:, lw]
        f = np.zeros((measurement.size, wl.size))
        f[pick, lw] = point_at(measurement.u[pick], measurement.v[pick])
        ap_pair = _aperture_check(point_at, measurement, f_ap, pick[:3], model.aperture_rad)
    exact = evaluate(resp, source_ratio=ratio, wavelengths_m=wl[lw:lw + 1],
                     directions=(measurement.u[pick], measurement.v[pick]), eps=eps,
                     kernel=kernel, model=engine_model, method="exact").brdf[0]
    ours = f[pick, lw]
    peak = float(np.max(np.abs(ours)))
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(ours / exact - 1.0)
    rel = np.where(np.isfinite(rel), rel, 0.0)
    out = {"points": pick, "wavelengths_m": np.full(pick.size, wl[lw]), "model": ours,
           "exact": exact, "max_rel": float(rel.max()),
           "max_abs_of_peak": float(np.max(np.abs(ours - exact)) / peak) if peak > 0 else 0.0,
           "pairs": [(ours, exact)]}
    if ap_pair is not None:
        out["pairs"].append(ap_pair)
        with np.errstate(divide="ignore", invalid="ignore"):
            out["aperture_max_rel"] = float(np.nanmax(np.abs(ap_pair[0] / ap_pair[1] - 1)))
    out["seconds"] = time.perf_counter() - t0
    return out


def _point_model(resp: Any, model: ForwardModel, ratio: float, wl: np.ndarray, eps: Any,
                 engine_model: str) -> Any:
    """BRDF of a point detector at given directions, on the nodes of ``model``."""

    def at(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        prof, _ = radial_profiles(resp, wavelengths_m=wl, directions=(u, v), eps=eps,
                                  radial_step_m=model.radial_step_m, model=engine_model,
                                  basis=True)
        point = replace(model, profiles=prof[None], spectral_weights=np.ones(1),
                        wavenumbers_per_m=2 * np.pi / wl, aperture_rad=0.0)
        return point.brdf([ratio], tier=0)[0][:, 0]

    return at


def _aperture_check(point_at: Any, m: MeasuredLobe, f_ap: np.ndarray, pick: np.ndarray,
                    half_angle: float, n_rings: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """(lag-space aperture model, mean of point readings over the aperture) at ``pick``."""
    from .goniometer import aperture_nodes

    uq, vq, wq = aperture_nodes(m.u[pick], m.v[pick], half_angle, n_rings=n_rings)
    ref = (point_at(uq.ravel(), vq.ravel()).reshape(uq.shape) * wq).sum(1)
    return f_ap[pick], ref


def warn_if_coarse(model: ForwardModel, ratio_q99: float, label: str) -> None:
    """Warn when the posterior reaches sources whose coherence radius spans < 20 nodes."""
    limit = model.accurate_below()
    if ratio_q99 > limit:
        warnings.warn(
            f"{label}: the posterior reaches rho/s = {ratio_q99:.3g}, where the radial nodes "
            f"({model.radial_step_m * 1e6:.3g} um) are coarse against the coherence radius "
            f"(accurate below rho/s = {limit:.3g}); narrow the priors", ScatterkitWarning,
            stacklevel=3)
