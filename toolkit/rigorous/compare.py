"""Speckle-averaged comparison of the flatland method with the exact solver on Gaussian profiles.

For each realisation of a Gaussian profile (autocovariance :math:`\\sigma^2e^{-\\tau^2/\\ell^2}`),
the exact solver (:class:`~.solver.SurfaceProblem`) is lit by windowed beams (one per incidence
angle, the window on the central ``lit_fraction`` of the profile so that the profile goes on
beyond the lit spot, as a real surface does) and the method (:func:`scatterkit.flatland.
coherent_brdf`) sees exactly the lit part with the same window. Both give the power scattered per
radian over the incident power, :math:`p(\\theta_o)`; over the realisations the mean of the
complex amplitudes gives the coherent (specular) part and the rest is the diffuse scatter
(unbiased estimator :math:`\\frac M{M-1}(\\overline{|F|^2}-|\\bar F|^2)`).

Near grazing the beam has an angular spread (its window is finite); where that spread exceeds
2.5 degrees (rms) the method is averaged over the beam's own distribution of incidence angles
(three equal-power thirds), so the comparison measures the model, not the beam.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import ScatterkitValueError
from ..treatment import TREATMENTS
from .beams import window_span, windowed_beams
from .boundary import discretise
from .solver import SurfaceProblem

__all__ = ["BIN_EDGES_DEG", "FINE_EDGES_DEG", "bin_energies", "ensemble_metrics",
           "gaussian_ensemble", "recompute_method", "specular_bins"]

#: Outgoing-angle bins (15 degrees) of the per-bin comparison, degrees.
BIN_EDGES_DEG = np.arange(-90.0, 90.1, 15.0)
#: Fine bins (2.5 degrees) of the per-realisation energies kept for the noise estimates.
FINE_EDGES_DEG = np.arange(-90.0, 90.1, 2.5)


def _beam_thirds(beams, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Three equal-power parts of beam ``b``'s incidence distribution: mean angles, weights."""
    theta, frac = beams.incidence_distribution()
    order = np.argsort(theta)
    t, f = theta[order], frac[order, b]
    c = np.cumsum(f)
    spread = math.sqrt(float(np.sum(f * (t - np.sum(f * t)) ** 2)))
    if spread < math.radians(2.5):
        return np.clip(np.array([float(np.sum(f * t))]), 0.0, math.radians(89.9)), np.ones(1)
    angles = []
    for lo, hi in ((0.0, 1 / 3), (1 / 3, 2 / 3), (2 / 3, 1.0 + 1e-12)):
        sel = (c > lo) & (c - f <= hi)
        angles.append(float(np.sum(f[sel] * t[sel]) / np.sum(f[sel])))
    return np.clip(np.array(angles), 0.0, math.radians(89.9)), np.full(3, 1 / 3)


def _setup(sigma_over_lambda, ell_over_lambda, theta_i_deg, lit_length_wavelengths,
           lit_fraction, realisations, seed, window):
    from types import SimpleNamespace

    lam = 1e-6
    if not 0 < lit_fraction <= 1:
        raise ScatterkitValueError(f"lit_fraction must lie in (0, 1], got {lit_fraction!r}")
    c = SimpleNamespace(lam=lam, k=2.0 * math.pi / lam, sigma=sigma_over_lambda * lam,
                        ell=ell_over_lambda * lam, window=window)
    c.pitch = min(lam / 8.0, c.ell / 10.0)
    c.n_lit = round(lit_length_wavelengths * lam / c.pitch)
    c.n_tot = round(c.n_lit / lit_fraction)
    c.off = (c.n_tot - c.n_lit) // 2
    c.ti = np.radians(np.asarray(theta_i_deg, dtype=np.float64))
    c.seeds = np.random.default_rng(seed).integers(0, 2**31 - 1, realisations)
    lo, hi = window_span(c.n_lit, c.pitch, window)
    shift = (c.off + 0.5 * (c.n_lit - 1) - 0.5 * (c.n_tot - 1)) * c.pitch
    c.span = (lo + shift, hi + shift)
    c.beams = windowed_beams(c.k, c.ti, c.span, window=window)
    c.thirds = [_beam_thirds(c.beams, b) for b in range(c.ti.size)]
    return c


def _profile(c, r: int) -> np.ndarray:
    from ..synth import gaussian_random_surface

    h = gaussian_random_surface((1, c.n_tot), c.pitch, c.sigma, c.ell,
                                seed=int(c.seeds[r])).heights_m[0]
    return h - h[c.off:c.off + c.n_lit].mean()


def _method_realisation(c, lit, to, eps, treatments, state, binx, nb, options):
    """Method powers per radian, coherent amplitudes and fine-bin energies, (T, B, ...)."""
    from ..flatland import coherent_brdf

    n_tr, n_ti = len(treatments), c.ti.size
    p_out = np.zeros((n_tr, n_ti, to.size))
    a_out = np.zeros((n_tr, n_ti, to.size), dtype=np.complex128)
    dth = math.pi / to.size
    for it, tr in enumerate(treatments):
        for jb in range(n_ti):
            angs, wts = c.thirds[jb]
            for a, wq in zip(angs, wts, strict=True):
                f, tt = coherent_brdf(lit, float(a), to, [c.lam], eps, pitch_m=c.pitch,
                                      window=c.window, polarization=tr,
                                      polarization_state=state, return_amplitude=True,
                                      **options)
                p_out[it, jb] += wq * f[0] * np.cos(to)
                a_out[it, jb] += wq * _coherent_amplitude(tt[0], lit, float(a), to, eps, tr,
                                                          state, c.k, c.pitch, c.window)
    bins = _binned(p_out.reshape(-1, to.size), binx, nb).reshape(n_tr, n_ti, nb) * dth
    return p_out, a_out, bins


def gaussian_ensemble(
    sigma_over_lambda: float,
    ell_over_lambda: float,
    theta_i_deg: Sequence[float],
    *,
    eps: Any = np.inf,
    states: Sequence[str] = ("s", "p"),
    realisations: int = 8,
    lit_length_wavelengths: float = 64.0,
    lit_fraction: float = 0.5,
    points_per_wavelength: float = 10.0,
    angles: int = 2048,
    treatments: Sequence[str] = TREATMENTS,
    seed: int = 0,
    window: str = "hann",
    boundary_condition: str = "auto",
    absorbing_margins: bool = True,
    method_options: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
):
    """Exact and method scatter of Gaussian profiles, speckle-averaged, as an xarray Dataset.

    Lengths are in wavelengths (the wavelength is 1 um internally). ``absorbing_margins``
    loads the unlit margins resistively for p polarisation (:func:`~.solver.margin_absorber`),
    so that waves running along the surface are absorbed there instead of being diffracted by
    the cut ends (the absorbed power is reported). ``method_options`` go to
    :func:`scatterkit.flatland.coherent_brdf`.

    Returns
    -------
    xarray.Dataset
        Dims ``state``, ``theta_i`` (rad), ``theta_o`` (rad, signed; cell centres of ``angles``
        equal pixels over -90..90 deg), ``realisation``, ``bin``. Variables (powers per radian
        over the incident power, 1/rad): ``rigorous_total``, ``rigorous_coherent``,
        ``method_total`` and ``method_coherent`` (extra dim ``treatment``), per-realisation
        bin energies ``rigorous_bins`` and ``method_bins`` (2.5-degree bins, for the noise),
        ``absorbed``. Attributes: the parameters, the rms slope, the largest energy error of
        the exact solver for a perfect conductor (scattered plus absorbed power), timings.
    """
    import time

    import xarray as xr

    from .solver import margin_absorber

    c = _setup(sigma_over_lambda, ell_over_lambda, theta_i_deg, lit_length_wavelengths,
               lit_fraction, realisations, seed, window)
    options = dict(method_options or {})
    to = (np.arange(angles) + 0.5) * math.pi / angles - math.pi / 2
    dth = math.pi / angles
    n_tr, n_st, n_ti = len(treatments), len(states), c.ti.size
    shape = (n_st, n_ti, angles)
    rig_f_sum = np.zeros(shape, dtype=np.complex128)
    rig_p_sum = np.zeros(shape)
    met_a_sum = np.zeros((n_tr, *shape), dtype=np.complex128)
    met_p_sum = np.zeros((n_tr, *shape))
    nb = FINE_EDGES_DEG.size - 1
    rig_bins = np.zeros((realisations, n_st, n_ti, nb))
    met_bins = np.zeros((realisations, n_tr, n_st, n_ti, nb))
    absorbed = np.zeros((realisations, n_st, n_ti))
    energy_err = 0.0
    t_solve = t_method = 0.0
    binx = np.digitize(np.degrees(to), FINE_EDGES_DEG) - 1
    pec = not np.isfinite(complex(eps).real)
    b = None
    for r in range(realisations):
        h = _profile(c, r)
        b = discretise(h, c.pitch, c.lam / points_per_wavelength)
        psi_inc = c.beams.field(b.x, b.z)
        power = c.beams.power()
        lit = h[c.off:c.off + c.n_lit]
        for js, st in enumerate(states):
            t0 = time.perf_counter()
            absorber = None
            if absorbing_margins and st == "p" and lit_fraction < 1:
                absorber = margin_absorber(b, c.span)
            prob = SurfaceProblem(b, c.lam, eps, st, boundary_condition=boundary_condition,
                                  absorber=absorber)
            psi, phi = prob.solve(psi_inc)
            amp = prob.far_field(psi, phi, to) / np.sqrt(8.0 * math.pi * c.k * power)[None, :]
            absorbed[r, js] = prob.absorbed_power(psi, phi) / power
            t_solve += time.perf_counter() - t0
            p = np.abs(amp.T) ** 2
            rig_f_sum[js] += amp.T
            rig_p_sum[js] += p
            rig_bins[r, js] = _binned(p, binx, nb) * dth
            if pec:
                err = np.abs(p.sum(axis=1) * dth + absorbed[r, js] - 1.0)
                energy_err = max(energy_err, float(err.max()))
            t0 = time.perf_counter()
            pm, am, bm = _method_realisation(c, lit, to, eps, treatments, st, binx, nb, options)
            met_p_sum[:, js] += pm
            met_a_sum[:, js] += am
            met_bins[r, :, js] = bm
            t_method += time.perf_counter() - t0
        if progress is not None:
            progress(f"realisation {r + 1}/{realisations}: {b.n} nodes")
    m = float(realisations)
    coords = {"state": list(states), "theta_i": c.ti, "theta_o": to,
              "treatment": list(treatments),
              "bin": 0.5 * (FINE_EDGES_DEG[1:] + FINE_EDGES_DEG[:-1]),
              "realisation": np.arange(realisations)}
    return xr.Dataset(
        {"rigorous_total": (("state", "theta_i", "theta_o"), rig_p_sum / m),
         "rigorous_coherent": (("state", "theta_i", "theta_o"), np.abs(rig_f_sum / m) ** 2),
         "method_total": (("treatment", "state", "theta_i", "theta_o"), met_p_sum / m),
         "method_coherent": (("treatment", "state", "theta_i", "theta_o"),
                             np.abs(met_a_sum / m) ** 2),
         "rigorous_bins": (("realisation", "state", "theta_i", "bin"), rig_bins),
         "method_bins": (("realisation", "treatment", "state", "theta_i", "bin"), met_bins),
         "absorbed": (("realisation", "state", "theta_i"), absorbed)},
        coords=coords,
        attrs={"sigma_over_lambda": float(sigma_over_lambda),
               "ell_over_lambda": float(ell_over_lambda),
               "rms_slope": math.sqrt(2.0) * sigma_over_lambda / ell_over_lambda,
               "k_ell": 2.0 * math.pi * ell_over_lambda, "realisations": int(realisations),
               "lit_length_wavelengths": float(lit_length_wavelengths),
               "lit_fraction": float(lit_fraction), "pitch_over_lambda": float(c.pitch / c.lam),
               "nodes": int(b.n), "points_per_wavelength": float(points_per_wavelength),
               "pec_energy_error": energy_err, "solve_time_s": t_solve,
               "method_time_s": t_method, "seed": int(seed), "window": window,
               "eps": str(complex(eps)), "boundary_condition": boundary_condition,
               "absorbing_margins": int(bool(absorbing_margins))})


def recompute_method(ds, *, treatments: Sequence[str] = TREATMENTS,
                     method_options: dict[str, Any] | None = None):
    """The method part of a :func:`gaussian_ensemble` again (same profiles, from the seed),
    e.g. with other ``method_options``; the exact part is kept."""

    a = ds.attrs
    c = _setup(a["sigma_over_lambda"], a["ell_over_lambda"], np.degrees(ds["theta_i"].values),
               a["lit_length_wavelengths"], a["lit_fraction"], ds.sizes["realisation"],
               a["seed"], a["window"])
    eps = complex(a["eps"])
    to = ds["theta_o"].values
    states = [str(v) for v in ds["state"].values]
    nb = FINE_EDGES_DEG.size - 1
    binx = np.digitize(np.degrees(to), FINE_EDGES_DEG) - 1
    n_r, n_tr, n_st = ds.sizes["realisation"], len(treatments), len(states)
    p_sum = np.zeros((n_tr, n_st, c.ti.size, to.size))
    a_sum = np.zeros_like(p_sum, dtype=np.complex128)
    bins = np.zeros((n_r, n_tr, n_st, c.ti.size, nb))
    for r in range(n_r):
        lit = _profile(c, r)[c.off:c.off + c.n_lit]
        for js, st in enumerate(states):
            pm, am, bm = _method_realisation(c, lit, to, eps, treatments, st, binx, nb,
                                             dict(method_options or {}))
            p_sum[:, js] += pm
            a_sum[:, js] += am
            bins[r, :, js] = bm
    out = ds.drop_vars(["method_total", "method_coherent", "method_bins"]).drop_dims(
        "treatment", errors="ignore")
    out = out.assign_coords(treatment=list(treatments))
    dims = ("treatment", "state", "theta_i", "theta_o")
    return out.assign(
        method_total=(dims, p_sum / n_r), method_coherent=(dims, np.abs(a_sum / n_r) ** 2),
        method_bins=(("realisation", "treatment", "state", "theta_i", "bin"), bins))


def _coherent_amplitude(tt, lit, theta_i, to, eps, treatment, state, k, pitch, window):
    """Method amplitude whose ensemble mean squared is its coherent (specular) power/rad."""
    from ..flatland.inputs import field_window
    from ..flatland.method import treatment_parts

    w = field_window(lit.size, window)
    fc, fk, shadow, _, _ = treatment_parts(lit, w, pitch, theta_i, to,
                                            np.array([complex(eps)]), treatment, state)
    fac = fc[0] if treatment == "church" else fk[0] * shadow
    return np.sqrt(np.clip(fac, 0, None) * k / (2.0 * math.pi) * np.cos(to)) * tt


def _binned(p: np.ndarray, binx: np.ndarray, nb: int) -> np.ndarray:
    out = np.zeros((p.shape[0], nb))
    for j in range(nb):
        out[:, j] = p[:, binx == j].sum(axis=1)
    return out


def specular_bins(theta_i_rad: float, width_deg: float = 15.0) -> np.ndarray:
    """Bin edges (deg) of width ``width_deg`` centred on the specular direction, clipped to
    -90..90: the coherent peak falls inside one bin (the specular bin)."""
    c = -math.degrees(theta_i_rad)
    lo = c - 0.5 * width_deg - width_deg * math.ceil((c - 0.5 * width_deg + 90.0) / width_deg)
    edges = np.arange(lo, 90.0 + width_deg, width_deg)
    return np.unique(np.clip(edges, -90.0, 90.0))


def bin_energies(p: np.ndarray, theta_o: np.ndarray, edges_deg: np.ndarray = BIN_EDGES_DEG
                 ) -> np.ndarray:
    """Energy per bin of powers per radian ``p`` (..., A) on uniform ``theta_o`` (rad)."""
    binx = np.digitize(np.degrees(theta_o), edges_deg) - 1
    dth = float(theta_o[1] - theta_o[0])
    flat = np.asarray(p).reshape(-1, p.shape[-1])
    return (_binned(flat, binx, edges_deg.size - 1) * dth).reshape(*p.shape[:-1], -1)


def ensemble_metrics(ds, treatment: str, *, threshold: float = 0.01) -> dict[str, Any]:
    """Energy and per-bin agreement of one treatment in a :func:`gaussian_ensemble`.

    Bins are 15 degrees wide and centred on the specular direction (:func:`specular_bins`):
    the specular bin holds the coherent peak, whose diffuse part cannot be separated from it to
    better than the speckle noise, so it is compared in total power; every other bin holds
    only diffuse power (the window's coherent side lobes there are below 1e-5 of the peak).

    Returns
    -------
    dict
        ``energy_ratio`` (state, theta_i): method / exact total albedo; ``bin_ratio`` (state,
        theta_i) list of arrays: method / exact energy per bin, NaN where the exact bin holds
        no more than ``threshold`` of the incident power; ``bin_noise``: standard error of the
        exact bin energies over the realisations, relative; ``ratio_noise``: standard error of
        ``bin_ratio`` (delta method over the realisations); ``bin_edges_deg`` per theta_i;
        ``worst_bin`` (state, theta_i): largest ``|bin_ratio - 1|``; ``diffuse_fraction``
        (state, theta_i): exact diffuse albedo (all angles, coherent part removed).
    """
    to = ds["theta_o"].values
    m = ds.sizes["realisation"]
    corr = m / (m - 1.0)
    rt = ds["rigorous_total"].values
    rc = ds["rigorous_coherent"].values
    mt = ds["method_total"].sel(treatment=treatment).values
    dth = float(to[1] - to[0])
    e_r = rt.sum(axis=-1) * dth
    e_m = mt.sum(axis=-1) * dth
    n_st, n_ti = rt.shape[:2]
    ratios = [[None] * n_ti for _ in range(n_st)]
    noises = [[None] * n_ti for _ in range(n_st)]
    edges_all = []
    worst = np.zeros((n_st, n_ti))
    rb = ds["rigorous_bins"].values  # (realisation, state, theta_i, fine bin)
    mb = ds["method_bins"].sel(treatment=treatment).values
    fine = ds["bin"].values
    ratio_noise = [[None] * n_ti for _ in range(n_st)]
    for jt, t in enumerate(ds["theta_i"].values):
        edges = specular_bins(float(t))
        edges_all.append(edges)
        r_b = bin_energies(rt[:, jt], to, edges)
        m_b = bin_energies(mt[:, jt], to, edges)
        for js in range(n_st):
            sig = r_b[js] > threshold
            with np.errstate(invalid="ignore", divide="ignore"):
                ratio = np.where(sig, m_b[js] / r_b[js], np.nan)
            ratios[js][jt] = ratio
            which = np.digitize(fine, edges) - 1
            per = np.stack([rb[:, js, jt][:, which == j].sum(axis=1)
                            for j in range(edges.size - 1)], axis=1)
            per_m = np.stack([mb[:, js, jt][:, which == j].sum(axis=1)
                              for j in range(edges.size - 1)], axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                noises[js][jt] = np.std(per, axis=0, ddof=1) / math.sqrt(m) / np.mean(per, axis=0)
                # standard error of the ratio of means (delta method; the speckle of the two
                # is correlated because they see the same profiles)
                rel = per_m / per_m.mean(axis=0) - per / per.mean(axis=0)
                ratio_noise[js][jt] = (np.mean(per_m, axis=0) / np.mean(per, axis=0)
                                       * np.std(rel, axis=0, ddof=1) / math.sqrt(m))
            worst[js, jt] = np.nanmax(np.abs(ratio - 1.0), initial=0.0)
    diffuse = corr * (rt - rc)
    return {"energy_ratio": e_m / e_r, "bin_ratio": ratios, "bin_noise": noises,
            "ratio_noise": ratio_noise,
            "bin_edges_deg": edges_all, "worst_bin": worst,
            "diffuse_fraction": diffuse.sum(axis=-1) * dth}
