"""The exact flatland BRDF of a profile under the disk source, and its comparison dataset.

:func:`rigorous_brdf` lights the profile with the partially coherent source of
``scatterkit validate flatland`` (a disk of radius :math:`\\rho` at distance :math:`s`) as an
incoherent set of windowed beams (:func:`~.beams.source_beams`) and solves Maxwell's equations
for each (:class:`~.solver.SurfaceProblem`), so the result is directly comparable with
:func:`scatterkit.flatland.flatland_brdf` with the same window: both are BRDFs per radian,
:math:`\\int f\\cos\\theta_o\\,d\\theta_o` the albedo. :func:`rigorous_dataset` puts both side by
side (``brdf_rigorous`` and ``brdf_method`` over wavelength and theta_o).

The window covers the central ``lit_fraction`` of the profile; the rest is unlit surface, so
that light running along the surface (p polarisation near grazing) is scattered by the surface
rather than diffracted by its cut ends (measured: the energy of a perfect conductor is kept to
about 5e-3 with the window on the whole profile and to 1e-3 with a lit half, docs/regime-map.md).
The method sees only the lit part.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from ..errors import ScatterkitValueError
from ..heightmap import HeightMap
from .beams import source_beams, window_span
from .boundary import discretise
from .operators import band_width
from .solver import SurfaceProblem, is_pec, memory_estimate

__all__ = ["PEC_NAMES", "resolve_permittivity", "rigorous_brdf", "rigorous_dataset",
           "summary_lines"]

#: Material names that mean a perfect conductor.
PEC_NAMES = ("pec", "perfect conductor", "perfect-conductor", "perfect_conductor")
_TWO_PI = 2.0 * math.pi


def resolve_permittivity(material: Any, wavelengths_m: np.ndarray) -> tuple[np.ndarray, str]:
    """Permittivities at ``wavelengths_m`` and a name; ``"pec"`` gives ``inf``."""
    from ..materials import Material

    if isinstance(material, str) and material.strip().lower() in PEC_NAMES:
        return np.full(wavelengths_m.size, complex(np.inf)), "perfect conductor"
    mat = Material.resolve(material)
    return np.asarray(mat.permittivity(wavelengths_m), dtype=np.complex128), mat.name


def _lit_part(n: int, lit_fraction: float) -> tuple[int, int]:
    if not 0 < lit_fraction <= 1:
        raise ScatterkitValueError(f"lit_fraction must lie in (0, 1], got {lit_fraction!r}")
    n_lit = max(8, round(n * lit_fraction))
    return (n - n_lit) // 2, n_lit


def _step(wavelength: float, eps: complex, dx_hint: float, ppw: float, bc: str) -> float:
    """Arc-length step: resolve the upper medium, and a lower medium on the dense route."""
    if is_pec(eps) or bc in ("pec", "impedance"):
        return wavelength / ppw
    n = np.sqrt(complex(eps))
    k1 = _TWO_PI / wavelength * (n if n.imag >= 0 else -n)
    if band_width(k1, min(dx_hint, wavelength / ppw)) <= 48:
        return wavelength / ppw
    return wavelength / (ppw * max(1.0, abs(n)))


def rigorous_brdf(
    profile: HeightMap | np.ndarray,
    theta_i_rad: float,
    theta_o_rad: Any,
    wavelengths_m: Any,
    eps: Any,
    *,
    pitch_m: float | None = None,
    polarization_state: Literal["s", "p", "natural"] = "s",
    source_radius_m: float = 1e-3,
    source_distance_m: float = 0.05,
    window: str = "hann",
    lit_fraction: float = 1.0,
    boundary_condition: Literal["auto", "pec", "impedance", "exact"] = "auto",
    points_per_wavelength: float = 10.0,
    beam_oversampling: float = 3.0,
    max_bytes: int = 3 * 2**30,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Exact flatland BRDF of a profile under the disk source, 1/rad.

    Parameters
    ----------
    profile, theta_i_rad, theta_o_rad, wavelengths_m, eps, pitch_m, window
        As for :func:`scatterkit.flatland.flatland_brdf` (``eps`` may be ``inf``: a perfect
        conductor).
    polarization_state : {"s", "p", "natural"}
        Incident polarisation (natural: the mean of the s and p BRDFs).
    source_radius_m, source_distance_m : float
        The disk source, m (radius 0: one beam, coherent).
    lit_fraction : float
        Fraction of the profile under the window (centred); the method should see the same
        samples (:func:`rigorous_dataset` does this).
    boundary_condition, points_per_wavelength
        Solver options (:class:`~.solver.SurfaceProblem`; nodes per wavelength of arc).
    beam_oversampling : float
        Source directions per speckle width (:func:`~.beams.source_beams`).
    max_bytes : int
        Refuse a profile whose matrices would need more memory.
    progress : callable, optional
        ``progress(done, total)`` after each (wavelength, polarisation) solve.

    Returns
    -------
    brdf : (L, A) ndarray of float
        :math:`f=\\sum_bw_b\\,dP_b/d\\theta_o\\big/(\\cos\\theta_o\\sum_bw_bP_b)`, 1/rad, with
        :math:`P_b` the exact power of beam b through the mean plane.
    info : dict
        Per wavelength (arrays of length L): ``albedo`` (scattered power over incident, from a
        uniform 1024-angle integration), ``absorbed`` (power absorbed by the substrate over
        incident), ``unknowns``; and ``beams``, ``solve_time_s``, ``boundary_condition``.
    """
    from ..flatland.inputs import as_angles, as_wavelengths, profile_arrays

    h, dx = profile_arrays(profile, pitch_m)
    to = as_angles(theta_o_rad)
    wl = as_wavelengths(wavelengths_m)
    e = np.broadcast_to(np.asarray(eps, dtype=np.complex128), wl.shape)
    if polarization_state not in ("s", "p", "natural"):
        raise ScatterkitValueError(
            f"polarization_state must be 's', 'p' or 'natural', got {polarization_state!r}")
    ti = float(theta_i_rad)
    if not 0 <= ti < math.pi / 2:
        raise ScatterkitValueError(f"theta_i must lie in [0, 90) degrees, got {ti!r} rad")
    n = h.size
    off, n_lit = _lit_part(n, lit_fraction)
    shift = (off + 0.5 * (n_lit - 1) - 0.5 * (n - 1)) * dx
    lo, hi = window_span(n_lit, dx, window)
    span = (lo + shift, hi + shift)
    states = ("s", "p") if polarization_state == "natural" else (polarization_state,)
    fine = (np.arange(1024) + 0.5) * math.pi / 1024 - math.pi / 2
    # refuse before any work: the shortest wavelength needs the most nodes
    j_min = int(np.argmin(wl))
    b0 = discretise(h, dx, _step(float(wl[j_min]), complex(e[j_min]), dx,
                                 points_per_wavelength, boundary_condition))
    need = memory_estimate(b0.n, complex(e[j_min]), _TWO_PI / float(wl[j_min]), b0.dx,
                           boundary_condition if not is_pec(e[j_min]) else "auto")
    if need > max_bytes:
        raise ScatterkitValueError(
            f"the reference solver would need about {need / 2**30:.1f} GiB at "
            f"{wl[j_min] * 1e9:.0f} nm ({b0.n} boundary nodes over "
            f"{n * dx * 1e6:.4g} um); the limit is {max_bytes / 2**30:.1f} GiB: use a shorter "
            "profile, longer wavelengths or fewer points per wavelength")
    out = np.zeros((wl.size, to.size))
    info: dict[str, Any] = {"albedo": np.zeros(wl.size), "absorbed": np.zeros(wl.size),
                            "unknowns": np.zeros(wl.size, dtype=np.int64), "beams": 0,
                            "solve_time_s": 0.0, "boundary_condition": ""}
    total = wl.size * len(states)
    done = 0
    for il, lam in enumerate(wl):
        k = _TWO_PI / float(lam)
        b = discretise(h, dx, _step(float(lam), complex(e[il]), dx, points_per_wavelength,
                                    boundary_condition))
        beams = source_beams(k, ti, float(source_radius_m), float(source_distance_m), span,
                             window=window, oversampling=beam_oversampling)
        psi_inc = beams.field(b.x, b.z)
        power = beams.power()
        wsum = float(np.sum(beams.weight * power))
        info["beams"] = int(beams.weight.size)
        for st in states:
            t0 = time.perf_counter()
            prob = SurfaceProblem(b, float(lam), complex(e[il]), st,
                                  boundary_condition=boundary_condition, max_bytes=max_bytes)
            psi, phi = prob.solve(psi_inc)
            dp = prob.scattered_power(psi, phi, to) @ beams.weight
            dp_fine = prob.scattered_power(psi, phi, fine) @ beams.weight
            absorbed = float(prob.absorbed_power(psi, phi) @ beams.weight)
            info["solve_time_s"] += time.perf_counter() - t0
            info["unknowns"][il] = prob.info["unknowns"]
            info["boundary_condition"] = prob.info["boundary_condition"]
            out[il] += dp / (np.cos(to) * wsum) / len(states)
            info["albedo"][il] += float(dp_fine.sum() * math.pi / 1024) / wsum / len(states)
            info["absorbed"][il] += absorbed / wsum / len(states)
            done += 1
            if progress is not None:
                progress(done, total)
    return out, info


def rigorous_dataset(
    profile: HeightMap,
    material: Any,
    *,
    theta_i_rad: float = math.radians(30.0),
    sampling=None,
    theta_o_rad: Any = None,
    polarization_state: Literal["s", "p", "natural"] = "s",
    polarization: Literal["auto", "church", "kirchhoff"] = "auto",
    source_radius_m: float = 1e-3,
    source_distance_m: float = 0.05,
    window: str = "hann",
    source_mapping: Literal["paraxial", "exact"] = "exact",
    curvature: bool = False,
    lit_fraction: float = 0.5,
    boundary_condition: Literal["auto", "pec", "impedance", "exact"] = "auto",
    points_per_wavelength: float = 10.0,
    max_bytes: int = 3 * 2**30,
    progress: Callable[[int, int], None] | None = None,
):
    """Exact and method BRDFs of one profile side by side, as an :class:`xarray.Dataset`.

    Returns
    -------
    xarray.Dataset
        ``brdf_rigorous`` and ``brdf_method`` (wavelength, theta_o), 1/rad; ``albedo_rigorous``,
        ``albedo_method`` and ``absorbed_rigorous`` (wavelength); coordinates as
        :func:`scatterkit.flatland.flatland_dataset`; attributes: every parameter, timings,
        unknowns, and the agreement of the luminance-weighted curves (``energy_ratio``: method
        albedo over exact; ``bin_ratio_min``/``bin_ratio_max``: method over exact energy in
        15-degree bins centred on the specular direction holding more than 1 % of the incident
        power).
    """
    import xarray as xr

    from ..flatland import angle_grid, flatland_brdf
    from ..spectra import SpectralSampling
    from .compare import bin_energies, specular_bins

    sampling = sampling or SpectralSampling.uniform(380e-9, 780e-9, 32)
    to = angle_grid() if theta_o_rad is None else np.asarray(theta_o_rad, dtype=np.float64)
    wl = sampling.wavelengths_m
    eps, name = resolve_permittivity(material, wl)
    h = profile.heights_m[0] if isinstance(profile, HeightMap) else np.asarray(profile)
    dx = float(profile.pitch_x_m)
    off, n_lit = _lit_part(h.size, lit_fraction)
    t0 = time.perf_counter()
    f_r, info = rigorous_brdf(profile, theta_i_rad, to, wl, eps,
                              polarization_state=polarization_state,
                              source_radius_m=source_radius_m,
                              source_distance_m=source_distance_m, window=window,
                              lit_fraction=lit_fraction, boundary_condition=boundary_condition,
                              points_per_wavelength=points_per_wavelength, max_bytes=max_bytes,
                              progress=progress)
    t_rig = time.perf_counter() - t0
    t0 = time.perf_counter()
    f_m = flatland_brdf(h[off:off + n_lit], theta_i_rad, to, wl, eps, pitch_m=dx,
                        source_radius_m=source_radius_m, source_distance_m=source_distance_m,
                        window=window, source_mapping=source_mapping, curvature=curvature,
                        polarization=polarization, polarization_state=polarization_state)
    t_met = time.perf_counter() - t0
    fine = angle_grid(2048)
    f_mf = flatland_brdf(h[off:off + n_lit], theta_i_rad, fine, wl, eps, pitch_m=dx,
                         source_radius_m=source_radius_m, source_distance_m=source_distance_m,
                         window=window, source_mapping=source_mapping, curvature=curvature,
                         polarization=polarization, polarization_state=polarization_state)
    albedo_m = (f_mf * np.cos(fine)).sum(axis=1) * math.pi / fine.size
    coords = {"wavelength": ("wavelength", wl, {"units": "m"}),
              "theta_o": ("theta_o", to, {"units": "rad", "long_name": "signed outgoing angle"}),
              "wavelength_bin_edges": ("wavelength_edge", sampling.edges_m, {"units": "m"})}
    va = {"units": "1/rad"}
    ds = xr.Dataset(
        {"brdf_rigorous": (("wavelength", "theta_o"), f_r,
                           {**va, "long_name": "exact (boundary-integral) flatland BRDF"}),
         "brdf_method": (("wavelength", "theta_o"), f_m,
                         {**va, "long_name": f"flatland method BRDF ({polarization})"}),
         "albedo_rigorous": ("wavelength", info["albedo"], {"units": "1"}),
         "albedo_method": ("wavelength", albedo_m, {"units": "1"}),
         "absorbed_rigorous": ("wavelength", info["absorbed"], {"units": "1"}),
         "unknowns": ("wavelength", info["unknowns"], {"units": "1"})},
        coords=coords,
        attrs={"theta_i_rad": float(theta_i_rad), "material": name,
               "polarisation": polarization_state, "polarization_treatment": polarization,
               "source_radius_m": float(source_radius_m),
               "source_distance_m": float(source_distance_m), "window": window,
               "source_mapping": source_mapping, "curvature": int(bool(curvature)),
               "lit_fraction": float(lit_fraction), "lit_samples": int(n_lit),
               "pitch_m": float(dx), "n_samples": int(h.size),
               "boundary_condition": info["boundary_condition"],
               "points_per_wavelength": float(points_per_wavelength),
               "beams": int(info["beams"]), "rigorous_time_s": t_rig, "method_time_s": t_met,
               "solve_time_s": float(info["solve_time_s"]),
               "profile_source": str(getattr(profile, "source", "") or ""),
               "reference": "boundary-integral (Nystrom) solution of the 2-D Helmholtz problem"})
    # agreement of the luminance-weighted (or single-wavelength) curves
    weights = _weights(sampling)
    fr_f = np.asarray(ds["brdf_rigorous"].values)
    ds.attrs["energy_ratio"] = float(np.sum(weights * albedo_m)
                                     / np.sum(weights * info["albedo"]))
    if _uniform_full(to):
        edges = specular_bins(float(theta_i_rad))
        br = bin_energies(weights @ (fr_f * np.cos(to)), to, edges)
        bm = bin_energies(weights @ (f_m * np.cos(to)), to, edges)
        sig = br > 0.01 * float(np.sum(weights))
        if np.any(sig):
            ratio = bm[sig] / br[sig]
            ds.attrs["bin_ratio_min"] = float(ratio.min())
            ds.attrs["bin_ratio_max"] = float(ratio.max())
    return ds


def _weights(sampling) -> np.ndarray:
    """Luminance weights of the bins (normalised), or 1 for a single wavelength."""
    if sampling.wavelengths_m.size == 1:
        return np.ones(1)
    from ..measurement import brdf_luminance

    w = brdf_luminance(np.eye(sampling.wavelengths_m.size), sampling, "D65")
    w = np.clip(np.asarray(w, dtype=np.float64), 0.0, None)
    return w / w.sum()


def _uniform_full(to: np.ndarray) -> bool:
    if to.size < 16:
        return False
    d = np.diff(to)
    return bool(np.allclose(d, d[0], rtol=1e-6) and abs(to[0] + math.pi / 2 - 0.5 * d[0]) < 1e-9)


def summary_lines(ds) -> list[str]:
    """One-line human summaries of a :func:`rigorous_dataset` (used by the CLI)."""
    a = ds.attrs
    lines = [f"exact solver {a['rigorous_time_s']:.1f} s ({int(ds['unknowns'].max())} unknowns, "
             f"{a['beams']} beams, {a['boundary_condition']}), method {a['method_time_s']:.2f} s"]
    alb_r = ds["albedo_rigorous"].values
    alb_m = ds["albedo_method"].values
    lines.append(f"albedo: exact {alb_r.min():.4f}-{alb_r.max():.4f}, method "
                 f"{alb_m.min():.4f}-{alb_m.max():.4f}; energy ratio {a['energy_ratio']:.4f}")
    if "bin_ratio_min" in a:
        lines.append(f"15-degree bins over 1 %: method/exact {a['bin_ratio_min']:.3f}-"
                     f"{a['bin_ratio_max']:.3f}")
    return lines
