"""Assembling the chunks into the table file (the polarimetric matrices included)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScatterkitValueError
from .spec import TableSpec


def _has_variable(path: Path, name: str) -> bool:
    try:
        import h5netcdf

        with h5netcdf.File(path, "r") as f:
            return name in f.variables
    except Exception:
        return False


def _mueller_treatment(spec: TableSpec) -> str:
    """The Mueller treatment of a table's entries (as :func:`scatterkit.mueller.treatment_of`)."""
    from ..mueller import MUELLER_FACTORS

    treatment = "paper" if spec.model == "paper" else str(getattr(spec, "polarization",
                                                                  "church"))
    if treatment not in MUELLER_FACTORS:
        raise ScatterkitValueError(
            f"a polarimetric table needs a treatment with a Mueller form "
            f"({', '.join(MUELLER_FACTORS)}), not {treatment!r} (its entries would need the "
            f"per-value tangent-plane share the lobes of scatterkit.brdf carry): pass "
            f"--polarization church or kirchhoff")
    return treatment


def _table_mueller(spec: TableSpec, brdf: np.ndarray) -> tuple[np.ndarray, str]:
    """``mueller`` of every entry (float32, 1/sr), from the entries' ``brdf`` (float32): the
    normalised Mueller factor of each (incidence, wavelength, direction), computed once for all
    the sources, times the entry; element (0, 0) is ``brdf`` itself."""
    from ..lobe import direction_grid
    from ..mueller import normalised_mueller, outgoing_angles

    treatment = _mueller_treatment(spec)
    _, n_src, n_wl, res, _ = brdf.shape
    u, v = direction_grid(res)
    uu, vv = np.meshgrid(u, v)
    eps = spec.eps
    out = np.empty((*brdf.shape, 4, 4), dtype=np.float32)
    for i, th in enumerate(spec.theta_i_rad):
        theta_o, phi_o = outgoing_angles(th, spec.phi_i_rad, uu, vv)
        for k in range(n_wl):
            norm = normalised_mueller(treatment, th, theta_o, phi_o, complex(eps[k]))
            for j in range(n_src):
                out[i, j, k] = brdf[i, j, k][..., None, None] * norm
                out[i, j, k, :, :, 0, 0] = brdf[i, j, k]
    return out, treatment


def _table_digest(path: Path) -> str | None:
    try:
        import h5netcdf

        with h5netcdf.File(path, "r") as f:
            value = f.attrs.get("sweep_digest")
    except Exception:
        return None
    return None if value is None else str(value)


def _assemble(output: Path, spec: TableSpec, results: dict, digest: str, hm: Any, *,
              polarimetric: bool = False) -> None:
    import xarray as xr

    from .. import __version__
    from ..lobe import ERROR_DESCRIPTION, direction_grid
    from ..measurement import brdf_luminance
    from ..spectra import SpectralSampling, resolve_spectrum

    th = np.asarray(spec.theta_i_rad)
    ratio = np.asarray(spec.source_ratio)
    wl = np.asarray(spec.wavelengths_m)
    res = spec.resolution
    brdf = np.empty((th.size, ratio.size, wl.size, res, res), dtype=np.float32)
    rel_err = np.empty((th.size, ratio.size, wl.size, res, res), dtype=np.float32)
    albedo = np.empty((th.size, ratio.size, wl.size))
    spec_alb = np.empty((th.size, wl.size))
    for i, src in spec.chunks():
        chunk = results[(i, src[0])]
        brdf[i, src[0]:src[-1] + 1] = chunk["brdf"]
        rel_err[i, src[0]:src[-1] + 1] = chunk["brdf_rel_error"]
        albedo[i, src[0]:src[-1] + 1] = chunk["albedo"]
        spec_alb[i] = chunk["albedo_specular"]
    sampling = SpectralSampling(np.asarray(spec.edges_m), wl)
    spectrum = resolve_spectrum(spec.spectrum)
    lum = brdf_luminance(np.moveaxis(brdf, 2, -1), sampling, spectrum).astype(np.float32)
    u, v = direction_grid(res)
    eps = spec.eps
    index = np.sqrt(eps)
    dist = (np.asarray(spec.source_distance_m) if spec.source_distance_m is not None
            else np.full(ratio.size, np.nan))
    ds = xr.Dataset(
        {
            "brdf": (("theta_i", "source_ratio", "wavelength", "v", "u"), brdf,
                     {"units": "1/sr",
                      "long_name": "BRDF, natural incident light, polarisation-blind"}),
            "brdf_rel_error": (("theta_i", "source_ratio", "wavelength", "v", "u"), rel_err,
                               {"units": "1", "long_name": "estimated relative error of brdf",
                                "description": ERROR_DESCRIPTION}),
            "brdf_luminance": (("theta_i", "source_ratio", "v", "u"), lum,
                               {"units": "1/sr", "long_name": "luminance-weighted BRDF",
                                "illuminant": str(getattr(spectrum, "name", spec.spectrum))}),
            "albedo": (("theta_i", "source_ratio", "wavelength"), albedo,
                       {"units": "1", "long_name": "directional-hemispherical reflectance"}),
            "albedo_specular": (("theta_i", "wavelength"), spec_alb,
                                {"units": "1", "long_name": "specular (coherent) reflectance"}),
            "n": ("wavelength", index.real, {"units": "1", "long_name": "refractive index"}),
            "kappa": ("wavelength", index.imag, {"units": "1", "long_name": "extinction"}),
            "wavelength_edges": ("wavelength_edge", np.asarray(spec.edges_m),
                                 {"units": "m", "long_name": "spectral bin edges"}),
        },
        coords={
            "theta_i": ("theta_i", th, {"units": "rad", "long_name": "incidence polar angle"}),
            "source_ratio": ("source_ratio", ratio,
                             {"units": "1", "long_name": "source radius / distance (rho/s)"}),
            "source_distance": ("source_ratio", dist,
                                {"units": "m", "long_name": "source distance (NaN: not given)"}),
            "angular_radius": ("source_ratio", np.arcsin(ratio),
                               {"units": "rad", "long_name": "angular radius of the source"}),
            "wavelength": ("wavelength", wl, {"units": "m", "long_name": "vacuum wavelength"}),
            "v": ("v", v, {"units": "1", "long_name": "direction cosine e_y"}),
            "u": ("u", u, {"units": "1", "long_name": "direction cosine e_x"}),
        },
        attrs={
            "title": "scatterkit BRDF table",
            "phi_i_rad": spec.phi_i_rad,
            "source_axis": "distance" if spec.source_distance_m is not None else "ratio",
            "source_radius_m": (float("nan") if spec.source_radius_m is None
                                else spec.source_radius_m),
            "source_kernel": spec.kernel,
            "material": spec.material,
            "model": spec.model,
            "polarization_treatment": spec.polarization,
            "energy_normalisation_method": (
                "white furnace, as scatterkit.brdf (scatterkit.regime.energy_normalisation)"
                if spec.polarization == "church" else
                "energy compensation of the non-first-order part, as scatterkit.brdf "
                "(scatterkit.treatment.energy_compensation)")
            + "; albedo_specular is that of the last source",
            "window": spec.window,
            "rtol": spec.rtol,
            "resolution": res,
            "pixel_pitch_x_m": hm.pitch_x_m,
            "pixel_pitch_y_m": hm.pitch_y_m,
            "patch_size_x_m": hm.size_m[0],
            "patch_size_y_m": hm.size_m[1],
            "surface_file": str(hm.source or ""),
            "sweep_digest": digest,
            "scatterkit_version": __version__,
            "interpolation": "linear in theta_i, log(source_ratio), u and v",
            "Conventions": "u = e_x (map columns), v = e_y (map rows); SI units; "
                           "phi_i = 0 puts the source on the +x side",
        },
    )
    enc = {name: {"zlib": True, "complevel": 1, "shuffle": True,
                  "chunksizes": (1, 1, wl.size, res, res)} for name in ("brdf", "brdf_rel_error")}
    if polarimetric:  # issue 15: the Mueller-matrix BRDF of every entry
        from ..mueller import MUELLER_ATTRS

        mueller, treatment = _table_mueller(spec, brdf)
        ds = ds.assign_coords(row=("row", np.arange(4)), col=("col", np.arange(4)))
        ds["mueller"] = (("theta_i", "source_ratio", "wavelength", "v", "u", "row", "col"),
                         mueller, {**MUELLER_ATTRS, "treatment": treatment})
        ds.attrs["polarimetric_treatment"] = treatment
        ds.attrs["stokes_convention"] = MUELLER_ATTRS["stokes_convention"]
        enc["mueller"] = {"zlib": True, "complevel": 1, "shuffle": True,
                          "chunksizes": (1, 1, 1, res, res, 4, 4)}

    output.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{output.name}.", suffix=".tmp", dir=output.parent)
    os.close(fd)
    try:
        ds.to_netcdf(tmp, engine="h5netcdf", encoding=enc)
        os.replace(tmp, output)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
