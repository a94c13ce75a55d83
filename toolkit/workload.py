"""Sizing a job before running it: memory, time and disk of BRDFs, tables, fits, renders, exports.

The estimates follow the arrays each job allocates (the sizes are those of the code paths in
:mod:`scatterkit.lobe`, :mod:`scatterkit.response`, :mod:`scatterkit.tables`,
:mod:`scatterkit.inference`, :mod:`scatterkit.render` and :mod:`scatterkit.exchange`), with
per-element costs measured as the peak of the memory numpy allocates (tracemalloc;
``benchmarks/bench_workload.py`` prints estimate against measurement): the memory estimates are
meant to err on the high side by at most about 1.5, and the time estimates to give the order of
magnitude (a factor of 2 either way: the time per operation depends on the machine and its
load; the constants were measured on a 2-core machine).

:func:`check_memory` refuses a job whose estimate exceeds the memory available to this process
(``MemAvailable``, a cgroup limit, or the ``SCATTERKIT_MEMORY_LIMIT`` environment variable,
e.g. ``8GiB``), with the figure and what to change; commands offer ``--force`` to run anyway.

Time constants
--------------
``_S_PER_DIRECTION_WAVELENGTH`` (interpolation of one direction at one wavelength),
``_S_PER_FFT_POINT`` (one gamma level of one wavelength on the FFT grid, per point), and
``_S_PER_PATH`` (one light path of the renderer) were measured on the development machine
(2 cores, load about 3); a quiet machine is faster.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ScatterkitValueError

__all__ = [
    "Estimate",
    "WorkTooLarge",
    "available_memory_bytes",
    "brdf_estimate",
    "check_memory",
    "export_estimate",
    "fft_plan",
    "fit_estimate",
    "format_seconds",
    "polarimetric_bytes",
    "render_estimate",
    "table_estimate",
]

# -- measured constants (see the module docstring) --------------------------------------------
#: Python, numpy, xarray, colour-science and the BRDF engine's own import and bookkeeping.
_BASE_BYTES = 160e6
#: Bytes per outgoing direction (direction cosines, masks, positions, interpolation weights).
_BYTES_PER_DIRECTION = 330.0
#: Bytes per direction and wavelength: the BRDF and its error estimate (float64 each), the
#: validity mask (1), and the largest transient beside them, the statistics of the error
#: estimate (a finite mask, the finite values and the percentile's copy: 1 + 8 + 8).
_BYTES_PER_DIRECTION_WAVELENGTH = 34.0
#: Bytes per point of the (coarse) FFT grid in the fast route that every point costs, all
#: float64: the window's spectrum (complex, 16) and autocorrelation (complex half plane, 8),
#: the lag radii and the coherence function (real half planes, 4 + 4), and the level being
#: computed (its spectrum D, complex 16, and power, real 8; or their transforms' work arrays).
_BYTES_PER_FFT_POINT = 56.0
#: ... and with the twice finer smoothing grid, the lags embedded in twice as many rows
#: (complex half plane of twice the rows: 16 per coarse point; its row transform replaces the
#: coarse one's).
_BYTES_PER_REFINED_FFT_POINT = 16.0
#: ... and per point of the refined grid inside the box around the propagating disk, float64:
#: while the levels are combined the bins' squared radius, gamma, position, offset, the four
#: Lagrange weights (32) and their error factor, the stencil base (int32), the combined lobe
#: and its fourth difference, the mask (1): 93; after the levels the round-off floor, the
#: coherent power and lobe, the total, and two temporaries of the albedo's tiles (8 each): 141.
_BYTES_PER_BOX_POINT = 141.0
#: ... and per point of the refined grid in the box's rows (the level lobes are computed on
#: whole rows): the previous and the new smoothed rows (8 + 8) and the row transform's rows
#: (complex over half the columns of the coarse grid: 8).
_BYTES_PER_ROW_POINT = 24.0
#: Bytes per sample of the (upsampled) height map (heights, weights, levelled copies).
_BYTES_PER_MAP_POINT = 48.0
#: Polarimetric output (scatterkit.mueller): per value (direction x wavelength) the Mueller
#: matrix (16 float64) and the Stokes BRDF (4 float64); per direction the temporaries of one
#: wavelength (the 2x2 complex factors, the 4x4 complex Kronecker product and its two matrix
#: products, the normalised matrix and the scaled one).
_BYTES_PER_MUELLER_VALUE = 128.0
_BYTES_PER_STOKES_VALUE = 32.0
_BYTES_PER_MUELLER_DIRECTION = 1600.0
#: The polarisation treatments other than Church's (issue 15, measured with tracemalloc on the
#: cases of tests/test_workload.py, rounded up): the first-order transform of the heights and
#: its kept autocorrelation (per FFT point), its smoothed grid and the per-bin parts of the
#: albedo (per refined box point), the slope samples of the shadowing (per map point), the
#: factors per direction and the first-order part per direction and wavelength.
#: The "auto" lobe's kirchhoff_share and its per-state (s, p) compensation add one
#: wavelength's temporaries per direction (the factors of both states with the Kirchhoff Jones
#: matrices, gamma, the weights, the parts): 480 bytes (measured 155-169 + 191 on the cases of
#: tests/test_workload.py, rounded up).
_TREATMENT_BYTES = {"fft": 16.0, "box": 40.0, "map": 48.0, "direction": 560.0,
                    "direction_wavelength": 16.0}
#: Bytes the response keeps per level at most (FrequencyResponse.compute's memory limit).
_RESPONSE_CACHE_LIMIT = 3e9

_S_PER_DIRECTION_WAVELENGTH = 2.5e-6
_S_PER_FFT_POINT = 4e-8
_S_PER_EXACT_POINT = 2e-8
_S_PER_PATH = 1.0e-6
#: Fixed cost of one forward model of a fit (radial profiles, tuning), per data set and incidence.
_S_PER_FORWARD_MODEL = 5.0
#: One walker step of the chain, per measured point and wavelength.
_S_PER_CHAIN_POINT = 1.5e-5


class WorkTooLarge(ScatterkitValueError):
    """A job would need more memory than the machine has; the message says what to change."""


@dataclass
class Estimate:
    """Memory, time and output size of a job.

    Attributes
    ----------
    job : str
        What it is (``"brdf"``, ``"table"``).
    memory_bytes : float
        Peak memory, bytes.
    seconds : float
        Time, seconds (NaN when unknown).
    disk_bytes : float
        Size of what it writes, bytes.
    parts : dict
        Largest contributors to the memory: name -> bytes.
    """

    job: str
    memory_bytes: float
    seconds: float = math.nan
    disk_bytes: float = 0.0
    parts: dict[str, float] = field(default_factory=dict)

    def dominant(self) -> str:
        """Name of the largest memory contributor."""
        return max(self.parts, key=self.parts.get) if self.parts else ""

    def summary(self) -> str:
        """``"about 2.1 GiB of memory and ~40 s"``."""
        from .output import format_bytes

        text = f"about {format_bytes(self.memory_bytes)} of memory"
        if math.isfinite(self.seconds):
            text += f" and {'' if self.seconds < 1 else '~'}{format_seconds(self.seconds)}"
        if self.disk_bytes > 0:
            text += f", writing {format_bytes(self.disk_bytes)}"
        return text


def format_seconds(s: float) -> str:
    """``75`` -> ``"1.3 min"``; ``4000`` -> ``"1.1 h"``."""
    if not math.isfinite(s):
        return "unknown time"
    if s < 1:
        return "under a second"
    if s < 90:
        return f"{s:.2g} s"
    if s < 5400:
        return f"{s / 60:.2g} min"
    return f"{s / 3600:.2g} h"


# -- the machine ------------------------------------------------------------------------------
_BYTES = re.compile(r"^\s*([0-9.]+(?:[eE][+-]?\d+)?)\s*([kKmMgGtT]?)(i?)[bB]?\s*$")


def _parse_bytes(text: str) -> float | None:
    m = _BYTES.match(text)
    if not m:
        return None
    scale = {"": 1, "k": 1, "m": 2, "g": 3, "t": 4}[m.group(2).lower()]
    base = 1024.0 if (m.group(3) or m.group(2)) else 1.0
    return float(m.group(1)) * base**scale


def _read_number(path: str) -> float | None:
    try:
        with open(path, encoding="ascii") as fh:
            text = fh.read().strip()
    except OSError:
        return None
    if not text or text == "max":
        return None
    try:
        return float(text)
    except ValueError:
        return None


def available_memory_bytes() -> float:
    """Memory this process can still allocate, bytes.

    The smallest of: ``SCATTERKIT_MEMORY_LIMIT`` (``8GiB``, ``500MB``, bytes), the cgroup
    limit minus its usage (v2 ``memory.max``, v1 ``memory.limit_in_bytes``),
    ``MemAvailable`` of ``/proc/meminfo``, and the free physical pages.
    """
    candidates = []
    env = os.environ.get("SCATTERKIT_MEMORY_LIMIT", "").strip()
    if env:
        value = _parse_bytes(env)
        if value is None:
            raise ScatterkitValueError(
                f"SCATTERKIT_MEMORY_LIMIT={env!r} is not a size such as 8GiB or 500MB")
        candidates.append(value)
    for limit, usage in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                         ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                          "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        lim = _read_number(limit)
        if lim is not None and lim < 2**60:
            candidates.append(max(lim - (_read_number(usage) or 0.0), 0.0))
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    candidates.append(float(line.split()[1]) * 1024.0)
                    break
    except OSError:
        pass
    if len(candidates) == (1 if env else 0):
        try:
            candidates.append(float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")))
        except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
            pass
    return min(candidates) if candidates else math.inf


def check_memory(estimate: Estimate, *, remedy: str, force: bool = False,
                 available: float | None = None) -> None:
    """Refuse a job whose estimate exceeds the available memory.

    Parameters
    ----------
    estimate : Estimate
        The job's estimate.
    remedy : str
        What to change, in the caller's words (``"lower --resolution (at most 2900 fits)"``).
    force : bool
        Do not refuse (``--force``).
    available : float, optional
        Bytes available (default :func:`available_memory_bytes`).

    Raises
    ------
    WorkTooLarge
        When ``estimate.memory_bytes`` exceeds the available memory.
    """
    from .output import format_bytes

    have = available_memory_bytes() if available is None else float(available)
    if force or estimate.memory_bytes <= have:
        return
    part = estimate.dominant()
    detail = (f" ({part}: {format_bytes(estimate.parts[part])})" if part else "")
    raise WorkTooLarge(
        f"this {estimate.job} needs about {format_bytes(estimate.memory_bytes)} of memory"
        f"{detail} but this machine has {format_bytes(have)} available; {remedy}")


# -- the BRDF engine ----------------------------------------------------------------------------
@dataclass(frozen=True)
class FFTPlan:
    """What the fast route will allocate for a map (see :func:`fft_plan`)."""

    fft_shape: tuple[int, int]
    upsampling: int
    n_levels: int
    gamma_step_per_m: float
    gamma_min_per_m: float
    refine: int

    box_fraction: float = 1.0
    row_fraction: float = 1.0

    @property
    def fft_points(self) -> int:
        """Points of the smoothing grid (refined)."""
        return self.refine**2 * self.fft_shape[0] * self.fft_shape[1]

    def grid_bytes(self) -> float:
        """Bytes of the FFT-grid arrays of one gamma level in the fast route."""
        points = self.fft_shape[0] * self.fft_shape[1]
        fine = self.refine**2
        return points * (_BYTES_PER_FFT_POINT + _BYTES_PER_REFINED_FFT_POINT * (self.refine - 1)
                         + _BYTES_PER_BOX_POINT * fine * self.box_fraction
                         + _BYTES_PER_ROW_POINT * fine * self.row_fraction)

    def cache_bytes(self) -> float:
        """Bytes of the autocorrelations the response keeps (all levels, or none): complex128
        half planes."""
        per = self.fft_shape[0] * (self.fft_shape[1] // 2 + 1) * 16.0
        total = per * self.n_levels
        return total if total <= _RESPONSE_CACHE_LIMIT else 0.0

    def level_evaluations(self, wavelengths_m: np.ndarray) -> int:
        """Gamma levels evaluated over all wavelengths (as :func:`scatterkit.lobe.level_pairs`)."""
        k = 2 * math.pi / np.asarray(wavelengths_m, float)
        per = np.minimum(k / self.gamma_step_per_m + 5, self.n_levels)
        return int(per.sum())


def _max_step(h: np.ndarray) -> float:
    steps = [0.0]
    for axis in (0, 1):
        if h.shape[axis] > 1:
            d = np.abs(np.diff(h, axis=axis))
            if np.isfinite(d).any():
                steps.append(float(np.nanmax(d)))
    return max(steps)


def fft_plan(hm: Any, *, theta_i_rad: float, wavelength_range_m: tuple[float, float],
             rtol: float = 0.01, source_ratio: float = 0.0, pad: float = 2.0,
             upsample: bool = True) -> FFTPlan:
    """The FFT grid, upsampling and gamma levels the fast route will use for ``hm``.

    Mirrors :meth:`scatterkit.response.FrequencyResponse.compute` without allocating its
    arrays: the phase step between neighbours sets the upsampling, the fourth moment of the
    heights (of a subsample, after removing the mean) the level spacing.
    """
    from . import _fft
    from .response import MAX_UPSAMPLED_POINTS, phase_step_for

    rows, cols = hm.shape
    lo, hi = (float(v) for v in wavelength_range_m)
    cos_i = math.cos(float(theta_i_rad))
    gamma_min = 2 * math.pi / hi * cos_i
    gamma_max = 2 * math.pi / lo * (1.0 + cos_i)
    h = np.asarray(hm.heights_m, dtype=float)
    step = _max_step(h) if h.size <= 64e6 else _max_step(h[: 4096, : 4096])
    up = 1
    if gamma_max * step > math.pi and upsample:
        up = math.ceil(gamma_max * step / (math.pi / 2))
        if rows * cols * up**2 > MAX_UPSAMPLED_POINTS:
            # the engine does not upsample then (SteepSurfaceError): the route masks the steep
            # points (wave, no upsampling) or takes geometric optics (no FFT grids)
            up = 1
    stride = max(1, int(math.sqrt(h.size / 1e6)))
    sub = h[::stride, ::stride]
    sub = sub[np.isfinite(sub)]
    sigma4 = float(np.mean((sub - sub.mean()) ** 4)) ** 0.25 if sub.size else 0.0
    fft_shape = (_fft.next_fast_len(math.ceil(pad * rows * up)),
                 _fft.next_fast_len(math.ceil(pad * cols * up)))
    dg = min(phase_step_for(rtol) / max(sigma4, 1e-30), 0.5 * gamma_min * (rtol / 0.01) ** 0.25)
    span = gamma_max - gamma_min
    n_inner = max(1, math.ceil(span / dg)) if span > 0 else 1
    dg = span / n_inner if span > 0 else dg
    pitch_span = min(fft_shape[1] * hm.pitch_x_m / up, fft_shape[0] * hm.pitch_y_m / up)
    refine = 2 if source_ratio * pitch_span / hi < 6.0 else 1
    # the propagating disk at the shortest wavelength spans 2/lambda of the 1/pitch frequencies
    box_rows = min(1.0, 2 * hm.pitch_y_m / up / lo + 6.0 / fft_shape[0])
    box = box_rows * min(1.0, 2 * hm.pitch_x_m / up / lo + 6.0 / fft_shape[1])
    return FFTPlan(fft_shape=fft_shape, upsampling=up, n_levels=n_inner + 4,
                   gamma_step_per_m=dg, gamma_min_per_m=gamma_min, refine=refine,
                   box_fraction=box, row_fraction=box_rows)


def _direction_bytes(n_dir: float, n_wl: float) -> float:
    return _BYTES_PER_DIRECTION * n_dir + _BYTES_PER_DIRECTION_WAVELENGTH * n_dir * n_wl


def polarimetric_bytes(n_directions: float, n_wavelengths: float, *, mueller: bool = False,
                       stokes: bool = False) -> tuple[float, float]:
    """(memory, file) bytes of the polarimetric output of a lobe (``--polarimetric``: the
    Mueller matrices, 128 bytes per direction and wavelength; ``--stokes``: 32 more)."""
    if not (mueller or stokes):
        return 0.0, 0.0
    values = float(n_directions) * float(n_wavelengths)
    disk = values * ((_BYTES_PER_MUELLER_VALUE if mueller else 0.0)
                     + (_BYTES_PER_STOKES_VALUE if stokes else 0.0))
    return disk + _BYTES_PER_MUELLER_DIRECTION * float(n_directions), disk


def directions_estimate(n_directions: float, n_wavelengths: int, *, mueller: bool = False,
                        stokes: bool = False) -> Estimate:
    """The part of a BRDF's memory that only the directions and wavelengths set.

    Cheap (no look at the map): :func:`check_memory` on it refuses an absurd ``--resolution``
    at once, before the surface is even analysed. ``mueller``/``stokes``: with the
    polarimetric output (:func:`polarimetric_bytes`).
    """
    d = _direction_bytes(float(n_directions), float(n_wavelengths))
    pol, pol_disk = polarimetric_bytes(n_directions, n_wavelengths, mueller=mueller,
                                       stokes=stokes)
    parts = {"the outgoing directions": d}
    if pol:
        parts["the Mueller matrices"] = pol
    return Estimate("BRDF", _BASE_BYTES + d + pol,
                    seconds=_S_PER_DIRECTION_WAVELENGTH * n_directions * n_wavelengths,
                    disk_bytes=8.0 * n_directions * n_wavelengths + pol_disk,
                    parts=parts)


def brdf_estimate(hm: Any, *, wavelengths_m: Any, theta_i_rad: float, n_directions: float,
                  rtol: float = 0.01, source_ratio: float = 0.0, method: str = "levels",
                  refine: int | None = None, mueller: bool = False,
                  stokes: bool = False, polarization: str | None = None) -> Estimate:
    """Memory, time and file size of :func:`scatterkit.brdf` on ``hm``.

    Parameters
    ----------
    hm : HeightMap
        The (pre-processed) map.
    wavelengths_m : array_like
        The wavelengths, metres.
    theta_i_rad : float
        Incidence, rad.
    n_directions : float
        Outgoing directions (``resolution**2`` on the grid).
    rtol, source_ratio, method, refine, polarization
        As for :func:`scatterkit.brdf` (``source_ratio`` = radius / distance; ``polarization``
        None: its default).
    mueller, stokes : bool
        With the polarimetric output (``polarimetric=True``, ``stokes=``).

    Returns
    -------
    Estimate
        ``parts``: ``"the outgoing directions"``, ``"the FFT grids"``, ``"the height map"``
        (and ``"the Mueller matrices"``).
    """
    wl = np.atleast_1d(np.asarray(wavelengths_m, dtype=float))
    # a rough map that would need heavy upsampling takes the geometric route (no upsampled FFT
    # grids; scatterkit.geometric.route): sized without the upsampling, on the high side
    from types import SimpleNamespace

    from .geometric.routing import heavy_upsampling, masked_steps_plan, rough_and_upsampled

    src = SimpleNamespace(theta_i_rad=theta_i_rad)
    kw = {"wavelengths": wl, "rtol": rtol}
    geometric = method != "geometric" and rough_and_upsampled(hm, src, kw) is not None
    # a smooth map whose upsampling would be heavy for a few steep points: the route masks
    # those points instead and runs the wave route on the map as it is (no upsampling)
    masked = (not geometric and method != "geometric"
              and heavy_upsampling(hm, src, kw) is not None
              and masked_steps_plan(hm, src, kw) is not None)
    plan = fft_plan(hm, theta_i_rad=theta_i_rad, wavelength_range_m=(wl.min(), wl.max()),
                    rtol=rtol, source_ratio=source_ratio, upsample=not (geometric or masked))
    if refine is not None:
        import dataclasses

        plan = dataclasses.replace(plan, refine=int(refine))
    rows, cols = hm.shape
    dirs = _direction_bytes(float(n_directions), float(wl.size))
    grids = plan.grid_bytes() + plan.cache_bytes()
    mapb = _BYTES_PER_MAP_POINT * rows * cols * plan.upsampling**2
    if polarization is None:
        from .lobe import DEFAULT_POLARIZATION as polarization
    if polarization != "church" and not geometric:
        t = _TREATMENT_BYTES
        points = plan.fft_shape[0] * plan.fft_shape[1]
        grids += points * (t["fft"] + t["box"] * plan.refine**2 * plan.box_fraction)
        mapb += t["map"] * rows * cols * plan.upsampling**2
        dirs += float(n_directions) * (t["direction"] + t["direction_wavelength"] * wl.size)
    if method == "exact":
        grids = 48.0 * plan.fft_shape[0] * plan.fft_shape[1]
        seconds = (_S_PER_EXACT_POINT * wl.size * n_directions * plan.fft_shape[0]
                   * plan.fft_shape[1])
    else:
        seconds = (_S_PER_FFT_POINT * plan.fft_points * plan.level_evaluations(wl)
                   + _S_PER_DIRECTION_WAVELENGTH * n_directions * wl.size)
    # the file: brdf (float64) per direction and wavelength, colour and luminance per direction
    disk = 8.0 * n_directions * wl.size + 56.0 * n_directions
    pol, pol_disk = polarimetric_bytes(n_directions, wl.size, mueller=mueller, stokes=stokes)
    parts = {"the outgoing directions": dirs, "the FFT grids": grids, "the height map": mapb}
    if pol:
        parts["the Mueller matrices"] = pol
    return Estimate("BRDF", _BASE_BYTES + dirs + grids + mapb + pol, seconds=seconds,
                    disk_bytes=disk + pol_disk, parts=parts)


def largest_resolution(estimate: Estimate, n_wavelengths: int, available: float) -> int:
    """The largest ``--resolution`` whose BRDF fits in ``available`` bytes, other parts equal."""
    fixed = estimate.memory_bytes - estimate.parts.get("the outgoing directions", 0.0)
    room = available - fixed
    per = _BYTES_PER_DIRECTION + _BYTES_PER_DIRECTION_WAVELENGTH * n_wavelengths
    pol = estimate.parts.get("the Mueller matrices", 0.0)
    if pol:  # the polarimetric output grows with the directions too: its bytes per direction
        n_dir = max(estimate.parts.get("the outgoing directions", 0.0) / per, 1.0)
        room += pol
        per += pol / n_dir
    return max(0, int(math.sqrt(max(room, 0.0) / per)))


def table_estimate(hm: Any, *, n_theta: int, n_sources: int, wavelengths_m: Any,
                   resolution: int, theta_max_rad: float, workers: int = 1,
                   sources_per_chunk: int | None = None, rtol: float = 0.01,
                   source_ratio_max: float = 0.0, mueller: bool = False) -> Estimate:
    """Memory, time and disk of :func:`scatterkit.tables.brdf_table`.

    The assembly holds the whole table (float32, plus the luminance computed from it in
    float64); each worker holds one chunk (float64 while evaluating) and one frequency
    response. On disk: the chunks in ``<output>.parts/`` and the table itself, both at most
    4 bytes per value (the table is compressed). ``mueller`` (``--polarimetric``): the assembly
    also holds the Mueller matrices, float32, 64 bytes per value, and writes them (at most as
    much again on disk).
    """
    wl = np.atleast_1d(np.asarray(wavelengths_m, dtype=float))
    n_dir = float(resolution) ** 2
    values = float(n_theta) * n_sources * wl.size * n_dir
    per_chunk = float(sources_per_chunk or n_sources)
    one = brdf_estimate(hm, wavelengths_m=wl, theta_i_rad=theta_max_rad, n_directions=n_dir,
                        rtol=rtol, source_ratio=source_ratio_max)
    worker = (one.parts["the FFT grids"] + one.parts["the height map"]
              + _direction_bytes(n_dir, wl.size) + 8.0 * per_chunk * wl.size * n_dir)
    n_workers = max(1, int(workers))
    assembly = 4.0 * values + 16.0 * values
    pol = (64.0 * values + _BYTES_PER_MUELLER_DIRECTION * n_dir) if mueller else 0.0
    memory = (_BASE_BYTES + max(assembly + pol, n_workers * worker)
              + _BASE_BYTES * (n_workers - 1))
    seconds = (n_theta * (one.seconds - _S_PER_DIRECTION_WAVELENGTH * n_dir * wl.size)
               + _S_PER_DIRECTION_WAVELENGTH * values) / n_workers
    parts = {"the assembled table": assembly, "the workers": n_workers * worker}
    if mueller:
        parts["the Mueller matrices"] = pol
    return Estimate("table", memory, seconds=seconds,
                    disk_bytes=8.0 * values + (64.0 * values if mueller else 0.0), parts=parts)


def fit_estimate(hm: Any, *, data: list[Any], incidence_offset: bool, rtol: float = 0.01,
                 walkers: int = 32, max_steps: int = 20000, max_nodes: int = 4096) -> Estimate:
    """Memory and time of :func:`scatterkit.inference.fit` (forward models and chain).

    The time is an upper bound: the chain stops before ``max_steps`` once it has converged.
    Each data set builds a frequency response at one incidence (three with an incidence
    offset) and radial profiles of its directions (up to ``max_nodes`` nodes per direction and
    wavelength); the chain keeps ``max_steps x walkers`` positions and log-probabilities.
    """
    models = 0.0
    seconds = 0.0
    n_inc = 3 if incidence_offset else 1
    for d in data:
        wl = np.atleast_1d(np.asarray(d.wavelengths_m, float))
        plan = fft_plan(hm, theta_i_rad=float(d.theta_i_rad),
                        wavelength_range_m=(wl.min(), wl.max()), rtol=rtol)
        points = plan.fft_shape[0] * plan.fft_shape[1]
        response = plan.grid_bytes() + plan.cache_bytes()
        profiles = 8.0 * wl.size * np.size(d.u) * max_nodes
        models = max(models, response) + n_inc * profiles
        seconds += n_inc * (_S_PER_FORWARD_MODEL
                            + _S_PER_FFT_POINT * points * plan.level_evaluations(wl))
        # the chain, at most max_steps (it stops once converged)
        seconds += _S_PER_CHAIN_POINT * max_steps * walkers * np.size(d.u) * wl.size
    chain = 8.0 * max_steps * walkers * 8
    rows, cols = hm.shape
    mapb = _BYTES_PER_MAP_POINT * rows * cols
    return Estimate("fit", _BASE_BYTES + models + chain + mapb, seconds=seconds,
                    parts={"the forward models": models, "the chain": chain,
                           "the height map": mapb})


def render_estimate(scene: Any, *, spp: float | None = None) -> Estimate:
    """Memory and time of :func:`scatterkit.render.render` for a loaded scene.

    Films: one per light-tracing slot (float32; at least 4, one per thread above that) plus
    the accumulator, 16 camera sub-passes (float64) and the colour images, per pixel and
    wavelength; the photon buffers of the merging (per slot 4 photons per path of a batch,
    ``32 + 4 n_lambda`` bytes each); the wave-optics tables the scene loads are counted at
    their size in memory (from their files).
    """
    from scatterkit.render.engine import PATHS_PER_SLOT, PHOTONS_PER_PATH, light_slots

    st = scene.settings
    w, h = int(st.width), int(st.height)
    nl = int(st.wavelengths.size)
    slots = light_slots()
    per_pixel = nl * (slots * 4 + 8 + 16 * 8 + 8 + 4) + 64
    films = float(w * h * per_pixel)
    photons = float(slots * PATHS_PER_SLOT * PHOTONS_PER_PATH * (32 + 4 * nl))
    tables = 0.0
    for path in _scene_tables(scene):
        try:
            tables += 3.0 * os.path.getsize(path)
        except OSError:
            continue
    n_paths = float(st.spp if spp is None else spp) * w * h
    return Estimate("render", _BASE_BYTES + films + photons + tables,
                    seconds=_S_PER_PATH * n_paths, disk_bytes=w * h * (nl * 4 + 40),
                    parts={"the image buffers": films, "the photon buffers": photons,
                           "the surface tables": tables})


def _scene_tables(scene: Any) -> list[str]:
    """The table files of a scene's measured materials."""
    out = []
    for mat in dict(getattr(scene, "materials", {}) or {}).values():
        out.extend(str(t) for t in (getattr(mat, "tables", None) or ()))
    return out


def export_estimate(ds: Any, kind: str, fmt: str) -> Estimate:
    """Memory and file size of an export (:mod:`scatterkit.exchange`).

    CSV: one row per value inside the unit disk (about 70 characters for a lobe, 100 for a
    table, 40 for a flatland curve), built in memory before it is written; Zemax: 36
    azimuths x about 90 radial angles per incidence.
    """
    loaded = float(ds.nbytes)
    if fmt == "csv":
        if kind == "flatland":
            rows, per_row = float(ds["wavelength"].size * ds["theta_o"].size), 40.0
        else:
            fraction = math.pi / 4 if "v" in ds.sizes else 1.0  # only inside the unit disk
            rows = float(ds["brdf"].size) * fraction
            per_row = 100.0 if kind == "table" else 70.0
        size = rows * per_row
        return Estimate("export", _BASE_BYTES + loaded + 2.2 * size, seconds=2e-6 * rows,
                        disk_bytes=size, parts={"the CSV text": 2.2 * size,
                                                "the data read": loaded})
    n_aoi = int(ds.sizes.get("theta_i", 1))
    size = n_aoi * 36 * 100 * 14.0
    return Estimate("export", _BASE_BYTES + loaded + 3 * size, seconds=1e-5 * n_aoi * 3600,
                    disk_bytes=size, parts={"the data read": loaded})
