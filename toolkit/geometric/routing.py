"""Choosing between the wave route and geometric optics, and saying why."""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from ..errors import ScatterkitValueError, ScatterkitWarning, SteepSurfaceError
from ..heightmap import HeightMap, level, window_2d
from .dataset import _coherent_fraction, _preprocessing_attrs, brdf
from .limits import (
    _IN_WAVE_ROUTE,
    COHERENT_FRACTION_LIMIT,
    GEOMETRIC_UPSAMPLING_MIN,
    STEP_MASK_FRACTION,
    WAVE_FFT_BYTES_LIMIT,
)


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
    from ..spectra import SpectralSampling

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


def heavy_upsampling(surface: HeightMap, source: Any, kwargs: dict[str, Any]
                      ) -> tuple[int, float] | None:
    """(factor, bytes of one padded FFT array) when the wave route would upsample the map and
    one complex64 FFT of the upsampled, zero-padded field exceeds WAVE_FFT_BYTES_LIMIT; None
    otherwise (no upsampling, a moderate one, or more than the engine allows, which raises)."""
    from .. import _fft
    from ..response import MAX_UPSAMPLED_POINTS

    found = _upsampling_needed(surface, source, kwargs)
    if found is None or found[2] <= 2:  # a phase step of at most pi needs no upsampling
        return None
    factor = found[2]
    rows, cols = surface.shape
    if rows * cols * factor**2 > MAX_UPSAMPLED_POINTS:
        return None
    nbytes = 8.0 * _fft.next_fast_len(2 * rows * factor) * _fft.next_fast_len(2 * cols * factor)
    return (factor, nbytes) if nbytes > WAVE_FFT_BYTES_LIMIT else None


def rough_and_upsampled(surface: HeightMap, source: Any, kwargs: dict[str, Any]
                         ) -> tuple[int, float, float] | None:
    """(upsampling factor, coherent fraction at 550 nm, Rayleigh parameter) when the wave route
    would upsample the map by at least GEOMETRIC_UPSAMPLING_MIN and the surface is rough
    (coherent fraction :math:`|\\langle e^{-i\\gamma h}\\rangle_{w^2}|^2` at
    :math:`\\gamma = 2k\\cos\\theta_i`, 550 nm, below COHERENT_FRACTION_LIMIT); else None."""
    from ..response import MAX_UPSAMPLED_POINTS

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
    from ..spectra import SpectralSampling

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
    rough = rough_and_upsampled(surface, source, kwargs)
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
        heavy = heavy_upsampling(surface, source, kwargs)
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
