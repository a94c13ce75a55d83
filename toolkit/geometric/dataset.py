"""The geometric-optics lobe of a height map as a Dataset laid out like the wave route's."""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np

from ..errors import ScatterkitValueError, ScatterkitWarning
from ..heightmap import HeightMap, window_2d
from ..regime import energy_variables
from .facets import facet_albedo, facet_brdf, gridded_brdf
from .limits import COHERENT_FRACTION_LIMIT, ROUTE_LIMITS, SOURCE_BLUR_LIMIT
from .slopes import SlopeDistribution, facet_slopes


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

    from .. import __version__
    from ..heightmap import source_sha256
    from ..lobe import dataset_layout, direction_grid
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
    from ..polarization import fresnel_reflectance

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
            # the facet model is the tangent-plane one: all of each value is Kirchhoff's (the
            # wave route's variable for its "auto" treatment; the Mueller output reads it)
            "kirchhoff_share": (dims3, np.ones(shape, dtype=np.float32),
                                {"units": "1", "long_name": "share of brdf carried by the "
                                 "tangent-plane (Kirchhoff) term: all of it (facet optics)"}),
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
    from ..products import patch_preview  # what a viewer needs to draw the patch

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
