"""The evaluation entry point on a precomputed response: methods, refinement, level pairs."""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np

from ..errors import SamplingWarning, ScatterkitValueError
from ..regime import energy_normalisation
from ..response import FrequencyResponse
from ..treatment import check_treatment
from .exact import _evaluate_exact
from .grid import MODELS, REFINE_BELOW_BINS, Lobe
from .levels import _evaluate_levels
from .treatments import _compensate

#: Evaluation methods of the lobe (see the module docstring).
BRDF_METHODS = {"levels": _evaluate_levels, "exact": _evaluate_exact}


def evaluate(
    response: FrequencyResponse,
    *,
    source_ratio: float,
    wavelengths_m: Any,
    directions: tuple[np.ndarray, np.ndarray],
    eps: Any,
    kernel: str = "ball",
    model: str = "rr",
    method: str = "levels",
    interpolation: str = "cubic",
    refine: int | None = None,
    progress: Any = None,
    normalise_energy: bool = False,
    curvature: str = "auto",
    source_distance_m: float | None = None,
    polarization: str = "church",
) -> Lobe:
    """Evaluate the BRDF of a prepared patch for one source at a list of directions.

    Parameters
    ----------
    response : FrequencyResponse
        Source-independent part (surface, incidence, window, levels).
    source_ratio : float
        :math:`\\rho/s`, the source radius over its distance (0 = a point source, coherent).
    wavelengths_m : (n_wavelengths,) array_like
        Vacuum wavelengths, metres, inside ``response.wavelength_range_m``.
    directions : (ex, ey)
        Direction cosines of the outgoing directions in the map frame, each (n_directions,).
    eps : (n_wavelengths,) array_like of complex
        Relative permittivity of the material at each wavelength.
    kernel : {"ball", "disk"}
        Source model.
    model : {"rr", "paper"}
        Normalised (default) or paper-literal obliquity (module docstring).
    method : {"levels", "exact"}
        Evaluation route (:data:`BRDF_METHODS`).
    interpolation : {"cubic", "linear"}
        Interpolation of the smoothed lobe from the FFT grid to the directions.
    refine : {1, 2}, optional
        Evaluate the smoothed lobe on a twice finer grid (4x the FFT work). Default: 2 when the
        source kernel spans fewer than :data:`REFINE_BELOW_BINS` bins of a twice-padded grid
        at the longest wavelength (see :func:`_evaluate_levels`).
    normalise_energy : bool
        Where the same lobe's albedo for a perfect conductor exceeds 1, give the lobe the
        energy of the tangent-plane model (:func:`scatterkit.regime.energy_normalisation`).
        Default False
        here (the discretised Eq. 44 itself); :func:`brdf` does it by default. The white
        albedo is in ``diagnostics["white_albedo"]`` either way. With the treatments other
        than ``"church"`` it is the energy compensation of
        :func:`scatterkit.treatment.energy_compensation` instead (the flatland engine's rule,
        applied to the non-first-order part; ``diagnostics["energy_compensation"]``).
    polarization : {"church", "auto", "kirchhoff"}
        Polarisation and obliquity treatment (:mod:`scatterkit.treatment`): Church's
        :math:`C\\bar Q` (default here: Eq. 44 as the paper writes it), the tangent-plane factor
        with the patch's Smith shadowing-masking, or their bridge by the Rayleigh parameter
        (the default of :func:`brdf`).
    curvature : {"auto", "on", "off"}
        Wavefront curvature of the source at ``source_distance_m`` (:mod:`scatterkit.curvature`,
        registry ``CURVATURE_MODES``): ``"auto"`` applies it where its phase at the patch edge
        exceeds ``AUTO_PHASE_RAD`` (0.1 rad) at the shortest wavelength; without a distance
        "auto" leaves it off. Both methods carry it. The
        decision is in ``diagnostics`` (``curvature_applied``, ``curvature_phase_edge_rad``,
        ``curvature_reason``).
    source_distance_m : float, optional
        Distance of the source centre, m (only the curvature uses it; the far-field lobe
        depends on ``source_ratio`` alone).

    Returns
    -------
    Lobe
    """
    if model not in MODELS:
        raise ScatterkitValueError(f"unknown model {model!r}; expected one of {MODELS}")
    if method not in BRDF_METHODS:
        raise ScatterkitValueError(f"unknown method {method!r}; expected {tuple(BRDF_METHODS)}")
    check_treatment(polarization)
    ratio = float(source_ratio)
    if not (0.0 <= ratio < 1.0):
        raise ScatterkitValueError(
            f"source radius / distance must lie in [0, 1): the source must not enclose the "
            f"surface (got {ratio})"
        )
    wl = np.atleast_1d(np.asarray(wavelengths_m, dtype=float))
    lo, hi = response.wavelength_range_m
    if wl.min() < lo * (1 - 1e-9) or wl.max() > hi * (1 + 1e-9):
        raise ScatterkitValueError(
            f"wavelengths {wl.min():.4g}..{wl.max():.4g} m lie outside the range "
            f"{lo:.4g}..{hi:.4g} m the frequency response was computed for"
        )
    ex = np.asarray(directions[0], dtype=float).ravel()
    ey = np.asarray(directions[1], dtype=float).ravel()
    eps_arr = np.broadcast_to(np.asarray(eps, dtype=complex), wl.shape)
    if refine is None:
        refine = _auto_refine(response, ratio, float(wl.max()), kernel)
    if refine not in (1, 2):
        raise ScatterkitValueError(f"refine must be 1 or 2, got {refine!r}")
    t0 = time.perf_counter()
    # -- issue 15: the wavefront curvature of a near source (scatterkit.curvature) ---------------
    from ..curvature import curvature_decision, evaluate_curved

    fld0 = response.field
    bend = curvature_decision(
        curvature, size_m=(fld0.heights_m.shape[1] * fld0.pitch_x_m,
                           fld0.heights_m.shape[0] * fld0.pitch_y_m),
        theta_i_rad=response.theta_i_rad, phi_i_rad=response.phi_i_rad,
        wavelength_min_m=float(wl.min()), distance_m=source_distance_m, source_ratio=ratio)
    if bend.applied:
        values, albedo, extras = evaluate_curved(
            BRDF_METHODS[method], response, distance_m=float(bend.distance_m),
            wavelengths_m=wl, eps=eps_arr, ratio=ratio, ex=ex, ey=ey, kernel=kernel,
            model=model, progress=progress, interpolation=interpolation, refine=refine,
            polarization=polarization)
    else:
        values, albedo, extras = BRDF_METHODS[method](
            response, ratio=ratio, wavelengths_m=wl, ex=ex, ey=ey, eps=eps_arr, kernel=kernel,
            model=model, progress=progress, interpolation=interpolation, refine=refine,
            polarization=polarization,
        )
    # -- end of issue 15
    from ..polarization import fresnel_reflectance

    gamma_s = 4 * math.pi / wl * math.cos(response.theta_i_rad)
    coh = response.coherent_mean(gamma_s)
    spec = fresnel_reflectance(response.theta_i_rad, eps_arr) * np.abs(coh) ** 2
    counts = dict(extras["counts"])
    white = np.asarray(extras.get("white_albedo", np.full(wl.size, np.nan)), dtype=float)
    facet = np.asarray(extras.get("facet_albedo", np.full(wl.size, np.nan)), dtype=float)
    if polarization == "church":
        scale = (energy_normalisation(albedo, white, facet) if normalise_energy
                 else np.ones(wl.size))
        values = values / scale[:, None]
        albedo = albedo / scale
        spec = spec / scale  # the coherent part of the lobe is scaled with it
    else:  # issue 15: the flatland engine's compensation of the non-first-order part
        values, albedo, spec, comp = _compensate(response, polarization, model, extras, values,
                                                 albedo, spec, normalise_energy, wl, ex, ey,
                                                 eps_arr)
        scale = comp.pop("energy_normalisation")
        counts.update(comp)
    counts.update(white_albedo=white, facet_albedo=facet, energy_normalisation=scale,
                  energy_normalised_wavelengths=int(np.sum(scale > 1.0)),
                  polarization_treatment=polarization)
    counts.update(curvature_applied=bool(bend.applied),
                  curvature_phase_edge_rad=float(bend.phase_edge_rad),
                  curvature_reason=bend.reason, curvature_decision=bend)
    rel = extras["rel_error"]
    spec = np.asarray(spec, dtype=float)
    clipped = np.asarray(counts.get("energy_compensation_clipped", False), dtype=bool)
    if polarization == "auto" and normalise_energy and clipped.any():
        # issue 15: where the compensation reaches its bound, the bridge's split has failed
        # (Church's first-order factor alone carries about all the energy a conductor has, or
        # more: rough metals near grazing incidence, where its p factor grows like
        # 1/cos theta_i); those wavelengths take the tangent-plane treatment instead, whose
        # energy is right there (docs/regime-map.md 2b), counted and warned; "auto" is
        # compensated per incident state and falls back where either state's factor is at
        # its bound (its energy_compensation_nu_s/_p stay those of "auto", saying which)
        sel = np.flatnonzero(np.broadcast_to(clipped, wl.shape))
        alt = evaluate(response, source_ratio=ratio, wavelengths_m=wl[sel],
                       directions=(ex, ey), eps=eps_arr[sel], kernel=kernel, model=model,
                       method=method, interpolation=interpolation, refine=refine,
                       normalise_energy=True, curvature=curvature,
                       source_distance_m=source_distance_m, polarization="kirchhoff")
        values, albedo = values.copy(), np.asarray(albedo, dtype=float).copy()
        values[sel], albedo[sel], spec[sel] = alt.brdf, alt.albedo, alt.albedo_specular
        if rel is not None and alt.rel_error is not None:
            rel = rel.copy()
            rel[sel] = alt.rel_error
        for key, val in alt.diagnostics.items():
            mine = counts.get(key)
            if (key != "energy_compensation_clipped" and isinstance(mine, np.ndarray)
                    and isinstance(val, np.ndarray) and mine.ndim >= 1
                    and mine.shape[0] == wl.size and val.shape[0] == sel.size):
                mine = mine.astype(np.result_type(mine, val), copy=True)
                mine[sel] = val
                counts[key] = mine
        counts["treatment_fallback"] = np.isin(np.arange(wl.size), sel)
        counts["treatment_fallback_wavelengths"] = int(sel.size)
    return Lobe(brdf=values, albedo=albedo, albedo_specular=spec,
                valid=np.isfinite(values), seconds=time.perf_counter() - t0,
                rel_error=rel, diagnostics=counts)


def level_pairs(resp: FrequencyResponse, wavelengths_m: Any) -> np.ndarray:
    """Number of gamma levels (hence Hermitian FFTs) each wavelength needs in the fast route.

    A wavelength's directions span :math:`\\gamma \\in [k\\cos\theta_i, k(1+\\cos\theta_i)]`; each
    needs the cubic stencil around it.
    """
    wl = np.atleast_1d(np.asarray(wavelengths_m, dtype=float))
    k = 2 * np.pi / wl
    ci = math.cos(resp.theta_i_rad)
    g0, dg = float(resp.gamma_levels_per_m[0]), resp.gamma_step_per_m
    lo = np.maximum(np.floor((k * ci - g0) / dg), 1) - 1
    # the cubic stencil j1 - 1 .. j1 + 2 and one level more for the error estimate
    hi = np.minimum(np.floor((k * (ci + 1) - g0) / dg), resp.n_levels - 4) + 3
    return (hi - lo + 1).astype(int)


def _auto_refine(resp: FrequencyResponse, ratio: float, wavelength_max_m: float,
                 kernel: str) -> int:
    del kernel  # both kernels have a sharp edge
    rows, cols = resp.field.heights_m.shape
    pad = min(resp.fft_shape[0] / rows, resp.fft_shape[1] / cols)
    if pad >= 3.5:
        return 1  # the stored grid is already oversampled
    span = min(resp.fft_shape[1] * resp.field.pitch_x_m, resp.fft_shape[0] * resp.field.pitch_y_m)
    # the source image is foreshortened by cos(theta_i) along the plane of incidence
    kernel_bins = ratio * math.cos(resp.theta_i_rad) * span / wavelength_max_m
    return 2 if kernel_bins < REFINE_BELOW_BINS else 1


def check_patch_vs_coherence(hm_size_m: tuple[float, float], coherence_radius_m: float) -> None:
    """Warn when the patch is smaller than about 5 coherence radii (a speckle pattern)."""
    size = min(hm_size_m)
    if coherence_radius_m > 0 and size < 5 * coherence_radius_m:
        warnings.warn(
            f"the patch ({size * 1e6:.3g} um) is smaller than 5 coherence radii "
            f"({coherence_radius_m * 1e6:.3g} um each): the result is the speckle pattern of "
            "this patch, not a representative BRDF; use a larger patch or average several",
            SamplingWarning,
            stacklevel=3,
        )
