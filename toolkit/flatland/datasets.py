"""Flatland products: agreement figures, broadband curves, built-in profiles, the Dataset."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..errors import ScatterkitValueError
from ..heightmap import HeightMap
from ..spectra import SpectralSampling
from .inputs import angle_grid, as_angles
from .method import flatland_brdf
from .truth import ground_truth_brdf, radiator_positions


# -- comparison, colour ------------------------------------------------------------------------
def agreement(method: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Agreement of two curves normalised to their own maxima.

    Returns
    -------
    dict
        ``max_abs`` (largest absolute difference of the normalised curves), ``rms`` (its root
        mean square over the samples), ``peak_ratio`` (max method / max truth).
    """
    a = np.asarray(method, dtype=np.float64)
    b = np.asarray(truth, dtype=np.float64)
    d = a / a.max() - b / b.max()
    return {"max_abs": float(np.abs(d).max()), "rms": float(np.sqrt(np.mean(d * d))),
            "peak_ratio": float(a.max() / b.max())}


def broadband_curves(brdf: np.ndarray, sampling: SpectralSampling,
                     illuminant: str = "D65") -> dict[str, np.ndarray]:
    """Linear sRGB channels and luminance of a spectral flatland BRDF under an illuminant.

    Parameters
    ----------
    brdf : (L, A) ndarray of float
        BRDF in 1/rad per wavelength of ``sampling``.
    sampling : SpectralSampling
        The spectral bins (weights are bin integrals of illuminant times CMFs).
    illuminant : str
        Source spectrum (default D65).

    Returns
    -------
    dict of (A,) ndarray
        ``"R"``, ``"G"``, ``"B"`` (linear sRGB, relative) and ``"Y"`` (luminance-weighted BRDF,
        1/rad).
    """
    from ..measurement import brdf_luminance, brdf_to_xyz, xyz_to_srgb

    f = np.asarray(brdf, dtype=np.float64).T  # (A, L)
    rgb = xyz_to_srgb(brdf_to_xyz(f, sampling, illuminant), encode=False)
    return {"R": rgb[:, 0], "G": rgb[:, 1], "B": rgb[:, 2],
            "Y": brdf_luminance(f, sampling, illuminant)}


# -- built-in profiles --------------------------------------------------------------------------
@dataclass(frozen=True)
class BuiltinProfile:
    """A built-in validation profile: a deterministic synthetic surface and its material."""

    name: str
    material: str
    description: str
    make: Callable[[], HeightMap]


def _scratched_aluminium() -> HeightMap:
    from ..synth import scratched_surface

    hm = scratched_surface((4, 1024), 0.125e-6, 80e-9, 1.5e-6, 1.2e5, angle_rad=math.pi / 2,
                           roughness_rms_m=3e-9, roughness_correlation_length_m=0.5e-6, seed=7)
    return hm.with_heights(hm.heights_m[:1])


def _rough_gold() -> HeightMap:
    from ..synth import gaussian_random_surface

    return gaussian_random_surface((1, 1024), 0.125e-6, 40e-9, 1.0e-6, seed=11)


#: Built-in validation cases (paper Fig. 7: a scratched surface and a rough gold surface).
BUILTIN_PROFILES: dict[str, BuiltinProfile] = {
    "scratched-aluminium": BuiltinProfile(
        "scratched-aluminium", "aluminium",
        "1024 samples at 0.125 um (128 um): Gaussian scratches 80 nm deep, 1.5 um wide, "
        "1.2e5 per metre, on 3 nm rms / 0.5 um roughness; seed 7",
        _scratched_aluminium),
    "rough-gold": BuiltinProfile(
        "rough-gold", "gold",
        "1024 samples at 0.125 um (128 um): Gaussian random profile, 40 nm rms, 1 um "
        "correlation length; seed 11",
        _rough_gold),
}


def builtin_profile(name: str) -> BuiltinProfile:
    """The built-in case ``name`` (a key of :data:`BUILTIN_PROFILES`)."""
    try:
        return BUILTIN_PROFILES[name]
    except KeyError:
        raise ScatterkitValueError(
            f"unknown built-in profile {name!r}; expected one of {', '.join(BUILTIN_PROFILES)}"
        ) from None


# -- datasets -------------------------------------------------------------------------------------
def _attrs(theta_i_rad, radius_m, distance_m, material, window, mapping, curvature, dx, n,
           extra: dict[str, Any] | None = None, polarization: str = "auto",
           polarization_state: str = "s") -> dict[str, Any]:
    a = {
        "theta_i_rad": float(theta_i_rad), "source_radius_m": float(radius_m),
        "source_distance_m": float(distance_m), "material": str(material),
        "window": window, "source_mapping": mapping, "curvature": int(bool(curvature)),
        "pitch_m": float(dx), "n_samples": int(n), "profile_length_m": float(n * dx),
        "source_kernel": "disk (semicircle), mu = 2 J1(v)/v",
        "polarisation": str(polarization_state), "polarization_treatment": str(polarization),
        "reference": "Steinberg & Yan 2021, ACM TOG 40(4), Sec. 8.2",
    }
    a.update(extra or {})
    return a


def flatland_dataset(
    profile: HeightMap,
    material: Any,
    *,
    theta_i_rad: float = math.radians(30.0),
    sampling: SpectralSampling | None = None,
    theta_o_rad: Any = None,
    source_radius_m: float = 1e-3,
    source_distance_m: float = 0.05,
    window: str = "hann",
    source_mapping: Literal["paraxial", "exact"] = "exact",
    curvature: bool = False,
    ground_truth: bool = False,
    radiator_pitch_m: float = 8e-6,
    progress: Callable[[int, int], None] | None = None,
    polarization: Literal["auto", "church", "kirchhoff"] = "auto",
    polarization_state: Literal["s", "p", "natural"] = "s",
):
    """The method curve (and optionally the ground truth) as an :class:`xarray.Dataset`.

    ``polarization`` and ``polarization_state`` as for :func:`flatland_brdf` (the ground truth
    uses the same treatment).

    Returns
    -------
    xarray.Dataset
        ``brdf`` (method only) or ``brdf_method`` and ``brdf_ground_truth``, dims
        ``(wavelength, theta_o)`` in 1/rad; coordinates ``wavelength`` (m), ``theta_o`` (rad);
        attributes record every parameter and the timings (s).
    """
    import xarray as xr

    from ..materials import Material

    mat = Material.resolve(material)
    sampling = sampling or SpectralSampling.uniform()  # the library default, 380-730 nm
    to = angle_grid() if theta_o_rad is None else as_angles(theta_o_rad)
    wl = sampling.wavelengths_m
    eps = mat.permittivity(wl)
    common = dict(source_radius_m=source_radius_m, source_distance_m=source_distance_m,
                  window=window)
    t0 = time.perf_counter()
    pol = dict(polarization=polarization, polarization_state=polarization_state)
    f_m = flatland_brdf(profile, theta_i_rad, to, wl, eps, source_mapping=source_mapping,
                        curvature=curvature, **common, **pol)
    t_method = time.perf_counter() - t0
    coords = {"wavelength": ("wavelength", wl, {"units": "m"}),
              "theta_o": ("theta_o", to, {"units": "rad", "long_name": "signed outgoing angle"}),
              "wavelength_bin_edges": ("wavelength_edge", sampling.edges_m, {"units": "m"})}
    var_attrs = {"units": "1/rad",
                 "long_name": f"flatland BRDF ({polarization_state}, {polarization} treatment)"}
    extra = {"method_time_s": t_method, "profile_source": str(profile.source or "")}
    extra.update({f"profile_{k}": v for k, v in dict(profile.metadata).items()
                  if isinstance(v, int | float | str) and not isinstance(v, bool)})
    if not ground_truth:
        return xr.Dataset({"brdf": (("wavelength", "theta_o"), f_m, var_attrs)}, coords=coords,
                          attrs=_attrs(theta_i_rad, source_radius_m, source_distance_m, mat.name,
                                       window, source_mapping, curvature, profile.pitch_x_m,
                                       profile.shape[1], extra, **pol))
    t0 = time.perf_counter()
    f_g = ground_truth_brdf(profile, theta_i_rad, to, wl, eps, radiator_pitch_m=radiator_pitch_m,
                            progress=progress, **common, **pol)
    extra["ground_truth_time_s"] = time.perf_counter() - t0
    extra["radiator_pitch_m"] = float(radiator_pitch_m)
    extra["n_radiators"] = int(radiator_positions(theta_i_rad, source_radius_m,
                                                  source_distance_m, radiator_pitch_m).shape[0])
    return xr.Dataset(
        {"brdf_method": (("wavelength", "theta_o"), f_m, var_attrs),
         "brdf_ground_truth": (("wavelength", "theta_o"), f_g, var_attrs)},
        coords=coords,
        attrs=_attrs(theta_i_rad, source_radius_m, source_distance_m, mat.name, window,
                     source_mapping, curvature, profile.pitch_x_m, profile.shape[1], extra,
                     **pol))


def validation_dataset(profile: HeightMap, material: Any, **options: Any):
    """:func:`flatland_dataset` with the ground truth, plus agreement figures in the attributes.

    The attributes ``agreement_<curve>_{max_abs,rms,peak_ratio}`` compare the broadband
    curves (R, G, B, Y) under D65, each normalised to its maximum (:func:`agreement`).
    """
    ds = flatland_dataset(profile, material, ground_truth=True, **options)
    sampling = SpectralSampling(ds["wavelength_bin_edges"].values, ds["wavelength"].values)
    cm = broadband_curves(ds["brdf_method"].values, sampling)
    cg = broadband_curves(ds["brdf_ground_truth"].values, sampling)
    for key in cm:
        for name, value in agreement(cm[key], cg[key]).items():
            ds.attrs[f"agreement_{key}_{name}"] = value
    return ds


def summary_lines(ds: Sequence[Any] | Any) -> list[str]:
    """One-line human summaries of a validation dataset (used by the CLI)."""
    a = ds.attrs
    lines = [f"method {a['method_time_s']:.3f} s"]
    if "ground_truth_time_s" in a:
        lines[0] += (f", ground truth {a['ground_truth_time_s']:.1f} s "
                     f"({a['n_radiators']} radiators)")
        for key in ("R", "G", "B", "Y"):
            lines.append(
                f"{key}: max |diff| {100 * a[f'agreement_{key}_max_abs']:.2f} %, RMS "
                f"{100 * a[f'agreement_{key}_rms']:.3f} %, peak ratio "
                f"{a[f'agreement_{key}_peak_ratio']:.4f}")
    return lines
