"""The one-call API: a height map and a source to a lobe Dataset, its layout and its summary."""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np

from ..errors import SamplingWarning, ScatterkitValueError
from ..heightmap import HeightMap, source_sha256
from ..regime import (
    energy_attrs,
    energy_summary,
    energy_variables,
    lobe_regime_checked,
    regime_summary,
)
from ..response import FrequencyResponse
from ..treatment import check_treatment
from .engine import _auto_refine, check_patch_vs_coherence, evaluate, level_pairs
from .grid import DEFAULT_POLARIZATION, direction_grid


# -- the one-call API: scatterkit.brdf -------------------------------------------------------
def _progress_bar(total: int, enabled: bool):
    if not enabled or total < 8:
        return None, lambda: None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(TextColumn("BRDF"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                   TimeRemainingColumn(), transient=True)
    task = bar.add_task("lobe", total=total)
    bar.start()
    return (lambda: bar.advance(task)), bar.stop


def brdf(
    surface: Any,
    source: Any,
    *,
    material: Any = "aluminium",
    wavelengths: Any = None,
    resolution: int = 256,
    directions: tuple[np.ndarray, np.ndarray] | None = None,
    model: str = "rr",
    window: str = "hann",
    rtol: float = 0.01,
    method: str = "levels",
    refine: int | None = None,
    response: FrequencyResponse | None = None,
    progress: bool = False,
    normalise_energy: bool = True,
    polarimetric: bool = False,
    stokes: Any = None,
    curvature: str = "auto",
    polarization: str = DEFAULT_POLARIZATION,
) -> Any:
    """BRDF of a surface patch under a natural source, as an xarray Dataset (Eqs. 42-44).

    Parameters
    ----------
    surface : HeightMap or path
        The measured patch (a path is read with :func:`scatterkit.data_formats.read`).
    source : NaturalSource
        Radius and distance (metres), incidence ``theta_i_rad`` and ``phi_i_rad`` (azimuth of
        the direction toward the source from the map's +x axis: with ``phi_i_rad = 0`` the
        source is on the +x side and the mirror direction is ``u = -sin(theta_i)``, ``v = 0``),
        spectrum (default D65) and kernel (``"ball"`` default, ``"disk"``).
    material : Material, str, complex or float
        Anything :meth:`scatterkit.materials.Material.resolve` accepts (name, index, CSV).
    wavelengths : SpectralSampling, str, float or array, optional
        Spectral sampling: default 32 bins over 380-730 nm; ``"400nm:700nm:16"``; one
        wavelength in metres; or an array of wavelengths in metres.
    resolution : int
        Samples per axis of the direction-cosine grid over [-1, 1]^2 (ignored when
        ``directions`` is given).
    directions : (u, v), optional
        Explicit outgoing directions (direction cosines, e.g. a goniometer's), each (n,).
    model : {"rr", "paper"}
        Normalised form (default) or the paper-literal obliquity, for comparison.
    window : {"hann", "blackman-harris", "tukey", "rectangular"}
        Window of the reflected field (the illuminated footprint).
    rtol : float
        Target relative error of the fast route against the exact evaluation at the 95th
        percentile of directions (sets the spacing of the gamma levels); the error actually
        reached at each direction is ``brdf_rel_error``.
    method : {"levels", "exact", "geometric"}
        Fast route (default) or brute force (small maps only) of the wave optics, or the
        geometric-optics (facet) route of :mod:`scatterkit.geometric`; a wave method falls back
        to the geometric route when the map cannot sample the reflected field (the ``route``
        and ``route_reason`` attributes say which route ran and why).
    refine : {1, 2}, optional
        Smoothing grid of the fast route (see :func:`evaluate`); default automatic. 2 costs
        four times the FFTs and reduces the interpolation error in steep parts of the lobe
        (the edge of the source image) by about five.
    response : FrequencyResponse, optional
        A precomputed source-independent part for this surface and incidence (reuse it across
        sources; see :class:`scatterkit.response.FrequencyResponse`).
    progress : bool
        Show a progress bar on long runs.
    normalise_energy : bool
        White-furnace normalisation (default True): where the albedo the same lobe has for a
        perfect conductor exceeds 1 (Church's factor beyond its validity), the lobe keeps its
        shape and takes the energy of the tangent-plane model, Fresnel's reflectance at the
        facet averaged over the conductor's normalised lobe (:func:`scatterkit.regime.
        energy_normalisation`; variables ``white_albedo``, ``energy_normalisation``). With
        the treatments other than ``"church"``: the energy compensation of the flatland
        engine (:func:`scatterkit.treatment.energy_compensation`; variable
        ``energy_compensation``).
    polarization : {"auto", "church", "kirchhoff"}
        Polarisation and obliquity treatment (:mod:`scatterkit.treatment`, default
        :data:`DEFAULT_POLARIZATION`): ``"church"`` is the paper's first-order factor
        :math:`C\\bar Q`, ``"kirchhoff"`` the tangent-plane factor (Fresnel at the half-vector
        facet) with the patch's own Smith shadowing-masking, ``"auto"`` their bridge by the
        Rayleigh parameter (Church's factor on the first-order part of the spectrum). Attribute
        ``polarization_treatment``; measured in docs/regime-map.md.
    polarimetric : bool
        Also the 4x4 Mueller-matrix BRDF ``mueller`` (``wavelength``, ``v``, ``u``, ``row``,
        ``col``) in 1/sr, SCATMECH's Stokes convention in the s/p frames of
        :mod:`scatterkit.polarization`; ``mueller[..., 0, 0]`` is ``brdf`` (default False;
        :func:`scatterkit.mueller.add_polarimetric`, docs/polarimetric.md).
    stokes : (4,) sequence of float, optional
        An incident Stokes vector (S0, S1, S2, S3): adds ``brdf_stokes`` (``wavelength``,
        ``v``, ``u``, ``stokes``) in 1/sr, the scattered Stokes BRDF per unit incident
        irradiance (the vector is normalised to S0 = 1).
    curvature : {"auto", "on", "off"}
        Wavefront curvature of the source at its distance (:mod:`scatterkit.curvature`):
        ``"auto"`` (default) applies the phase k|Omega' x r|^2/2s where it exceeds
        ``AUTO_PHASE_RAD`` (0.1 rad) at the middle of the patch edges; attributes
        ``curvature_applied``, ``curvature_phase_edge_rad``, ``curvature_reason`` and a
        summary line say what was done.

    Returns
    -------
    xarray.Dataset
        ``brdf`` (``wavelength``, ``v``, ``u``) in 1/sr for natural incident light and
        polarisation-blind detection, NaN where the direction is not propagating or not
        resolvable; ``brdf_rel_error`` (same dimensions, dimensionless): the route's estimate
        of :math:`|f - f_{exact}|/f` at each direction and wavelength, where :math:`f_{exact}`
        is ``method="exact"`` on the same discretised Eq. 44 (it does not include the modelling
        error of Eq. 44 itself; inf where the value is 0; measured coverage and over-estimate
        in docs/brdf-accuracy.md), with its median, 95th percentile and maximum in the
        attributes ``error_rel_*`` and the counts of the route's fallbacks and clamps
        (``clamped_negative_count``, ``coherent_*``, ``residual_*``);
        ``XYZ`` and ``sRGB`` (``v``, ``u``, ``channel``) under the source spectrum;
        ``brdf_luminance`` (``v``, ``u``) in 1/sr; ``albedo`` and ``albedo_specular``
        (``wavelength``); ``n`` and ``kappa`` of the material; attributes with the geometry,
        source, sampling and provenance. With explicit ``directions`` the angular dimensions
        are replaced by ``direction``.
    """
    # -- polarimetric output (issue 15, scatterkit.mueller): the scalar lobe, then its Mueller
    # form (every other parameter passed on as it came) ---------------------------------------
    if polarimetric or stokes is not None:
        scalar_kw = {k: v for k, v in locals().items()  # the parameters, nothing else yet
                     if k not in ("surface", "source", "polarimetric", "stokes")}
        from ..mueller import add_polarimetric, check_stokes

        if stokes is not None:
            check_stokes(stokes)  # refused before the run
        return add_polarimetric(brdf(surface, source, **scalar_kw), polarimetric=polarimetric,
                                stokes=stokes)
    # -- end of polarimetric output -------------------------------------------------------------
    # -- route hook (issue 19, scatterkit.geometric): method="geometric", and the geometric
    # route when the wave route cannot run (SteepSurfaceError); None continues below ---------
    from ..geometric import route

    check_treatment(polarization)
    routed = route(brdf, surface, source, method=method, response=response, material=material,
                   wavelengths=wavelengths, resolution=resolution, directions=directions,
                   model=model, window=window, rtol=rtol, refine=refine, progress=progress,
                   normalise_energy=normalise_energy, curvature=curvature,
                   polarization=polarization)
    if routed is not None:
        return routed
    # -- end of the route hook ------------------------------------------------------------------
    import xarray as xr

    from .. import __version__
    from ..materials import Material
    from ..measurement import brdf_luminance, brdf_to_xyz, xyz_to_srgb
    from ..spectra import SpectralSampling, resolve_spectrum

    t_start = time.perf_counter()
    if not isinstance(surface, HeightMap):
        from scatterkit.data_formats import read

        surface = read(surface)
    sampling = SpectralSampling.coerce(wavelengths)
    wl = np.asarray(sampling.wavelengths_m, dtype=float)
    mat = Material.resolve(material)
    index = np.asarray(mat.index(wl), dtype=complex)
    eps = index**2
    ratio = float(source.radius_m) / float(source.distance_m)
    theta_i, phi_i = float(source.theta_i_rad), float(source.phi_i_rad)
    d_c = float(source.coherence_radius(550e-9))
    check_patch_vs_coherence(surface.size_m, d_c)
    if response is None:
        response = FrequencyResponse.compute(
            surface, theta_i_rad=theta_i, phi_i_rad=phi_i,
            wavelength_range_m=(float(wl.min()), float(wl.max())), window=window, rtol=rtol,
            precompute=False,
        )
    elif (abs(response.theta_i_rad - theta_i) > 1e-12 or abs(response.phi_i_rad - phi_i) > 1e-12):
        raise ScatterkitValueError(
            "the precomputed response was made for another incidence; compute one for "
            f"theta_i = {math.degrees(theta_i):.4g} deg, phi_i = {math.degrees(phi_i):.4g} deg"
        )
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
    if refine is None and method == "levels":
        refine = _auto_refine(response, ratio, float(wl.max()), source.kernel)
    total = int(level_pairs(response, wl).sum()) if method == "levels" else wl.size
    tick, stop = _progress_bar(total, progress)
    try:
        lobe = evaluate(response, source_ratio=ratio, wavelengths_m=wl, directions=(ex, ey),
                        eps=eps, kernel=source.kernel, model=model, method=method,
                        refine=refine, progress=tick, normalise_energy=normalise_energy,
                        curvature=curvature, source_distance_m=float(source.distance_m),
                        polarization=polarization)
    finally:
        stop()
    resolvable = _resolvable_fraction(lobe.valid, ex, ey)
    _sampling_warnings(surface, resolvable, wl, theta_i, window)
    regime = lobe_regime_checked(surface, theta_i, wl, lobe, height_rms_m=response.field.sigma_m,
                                 source=source, treatment=polarization,
                                 curvature_applied=lobe.diagnostics.get("curvature_applied"))
    spectrum = resolve_spectrum(source.spectrum if source.spectrum is not None else "D65")
    values = lobe.brdf.T  # (n_dir, n_wl) for the colour functions
    xyz = brdf_to_xyz(values, sampling, spectrum)
    lum = brdf_luminance(values, sampling, spectrum)
    peak_y = np.nanmax(xyz[..., 1]) if np.isfinite(xyz[..., 1]).any() else 1.0
    srgb = xyz_to_srgb(xyz / (peak_y if peak_y > 0 else 1.0), encode=True, clip=True)
    fld = response.field
    attrs = {
        "theta_i_rad": theta_i,
        "phi_i_rad": phi_i,
        "source_radius_m": float(source.radius_m),
        "source_distance_m": float(source.distance_m),
        "source_kernel": source.kernel,
        "source_solid_angle_sr": float(source.solid_angle_sr),
        "coherence_radius_550nm_m": d_c,
        "material": mat.name,
        "model": model,
        "polarization_treatment": polarization,
        "method": method,
        "window": window,
        "rtol": rtol,
        "refine": int(refine or 1),
        "pixel_pitch_x_m": surface.pitch_x_m,
        "pixel_pitch_y_m": surface.pitch_y_m,
        "patch_size_x_m": surface.size_m[0],
        "patch_size_y_m": surface.size_m[1],
        "illuminated_area_m2": fld.area_w_m2,
        "height_rms_m": fld.sigma_m,
        "phase_upsampling": fld.upsampling,
        "gamma_levels": response.n_levels,
        "fft_shape": list(response.fft_shape),
        "error_estimate": "brdf_rel_error: estimated |brdf - exact| / brdf per direction "
                          "(see docs/brdf-accuracy.md)",
        "error_rel_median": _finite_stat(lobe.rel_error, np.median),
        "error_rel_p95": _finite_stat(lobe.rel_error, lambda a: np.percentile(a, 95)),
        "error_rel_max": _finite_stat(lobe.rel_error, np.max),
        "error_infinite_count": int(np.sum(np.isinf(lobe.rel_error)))
        if lobe.rel_error is not None else 0,
        "clamped_negative_count": int(lobe.diagnostics.get("clamped_negative", 0)),
        "coherent_pointwise_wavelengths": int(
            lobe.diagnostics.get("coherent_pointwise_wavelengths", 0)),
        "coherent_direct_points": int(lobe.diagnostics.get("coherent_direct_points", 0)),
        "coherent_grid_points": int(lobe.diagnostics.get("coherent_grid_points", 0)),
        "residual_direct_points": int(lobe.diagnostics.get("residual_direct_points", 0)),
        "residual_interpolated_points": int(
            lobe.diagnostics.get("residual_interpolated_points", 0)),
        "coherent_grid_reason": str(lobe.diagnostics.get("coherent_grid_reason", "")),
        **energy_attrs(lobe.diagnostics, lobe.albedo),
        **regime,
        **lobe.diagnostics["curvature_decision"].attrs(),
        "surface_file": str(surface.source or ""),
        "surface_sha256": source_sha256(surface),
        "spectrum": str(getattr(spectrum, "name", "")),
        "scatterkit_version": __version__,
        "runtime_s": 0.0,
        "Conventions": "u = e_x (map columns), v = e_y (map rows); SI units",
    }
    shape, dims3, dims_img, coords, img_shape = dataset_layout(
        wl, u, v, ex, ey, gridded=directions is None)
    ds = xr.Dataset(
        {
            "brdf": (dims3, lobe.brdf.reshape(shape),
                     {"units": "1/sr", "long_name": "BRDF, natural light, polarisation-blind"}),
            "XYZ": ((*dims_img, "channel"), xyz.reshape((*img_shape, 3)),
                    {"units": "1", "long_name": "relative CIE 1931 XYZ (white Lambertian Y=1)"}),
            "sRGB": ((*dims_img, "channel"), srgb.reshape((*img_shape, 3)),
                     {"units": "1", "long_name": "encoded sRGB, brightest direction Y = 1"}),
            "brdf_rel_error": (dims3, (lobe.rel_error if lobe.rel_error is not None else
                                       np.full(lobe.brdf.shape, np.nan)).reshape(shape),
                               {"units": "1", "long_name": "estimated relative error of brdf",
                                "description": ERROR_DESCRIPTION}),
            "brdf_luminance": (dims_img, lum.reshape(img_shape),
                               {"units": "1/sr", "long_name": "luminance-weighted BRDF"}),
            "albedo": ("wavelength", lobe.albedo,
                       {"units": "1", "long_name": "directional-hemispherical reflectance"}),
            "albedo_specular": ("wavelength", lobe.albedo_specular,
                                {"units": "1", "long_name": "specular (coherent) reflectance"}),
            **energy_variables(lobe.diagnostics),
            **({} if lobe.diagnostics.get("kirchhoff_share") is None else {
                "kirchhoff_share": (dims3, np.asarray(lobe.diagnostics["kirchhoff_share"],
                                                      dtype=np.float32).reshape(shape),
                                    {"units": "1", "long_name": "share of brdf carried by "
                                     "the tangent-plane (Kirchhoff) term of the treatment"})}),
            "resolvable_fraction": ("wavelength", resolvable,
                                    {"units": "1", "long_name": "fraction of the propagating "
                                     "directions inside the resolvable cone"}),
            "n": ("wavelength", index.real, {"units": "1", "long_name": "refractive index"}),
            "kappa": ("wavelength", index.imag, {"units": "1", "long_name": "extinction"}),
        },
        coords=coords,
        attrs=attrs,
    )
    from ..products import patch_preview  # what a viewer needs to draw the patch
    ds = ds.assign(patch_preview(surface))
    ds.attrs["runtime_s"] = time.perf_counter() - t_start
    return ds


#: What ``brdf_rel_error`` bounds (written into the variable's attributes).
ERROR_DESCRIPTION = (
    "estimate of |brdf - brdf_exact| / brdf, where brdf_exact is method='exact' on the same "
    "discretised Eq. 44 (same map, window, padding and source model; not the modelling error "
    "of Eq. 44 itself); sum of the interpolation error between directions (quintic minus cubic "
    "interpolant), the gamma-interpolation error (fourth difference over the levels), the "
    "float64 round-off floors of the transforms and the error of the coherent part; inf where "
    "the value is 0; NaN where brdf is NaN. Measured coverage in docs/brdf-accuracy.md"
)


def _finite_stat(a: np.ndarray | None, fn: Any) -> float:
    if a is None:
        return float("nan")
    v = a[np.isfinite(a)]
    return float(fn(v)) if v.size else float("nan")


#: Equivalent noise bandwidth of the windows (in bins of the unpadded grid).
_WINDOW_BANDWIDTH = {"rectangular": 1.0, "tukey": 1.2, "hann": 1.5, "blackman-harris": 2.0}


def _sampling_warnings(surface: HeightMap, frac: np.ndarray, wl: np.ndarray, theta_i: float,
                       window: str) -> None:
    """Warn when the pitch cuts the hemisphere or the patch is too small for grazing light."""
    if frac.size and float(frac.min()) < 0.99:
        need = float(wl.min()) / (2.0 * (1.0 + math.sin(theta_i)))
        warnings.warn(
            f"the pixel pitch ({max(surface.pitch_m) * 1e6:.3g} um) resolves only "
            f"{100 * float(frac.min()):.1f} % of the hemisphere at {float(wl.min()) * 1e9:.0f} nm: "
            "scatter beyond the resolvable cone is missing (NaN in the lobe, absent from the "
            f"albedo); the whole hemisphere needs a pitch of {need * 1e9:.0f} nm or finer",
            SamplingWarning,
            stacklevel=3,
        )
    size = min(surface.size_m)
    spread = _WINDOW_BANDWIDTH.get(window, 1.5) * float(wl.max()) / size
    if spread > 1.0 - math.sin(theta_i):
        warnings.warn(
            f"at {math.degrees(theta_i):.3g} deg the window's diffraction width "
            f"({spread:.3g} in direction cosine for a {size * 1e6:.3g} um patch) reaches past the "
            "horizon: part of the specular lobe is lost and the albedo is low; use a larger patch",
            SamplingWarning,
            stacklevel=3,
        )


def _resolvable_fraction(valid: np.ndarray, ex: np.ndarray, ey: np.ndarray) -> np.ndarray:
    prop = (ex * ex + ey * ey) < 1.0
    n = max(int(prop.sum()), 1)
    return valid[:, prop].sum(axis=1) / n


def dataset_layout(wavelengths_m: np.ndarray, u: np.ndarray, v: np.ndarray, ex: np.ndarray,
                   ey: np.ndarray, *, gridded: bool) -> tuple[tuple[int, ...], tuple[str, ...],
                                                            tuple[str, ...], dict, tuple[int, ...]]:
    """Dimensions and coordinates of a lobe Dataset (the wave and geometric routes share them).

    Parameters
    ----------
    wavelengths_m : (n_wavelengths,) ndarray
        Vacuum wavelengths, metres.
    u, v : (nu,), (nv,) ndarray
        Direction-cosine axes of a gridded lobe (``gridded=True``).
    ex, ey : (n_directions,) ndarray
        Direction cosines of a lobe at explicit directions (``gridded=False``).

    Returns
    -------
    shape, dims3, dims_img, coords, img_shape
        Shape and dimensions of the spectral variables (``brdf``), dimensions of the per-direction
        images (``brdf_luminance``), the coordinates (with ``channel``) and the image shape.
    """
    wl_coord = ("wavelength", wavelengths_m, {"units": "m", "long_name": "vacuum wavelength"})
    if gridded:
        shape = (wavelengths_m.size, v.size, u.size)
        dims3 = ("wavelength", "v", "u")
        dims_img = ("v", "u")
        coords = {"wavelength": wl_coord,
                  "u": ("u", u, {"units": "1", "long_name": "direction cosine e_x"}),
                  "v": ("v", v, {"units": "1", "long_name": "direction cosine e_y"})}
        img_shape = (v.size, u.size)
    else:
        shape = (wavelengths_m.size, ex.size)
        dims3 = ("wavelength", "direction")
        dims_img = ("direction",)
        coords = {"wavelength": wl_coord,
                  "u": ("direction", ex, {"units": "1", "long_name": "direction cosine e_x"}),
                  "v": ("direction", ey, {"units": "1", "long_name": "direction cosine e_y"})}
        img_shape = (ex.size,)
    coords["channel"] = ("channel", ["R", "G", "B"])
    return shape, dims3, dims_img, coords, img_shape


def lobe_summary(ds: Any) -> str:
    """A few human-readable lines about a lobe Dataset from :func:`brdf`."""
    wl = ds.wavelength.values
    mid = int(np.argmin(np.abs(wl - 550e-9)))
    albedo = float(ds.albedo[mid])
    spec = float(ds.albedo_specular[mid])
    d_c = ds.attrs["coherence_radius_550nm_m"]
    size = min(ds.attrs["patch_size_x_m"], ds.attrs["patch_size_y_m"])
    lines = [
        f"wrote lobe: {ds.brdf.shape} (wavelength x v x u), model {ds.attrs['model']}, "
        + (f"polarisation treatment {ds.attrs['polarization_treatment']}, "
           if "polarization_treatment" in ds.attrs else "")
        + f"window {ds.attrs['window']}",
        f"albedo at {wl[mid] * 1e9:.0f} nm: {albedo:.4f} (specular {spec:.4f}, "
        f"{100 * spec / albedo if albedo else 0:.1f} %)",
        f"albedo over the band: {float(ds.albedo.min()):.4f} .. {float(ds.albedo.max()):.4f}",
        f"coherence radius at 550 nm {d_c * 1e6:.3g} um vs patch {size * 1e6:.3g} um "
        f"({size / d_c:.1f} coherence radii)",
        f"resolvable cone: {100 * float(ds.resolvable_fraction.min()):.1f} % of the hemisphere "
        f"at the shortest wavelength",
    ]
    if "error_rel_median" in ds.attrs:
        lines.append(
            f"estimated relative error (brdf_rel_error): median {ds.attrs['error_rel_median']:.2g}"
            f", 95th percentile {ds.attrs['error_rel_p95']:.2g}; "
            f"{ds.attrs.get('clamped_negative_count', 0)} values clamped at 0")
    lines.extend(energy_summary(ds.attrs))
    lines.extend(regime_summary(ds.attrs))
    if "mueller" in ds or "brdf_stokes" in ds:  # issue 15: polarimetric output
        from ..mueller import polarimetric_summary

        lines.extend(polarimetric_summary(ds))
    from ..curvature import curvature_summary

    lines.extend(curvature_summary(ds.attrs))
    lines.append(f"runtime {ds.attrs['runtime_s']:.2f} s")
    return "\n".join(lines)
