"""One task of a sweep (a chunk of sources at one incidence), its files and the pre-flight."""

from __future__ import annotations

import errno
import math
import os
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SamplingWarning, ScatterkitValueError
from ..output import atomic_write, write_bytes
from .spec import TableSpec, _surface_digest


# -- one task ----------------------------------------------------------------------------------
class SurfacePayload:
    """A height map in a picklable form (HeightMap's read-only metadata mapping is not), to be
    shared with workers; the HeightMap is rebuilt once per worker and then reused.

    Parameters
    ----------
    hm : HeightMap
        The surface (heights, pitch and source path travel; other metadata does not).
    """

    def __init__(self, hm: Any) -> None:
        self.heights_m = np.asarray(hm.heights_m)
        self.pitch_m = (float(hm.pitch_x_m), float(hm.pitch_y_m))
        self.source = hm.source
        self.digest = _surface_digest(hm)
        self._hm = None

    def __getstate__(self) -> dict:
        return {"heights_m": self.heights_m, "pitch_m": self.pitch_m, "source": self.source,
                "digest": self.digest}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._hm = None

    def heightmap(self) -> Any:
        """The HeightMap (built on first use)."""
        if self._hm is None:
            from ..heightmap import HeightMap

            self._hm = HeightMap(self.heights_m, *self.pitch_m, source=self.source)
        return self._hm


_RESPONSES: dict[Any, Any] = {}


def _response_for(hm: Any, digest: str, spec: TableSpec, i_theta: int) -> Any:
    """The frequency response of one incidence, kept for the next task of that incidence."""
    from ..response import FrequencyResponse

    key = (digest, i_theta, spec.theta_i_rad[i_theta], spec.phi_i_rad, spec.window, spec.rtol,
           min(spec.wavelengths_m), max(spec.wavelengths_m))
    resp = _RESPONSES.get(key)
    if resp is None:
        _RESPONSES.clear()  # one incidence at a time per worker: bounded memory
        wl = spec.wavelengths_m
        resp = FrequencyResponse.compute(
            hm, theta_i_rad=spec.theta_i_rad[i_theta], phi_i_rad=spec.phi_i_rad,
            wavelength_range_m=(min(wl), max(wl)), window=spec.window, rtol=spec.rtol,
            precompute=False)
        _RESPONSES[key] = resp
    return resp


def compute_chunk(hm: Any, spec: TableSpec, i_theta: int, sources: Sequence[int]) -> dict:
    """BRDF of one incidence for a block of sources (runs on a worker).

    The frequency response of the incidence is computed once (and kept on the worker for the
    next block of the same incidence) and reused for all the sources of the block; the
    smoothing grid is refined per source as :func:`scatterkit.lobe.evaluate` decides, so
    each entry equals :func:`scatterkit.brdf` for that source bit for bit.

    Parameters
    ----------
    hm : HeightMap or SurfacePayload
        The surface (a shared handle resolves to it on the worker).
    spec : TableSpec
        The sweep.
    i_theta : int
        Index of the incidence.
    sources : sequence of int
        Indices of the sources.

    Returns
    -------
    dict
        ``brdf`` (n_sources, n_wavelengths, resolution, resolution) float32 in 1/sr,
        ``brdf_rel_error`` (same shape, float32, dimensionless),
        ``albedo`` (n_sources, n_wavelengths), ``albedo_specular`` (n_wavelengths,),
        ``seconds`` and ``worker`` (host:pid).
    """
    import socket

    from ..lobe import direction_grid, evaluate

    t0 = time.perf_counter()
    if isinstance(hm, SurfacePayload):
        digest, hm = hm.digest, hm.heightmap()
    else:
        digest = _surface_digest(hm)
    wl = np.asarray(spec.wavelengths_m, dtype=float)
    eps = spec.eps
    u, v = direction_grid(spec.resolution)
    uu, vv = np.meshgrid(u, v)
    ex, ey = uu.ravel(), vv.ravel()
    res = spec.resolution
    out = np.empty((len(sources), wl.size, res, res), dtype=np.float32)
    err = np.empty((len(sources), wl.size, res, res), dtype=np.float32)
    albedo = np.empty((len(sources), wl.size))
    spec_alb = np.zeros(wl.size)
    with warnings.catch_warnings():
        # the driver checks the sampling of the whole grid once and warns there
        warnings.simplefilter("ignore", SamplingWarning)
        for n, j in enumerate(sources):
            ratio = float(spec.source_ratio[j])
            resp = _response_for(hm, digest, spec, i_theta)
            lobe = evaluate(resp, source_ratio=ratio, wavelengths_m=wl, directions=(ex, ey),
                            eps=eps, kernel=spec.kernel, model=spec.model,
                            normalise_energy=True,  # as scatterkit.brdf (white furnace)
                            polarization=spec.polarization)
            out[n] = lobe.brdf.reshape(wl.size, res, res)
            err[n] = lobe.rel_error.reshape(wl.size, res, res)
            albedo[n] = lobe.albedo
            spec_alb = lobe.albedo_specular
    return {"brdf": out, "brdf_rel_error": err, "albedo": albedo,
            "albedo_specular": np.asarray(spec_alb, float),
            "seconds": time.perf_counter() - t0,
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


def _chunk_path(parts: Path, i_theta: int, sources: Sequence[int]) -> Path:
    return parts / f"chunk_t{i_theta:04d}_s{sources[0]:05d}-{sources[-1]:05d}.npz"


def _save_chunk(path: Path, result: dict) -> None:
    import io

    buf = io.BytesIO()
    np.savez(buf, brdf=result["brdf"], brdf_rel_error=result["brdf_rel_error"],
             albedo=result["albedo"], albedo_specular=result["albedo_specular"])
    atomic_write(path, lambda fh: write_bytes(fh, buf.getvalue()))


def _load_chunk(path: Path, spec: TableSpec, n_src: int) -> dict | None:
    """A finished chunk, or None if it is missing or unreadable (then it is recomputed)."""
    try:
        with np.load(path) as z:
            # a chunk of an older run without the error estimate is recomputed (KeyError)
            chunk = {k: z[k] for k in ("brdf", "brdf_rel_error", "albedo", "albedo_specular")}
    except (OSError, ValueError, KeyError, EOFError):
        return None
    shape = (n_src, len(spec.wavelengths_m), spec.resolution, spec.resolution)
    if chunk["brdf"].shape != shape or chunk["brdf_rel_error"].shape != shape:
        return None
    return chunk


def _disk_full_message(path: Path, exc: OSError, done: int, total: int) -> str:
    return (f"could not write {path} ({os.strerror(exc.errno or errno.EIO)}); {done} of "
            f"{total} chunks are saved in {path.parent} and a rerun with the same arguments "
            "resumes from them: free some space (or choose another output folder) and rerun")


# -- pre-flight checks -----------------------------------------------------------------------
def check_grid(hm: Any, spec: TableSpec) -> list[str]:
    """Refuse grids the surface cannot resolve; return warnings about marginal ones.

    Raises
    ------
    ScatterkitValueError
        Incidence outside [0, 90) degrees, a source ratio outside [0, 1), repeated grid
        points, a resolution below 8, a pitch so coarse that the resolvable cone around the
        specular direction is smaller than one table pixel, slopes too steep to sample, or
        a table larger than 16 GB.
    """
    from ..response import prepare_field
    from ..source import BALL_FIRST_ZERO, DISK_FIRST_ZERO

    th = np.asarray(spec.theta_i_rad)
    ratio = np.asarray(spec.source_ratio)
    if th.size == 0 or ratio.size == 0:
        raise ScatterkitValueError("the grid is empty: give at least one incidence and source")
    if np.any(th < 0) or np.any(th >= math.pi / 2):
        bad = math.degrees(float(th[(th < 0) | (th >= math.pi / 2)][0]))
        raise ScatterkitValueError(f"theta_i must lie in [0, 90) degrees, got {bad:.4g} deg")
    if np.any(ratio < 0) or np.any(ratio >= 1):
        bad = float(ratio[(ratio < 0) | (ratio >= 1)][0])
        raise ScatterkitValueError(
            f"source radius / distance must lie in [0, 1) (the source must not enclose the "
            f"surface), got {bad:.4g}: the source distance must exceed its radius")
    for name, arr in (("theta_i", th), ("source", ratio)):
        if np.unique(arr).size != arr.size:
            raise ScatterkitValueError(f"the {name} grid repeats points: {arr.tolist()}")
    if spec.resolution < 8:
        raise ScatterkitValueError(f"resolution must be at least 8, got {spec.resolution}")
    if spec.nbytes() > 16e9:
        raise ScatterkitValueError(
            f"the table would take {spec.nbytes() / 1e9:.1f} GB (float32); lower the "
            "resolution, the number of wavelengths or the grid")
    pitch = max(hm.pitch_x_m, hm.pitch_y_m)
    lam_min = min(spec.wavelengths_m)
    cone = lam_min / (2 * pitch)  # radius of the resolvable cone in direction cosine
    if cone < 2.0 / spec.resolution:
        raise ScatterkitValueError(
            f"the surface cannot resolve this grid: its pitch {pitch * 1e6:.4g} um resolves "
            f"directions only within {cone:.3g} (direction cosine) of the specular direction "
            f"at {lam_min * 1e9:.4g} nm, less than one table pixel ({2 / spec.resolution:.3g}); "
            "use a finer pitch (resample) or a coarser --resolution")
    lam_max = max(spec.wavelengths_m)
    gamma_max = 2 * math.pi / lam_min * (1 + math.cos(float(th.min())))
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        prepare_field(hm, gamma_max_per_m=gamma_max, window=spec.window)  # raises if too steep
    notes = []
    if cone < 1.0:
        notes.append(f"the pitch resolves only a cone of radius {cone:.3g} (direction cosine) "
                     f"around the specular direction at {lam_min * 1e9:.4g} nm; the table "
                     "holds NaN outside it")
    x0 = DISK_FIRST_ZERO if spec.kernel == "disk" else BALL_FIRST_ZERO
    size = min(hm.size_m)
    with np.errstate(divide="ignore"):
        d_c = np.where(ratio > 0, x0 * lam_max / (2 * math.pi * np.maximum(ratio, 1e-300)),
                       np.inf)
    small = ratio[size < 5 * d_c]
    if small.size:
        notes.append(
            f"{small.size} of {ratio.size} sources (rho/s <= {small.max():.3g}) have a "
            f"coherence radius above 1/5 of the patch ({size * 1e6:.3g} um) at "
            f"{lam_max * 1e9:.4g} nm: those entries are the speckle of this patch, not a "
            "representative BRDF")
    return notes
