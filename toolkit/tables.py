"""BRDF tables over incidence and source coherence, and the executors that compute them.

A table samples the coherence-dependent BRDF of Steinberg & Yan 2021 (Eqs. 42-44, see
:mod:`scatterkit.lobe`) over a grid of incidence angles :math:`\\theta_i` and angular source
sizes :math:`\\rho/s` (in the far-field model only the ratio of source radius to distance
enters, physics.md 9.5). The source-independent part, the frequency response of Eq. 43
(:class:`scatterkit.response.FrequencyResponse`), is computed once per incidence and reused
for every source of that incidence; only the coherence weighting of Eq. 44 is repeated per
source.

Sweeps are cut into chunks (one incidence, a block of sources). Each finished chunk is written
atomically (a temporary file in the same folder, then :func:`os.replace`) into
``<output>.parts/``; a rerun skips the chunks found there, and the final file is assembled
atomically as well, so an interruption at any point leaves no corrupt table.

Layout of the table file (netCDF-4, engine ``h5netcdf``)
--------------------------------------------------------
Dimensions ``theta_i`` (rad), ``source_ratio`` (:math:`\\rho/s`, dimensionless, the index
coordinate of the source axis), ``wavelength`` (m), ``v`` and ``u`` (direction cosines
:math:`e_y`, :math:`e_x` of the outgoing direction in the map frame, pixel centres over
[-1, 1], as :func:`scatterkit.lobe.direction_grid`).

``brdf`` (theta_i, source_ratio, wavelength, v, u), float32, 1/sr
    Natural (unpolarised) incident light, polarisation-blind detection; NaN outside the unit
    disk and outside the cone the pitch resolves.
``brdf_rel_error`` (theta_i, source_ratio, wavelength, v, u), float32, 1
    The engine's estimate of the relative error of each ``brdf`` value against its exact
    evaluation (:func:`scatterkit.lobe.brdf`, docs/brdf-accuracy.md); inf where the value is
    0, NaN where ``brdf`` is NaN.
``brdf_luminance`` (theta_i, source_ratio, v, u), float32, 1/sr
    Luminance-weighted BRDF under the table's illuminant.
``albedo`` (theta_i, source_ratio, wavelength), ``albedo_specular`` (theta_i, wavelength)
    Directional-hemispherical reflectance and its coherent part.
``source_distance`` (source_ratio), m, and ``angular_radius`` (source_ratio), rad
    Non-index coordinates: the distances the user asked for (NaN when the sweep was given
    in angular radii) and :math:`\\arcsin(\\rho/s)`.
``n``, ``kappa`` (wavelength)
    Refractive index of the material.
``mueller`` (theta_i, source_ratio, wavelength, v, u, row, col), float32, 1/sr (``polarimetric``)
    The Mueller-matrix BRDF of every entry, SCATMECH's Stokes convention in the s/p frames of
    :mod:`scatterkit.mueller` (row: scattered Stokes index, col: incident); ``mueller[..., 0,
    0]`` is ``brdf``. 64 bytes per value of ``brdf`` (9 x 16 x 32 x 64^2 x 64 B = 1.2 GB
    in memory at assembly for the default grid, less on disk: compressed).

A path tracer interpolates linearly in ``theta_i``, in :math:`\\log(\\rho/s)` and in the
direction cosines. Memory: the table takes ``8 n_theta n_source n_wavelength resolution^2``
bytes (``brdf`` and ``brdf_rel_error``, float32 each: 9 x 16 x 32 x 64^2 x 8 B = 151 MB at the
default resolution 64; 604 MB at 128); the
assembly holds it in memory once, a worker holds one chunk plus one frequency response.

Executors
---------
:func:`make_executor` returns a :class:`concurrent.futures.Executor` with one extra method,
``share(obj)``: local processes (default; the shared objects reach each worker process once,
through the pool initialiser), an existing Dask distributed cluster (``scheduler=ADDRESS``;
shared objects are scattered to every worker once) or the calling process (``workers=0``).
``scatterkit fit`` uses the same helper for independent fits.

References
----------
Steinberg, S. and Yan, L.-Q. (2021). A Generic Framework for Physical Light Transport.
ACM Trans. Graph. 40(4), Sec. 8.1, Eqs. 42-44.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import errno
import hashlib
import json
import math
import os
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import SamplingWarning, ScatterkitError, ScatterkitValueError
from .output import atomic_write, write_bytes

__all__ = [
    "ExecutorError",
    "SurfacePayload",
    "SweepError",
    "TableResult",
    "TableSpec",
    "brdf_table",
    "compute_chunk",
    "make_executor",
    "parse_grid",
]


class ExecutorError(ScatterkitError):
    """The executor cannot run tasks (unreachable scheduler, workers lost for good)."""


class SweepError(ScatterkitError):
    """A sweep stopped; the chunks finished so far are kept and a rerun resumes."""


# -- grids -----------------------------------------------------------------------------------
def parse_grid(text: str, *, parse: Callable[[str], float] = float) -> np.ndarray:
    """Parse ``START:STOP:N`` (linear), ``START:STOP:N:log``, ``a,b,c`` or one value.

    Parameters
    ----------
    text : str
        The grid; both ends are included (``0:80:9`` gives 0, 10, ..., 80).
    parse : callable
        Turns one field into a float (e.g. :func:`scatterkit.units.parse_length` for lengths).

    Returns
    -------
    (n,) ndarray of float

    Examples
    --------
    >>> parse_grid("0:80:9").tolist()[:3]
    [0.0, 10.0, 20.0]
    >>> parse_grid("1:100:3:log").round(6).tolist()
    [1.0, 10.0, 100.0]
    """
    parts = [p.strip() for p in str(text).split(":")]
    try:
        if len(parts) == 1:
            values = np.array([parse(p) for p in parts[0].split(",") if p.strip()], dtype=float)
        elif len(parts) in (3, 4):
            start, stop, n = parse(parts[0]), parse(parts[1]), int(parts[2])
            if n < 1:
                raise ScatterkitValueError(f"grid {text!r}: N must be at least 1, got {n}")
            if len(parts) == 4:
                if parts[3].lower() not in ("log", "geom"):
                    raise ScatterkitValueError(
                        f"grid {text!r}: the fourth field must be 'log', got {parts[3]!r}")
                if start <= 0 or stop <= 0:
                    raise ScatterkitValueError(
                        f"grid {text!r}: a log grid needs positive ends, got {start}, {stop}")
                values = np.geomspace(start, stop, n)
            else:
                values = np.linspace(start, stop, n)
        else:
            raise ScatterkitValueError(
                f"grid {text!r} must read START:STOP:N, START:STOP:N:log, a,b,c or one value")
    except ScatterkitValueError:
        raise
    except ValueError as exc:
        raise ScatterkitValueError(f"cannot read grid {text!r}: {exc}") from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise ScatterkitValueError(f"grid {text!r} has no finite value")
    return values


# -- executors -------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Shared:
    """Token standing for an object shared with the local worker processes."""

    key: str


_WORKER_SHARED: dict[str, Any] = {}


def _init_worker(shared: dict[str, Any], fft_threads: int) -> None:
    _WORKER_SHARED.clear()
    _WORKER_SHARED.update(shared)
    # share the cores between the worker processes instead of oversubscribing them
    # (pocketfft splits independent 1-D transforms across threads: results do not change)
    from . import _fft

    _fft.WORKERS = fft_threads
    with contextlib.suppress(Exception):  # numba's parallel kernels (scatterkit._kernels)
        import numba

        numba.set_num_threads(max(1, min(fft_threads, numba.config.NUMBA_NUM_THREADS)))


def _resolve(value: Any) -> Any:
    if isinstance(value, _Shared):
        return _WORKER_SHARED[value.key]
    return value


def _call_resolved(fn: Callable[..., Any], args: tuple, kwargs: dict) -> Any:
    return fn(*(_resolve(a) for a in args), **{k: _resolve(v) for k, v in kwargs.items()})


class _SerialExecutor(cf.Executor):
    """Runs every task at submission, in the calling process (``workers=0``)."""

    kind = "serial"
    n_workers = 1

    def __init__(self) -> None:
        self._shared: dict[str, Any] = {}

    def share(self, obj: Any) -> Any:
        """Return a handle to pass to :meth:`submit` in place of ``obj``."""
        key = f"shared-{len(self._shared)}"
        self._shared[key] = obj
        return _Shared(key)

    def submit(self, fn, /, *args, **kwargs):
        future: cf.Future = cf.Future()
        try:
            res = fn(*(self._get(a) for a in args), **{k: self._get(v) for k, v in kwargs.items()})
        except BaseException as exc:
            if isinstance(exc, KeyboardInterrupt):
                raise
            future.set_exception(exc)
        else:
            future.set_result(res)
        return future

    def _get(self, value: Any) -> Any:
        return self._shared[value.key] if isinstance(value, _Shared) else value

    def restart(self) -> None:
        """Nothing to restart in-process."""


class _LocalExecutor(cf.Executor):
    """A :class:`~concurrent.futures.ProcessPoolExecutor` whose shared objects reach each
    worker once (pool initialiser); :meth:`restart` replaces a broken pool."""

    kind = "local"

    def __init__(self, workers: int, mp_context: Any = None) -> None:
        self.n_workers = int(workers)
        self._mp_context = mp_context
        self._shared: dict[str, Any] = {}
        self._pool: cf.ProcessPoolExecutor | None = None

    def share(self, obj: Any) -> Any:
        """Return a handle to pass to :meth:`submit` in place of ``obj`` (call before the
        first submission; a later call restarts the pool)."""
        key = f"shared-{len(self._shared)}"
        self._shared[key] = obj
        if self._pool is not None:
            self.restart()
        return _Shared(key)

    def _ensure(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            ctx = self._mp_context
            if ctx is None:
                # not fork: numba, OpenMP and BLAS threads of the parent do not survive it
                import multiprocessing as mp

                methods = mp.get_all_start_methods()
                ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.n_workers, mp_context=ctx,
                initializer=_init_worker,
                initargs=(dict(self._shared), max(1, (os.cpu_count() or 1) // self.n_workers)))
        return self._pool

    def submit(self, fn, /, *args, **kwargs):
        return self._ensure().submit(_call_resolved, fn, args, kwargs)

    def restart(self) -> None:
        """Drop the current pool (e.g. after a worker died); the next task starts a new one."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)
            self._pool = None


class _DaskExecutor(cf.Executor):
    """Tasks on an existing Dask distributed cluster; shared objects are scattered once."""

    kind = "dask"

    def __init__(self, client: Any, *, own_client: bool) -> None:
        self.client = client
        self._own = own_client
        self._executor = client.get_executor(pure=False)

    @property
    def n_workers(self) -> int:
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def share(self, obj: Any) -> Any:
        """Scatter ``obj`` to every worker once; returns the future to pass to :meth:`submit`."""
        return self.client.scatter(obj, broadcast=True, hash=False)

    def submit(self, fn, /, *args, **kwargs):
        return self._executor.submit(fn, *args, **kwargs)

    def restart(self) -> None:
        """The scheduler reassigns the tasks of lost workers itself; nothing to do."""

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with contextlib.suppress(Exception):
            self._executor.shutdown(wait=wait and not cancel_futures)
        if self._own:
            with contextlib.suppress(Exception):
                self.client.close()


def make_executor(
    scheduler: str | Any | None = None,
    workers: int | None = None,
    *,
    timeout_s: float = 10.0,
    mp_context: Any = None,
) -> cf.Executor:
    """An executor for independent tasks: local processes, a Dask cluster, or in-process.

    Parameters
    ----------
    scheduler : str or distributed.Client, optional
        Address of a running Dask distributed scheduler (``tcp://host:8786``) or a connected
        client. None (default) runs on local processes.
    workers : int, optional
        Number of local worker processes (default: ``min(2, cpu_count)``); 0 runs every task
        in the calling process at submission (debugging, tiny jobs). Ignored with a scheduler.
    timeout_s : float
        How long to try to reach the scheduler, seconds.
    mp_context : multiprocessing context, optional
        Start method of the local processes (default ``forkserver`` where available, else
        ``spawn``; never ``fork``, which OpenMP and numba threads of the parent do not
        survive). Task functions must then be importable (module level).

    Returns
    -------
    concurrent.futures.Executor
        With ``submit``, ``map`` and ``shutdown`` as usual, plus ``share(obj)`` (a handle that
        stands for ``obj`` in the arguments of later submissions: sent to each worker once, not
        per task), ``restart()`` (after a lost local worker), ``kind`` (``"local"``,
        ``"dask"`` or ``"serial"``) and ``n_workers``. Use it as a context manager.

    Raises
    ------
    ExecutorError
        If the scheduler cannot be reached within ``timeout_s``.
    ScatterkitValueError
        For a negative number of workers.

    Examples
    --------
    >>> with make_executor(workers=0) as ex:
    ...     data = ex.share([1, 2, 3])
    ...     ex.submit(sum, data).result()
    6
    """
    if scheduler is not None:
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover - optional dependency
            raise ExecutorError(
                "--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
        if isinstance(scheduler, Client):
            return _DaskExecutor(scheduler, own_client=False)
        try:
            client = Client(str(scheduler), timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(
                f"cannot reach the Dask scheduler at {scheduler!r} within {timeout_s:g} s "
                f"({type(exc).__name__}: {exc}); start one (`dask scheduler`, `dask worker "
                "ADDRESS`) or leave out --scheduler to run on local processes") from None
        return _DaskExecutor(client, own_client=True)
    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    workers = int(workers)
    if workers < 0:
        raise ScatterkitValueError(f"workers must be >= 0, got {workers}")
    if workers == 0:
        return _SerialExecutor()
    return _LocalExecutor(workers, mp_context=mp_context)


# -- the sweep specification -----------------------------------------------------------------
@dataclass(frozen=True)
class TableSpec:
    """Everything that defines a table except the surface (SI units, plain types).

    Attributes
    ----------
    theta_i_rad : tuple of float
        Incidence polar angles, rad, in [0, pi/2).
    phi_i_rad : float
        Incidence azimuth from the map's +x axis, rad.
    source_ratio : tuple of float
        :math:`\\rho/s` of each source, in [0, 1).
    source_distance_m : tuple of float or None
        The distances the ratios came from (with ``source_radius_m``), metres.
    source_radius_m : float or None
        Source radius, metres, when the sweep is over distances.
    wavelengths_m, edges_m : tuple of float
        Wavelengths (n) and bin edges (n + 1), metres.
    eps_real, eps_imag : tuple of float
        Permittivity of the material at each wavelength.
    material : str
        Its name.
    spectrum : str
        Illuminant of the luminance channel.
    resolution : int
        Direction-cosine samples per axis.
    kernel, model, window : str
        Source kernel, BRDF model, field window (see :func:`scatterkit.lobe.brdf`).
    polarization : str
        Polarisation treatment (:data:`scatterkit.treatment.TREATMENTS`; default that of
        :func:`scatterkit.lobe.brdf`).
    rtol : float
        Target relative error of the fast route.
    sources_per_chunk : int
        Sources per task (one incidence each).
    """

    theta_i_rad: tuple[float, ...]
    phi_i_rad: float
    source_ratio: tuple[float, ...]
    source_distance_m: tuple[float, ...] | None
    source_radius_m: float | None
    wavelengths_m: tuple[float, ...]
    edges_m: tuple[float, ...]
    eps_real: tuple[float, ...]
    eps_imag: tuple[float, ...]
    material: str
    spectrum: str
    resolution: int
    kernel: str = "ball"
    model: str = "rr"
    window: str = "hann"
    rtol: float = 0.01
    sources_per_chunk: int = 0
    polarization: str = "auto"

    @property
    def eps(self) -> np.ndarray:
        """Complex permittivity per wavelength."""
        return np.asarray(self.eps_real) + 1j * np.asarray(self.eps_imag)

    def chunks(self) -> list[tuple[int, tuple[int, ...]]]:
        """(incidence index, source indices) of every task, incidence-major."""
        n_src = len(self.source_ratio)
        per = self.sources_per_chunk or n_src
        return [(i, tuple(range(j, min(j + per, n_src))))
                for i in range(len(self.theta_i_rad)) for j in range(0, n_src, per)]

    def digest(self, surface_digest: str) -> str:
        """SHA-256 of the specification and the surface: the identity of a sweep."""
        text = json.dumps({"spec": asdict(self), "surface": surface_digest}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    def nbytes(self) -> int:
        """Bytes of the ``brdf`` and ``brdf_rel_error`` variables of the table (float32)."""
        return (8 * len(self.theta_i_rad) * len(self.source_ratio) * len(self.wavelengths_m)
                * self.resolution**2)


def _surface_digest(hm: Any) -> str:
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(hm.heights_m, dtype=np.float64).tobytes())
    digest.update(repr((hm.shape, float(hm.pitch_x_m), float(hm.pitch_y_m))).encode())
    return digest.hexdigest()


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
            from .heightmap import HeightMap

            self._hm = HeightMap(self.heights_m, *self.pitch_m, source=self.source)
        return self._hm


_RESPONSES: dict[Any, Any] = {}


def _response_for(hm: Any, digest: str, spec: TableSpec, i_theta: int) -> Any:
    """The frequency response of one incidence, kept for the next task of that incidence."""
    from .response import FrequencyResponse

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

    from .lobe import direction_grid, evaluate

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
    from .response import prepare_field
    from .source import BALL_FIRST_ZERO, DISK_FIRST_ZERO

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


# -- the sweep -------------------------------------------------------------------------------
@dataclass
class TableResult:
    """What :func:`brdf_table` did.

    Attributes
    ----------
    path : Path
        The table file.
    n_chunks, computed, skipped : int
        Chunks in the sweep, computed now, found finished on disk.
    seconds : float
        Wall time, s.
    task_seconds : list of float
        Compute time of each task computed now, measured on the worker, s.
    workers : set of str
        ``host:pid`` of the workers that computed them.
    retries : int
        Tasks resubmitted after a lost worker.
    notes : list of str
        Warnings of the pre-flight check.
    """

    path: Path
    n_chunks: int
    computed: int = 0
    skipped: int = 0
    seconds: float = 0.0
    task_seconds: list[float] = field(default_factory=list)
    workers: set[str] = field(default_factory=set)
    retries: int = 0
    notes: list[str] = field(default_factory=list)


def _lost_worker(exc: BaseException) -> bool:
    """Whether a task failed because its worker went away (then it is resubmitted)."""
    from concurrent.futures.process import BrokenProcessPool

    if isinstance(exc, BrokenProcessPool | cf.CancelledError):
        return True
    name = type(exc).__name__
    return name in ("KilledWorker", "CommClosedError", "FutureCancelledError")


def make_spec(
    surface: Any,
    *,
    theta_i_rad: Iterable[float],
    phi_i_rad: float = 0.0,
    source_ratio: Iterable[float] | None = None,
    source_radius_m: float | None = None,
    source_distance_m: Iterable[float] | None = None,
    material: Any = "aluminium",
    wavelengths: Any = None,
    spectrum: Any = "D65",
    resolution: int = 64,
    kernel: str = "ball",
    model: str = "rr",
    window: str = "hann",
    rtol: float = 0.01,
    sources_per_chunk: int | None = None,
    polarization: str | None = None,
) -> TableSpec:
    """Build and check a :class:`TableSpec` (arguments as :func:`brdf_table`)."""
    from .lobe import DEFAULT_POLARIZATION
    from .materials import Material
    from .spectra import SpectralSampling
    from .treatment import check_treatment

    polarization = DEFAULT_POLARIZATION if polarization is None else polarization
    check_treatment(polarization)

    if (source_ratio is None) == (source_distance_m is None):
        raise ScatterkitValueError(
            "give either source_ratio (rho/s) or source_radius_m with source_distance_m")
    distances = None
    if source_distance_m is not None:
        if source_radius_m is None or not float(source_radius_m) > 0:
            raise ScatterkitValueError(
                f"a sweep over source distances needs a positive source radius, got "
                f"{source_radius_m!r} m")
        distances = np.atleast_1d(np.asarray(source_distance_m, dtype=float))
        if np.any(distances <= float(source_radius_m)):
            bad = float(distances[distances <= float(source_radius_m)][0])
            raise ScatterkitValueError(
                f"source distance {bad:.4g} m does not exceed the source radius "
                f"{float(source_radius_m):.4g} m: the source would enclose the surface")
        ratios = float(source_radius_m) / distances
    else:
        ratios = np.atleast_1d(np.asarray(source_ratio, dtype=float))
    sampling = SpectralSampling.coerce(wavelengths)
    wl = np.asarray(sampling.wavelengths_m, dtype=float)
    mat = Material.resolve(material)
    eps = np.asarray(mat.index(wl), dtype=complex) ** 2
    n_src = ratios.size
    per = int(sources_per_chunk or n_src)
    if per < 1:
        raise ScatterkitValueError(f"sources_per_chunk must be >= 1, got {per}")
    return TableSpec(
        theta_i_rad=tuple(float(t) for t in np.atleast_1d(np.asarray(theta_i_rad, float))),
        phi_i_rad=float(phi_i_rad),
        source_ratio=tuple(float(r) for r in ratios),
        source_distance_m=None if distances is None else tuple(float(d) for d in distances),
        source_radius_m=None if source_radius_m is None else float(source_radius_m),
        wavelengths_m=tuple(float(x) for x in wl),
        edges_m=tuple(float(x) for x in sampling.edges_m),
        eps_real=tuple(float(e) for e in eps.real), eps_imag=tuple(float(e) for e in eps.imag),
        material=mat.name, spectrum=str(spectrum or "D65"), resolution=int(resolution),
        kernel=kernel, model=model, window=window, rtol=float(rtol),
        sources_per_chunk=0 if per >= n_src else per, polarization=str(polarization),
    )


def brdf_table(
    surface: Any,
    output: str | os.PathLike,
    *,
    theta_i_rad: Iterable[float],
    phi_i_rad: float = 0.0,
    source_ratio: Iterable[float] | None = None,
    source_radius_m: float | None = None,
    source_distance_m: Iterable[float] | None = None,
    material: Any = "aluminium",
    wavelengths: Any = None,
    spectrum: Any = "D65",
    resolution: int = 64,
    kernel: str = "ball",
    model: str = "rr",
    window: str = "hann",
    rtol: float = 0.01,
    sources_per_chunk: int | None = None,
    polarization: str | None = None,
    executor: cf.Executor | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    retries: int = 2,
    connect_timeout_s: float = 10.0,
    keep_parts: bool = False,
    progress: Callable[[int, int], None] | None = None,
    _task: Callable[..., dict] | None = None,
    polarimetric: bool = False,
) -> TableResult:
    """Compute a BRDF table over incidence x source size and write it as one netCDF file.

    Parameters
    ----------
    surface : HeightMap or path
        The measured patch.
    output : path
        The table file (``.nc``). Finished chunks go to ``<output>.parts/`` until the table is
        complete; a rerun with the same arguments resumes from them.
    theta_i_rad : (n_theta,) array_like
        Incidence polar angles, rad, in [0, pi/2).
    phi_i_rad : float
        Incidence azimuth from the map's +x axis, rad.
    source_ratio : (n_source,) array_like, optional
        :math:`\\rho/s` of each source (angular radius :math:`\\arcsin(\\rho/s)`), in [0, 1).
    source_radius_m : float, optional
        Source radius, metres, with ``source_distance_m``.
    source_distance_m : (n_source,) array_like, optional
        Source distances, metres (alternative to ``source_ratio``).
    material, wavelengths, kernel, model, window, rtol, polarization
        As :func:`scatterkit.brdf` (``polarization``: its default when None).
    spectrum : str or Spectrum
        Illuminant of the ``brdf_luminance`` channel (default D65).
    resolution : int
        Direction-cosine samples per axis (default 64; see the module docstring for memory).
    sources_per_chunk : int, optional
        Sources per task (default: all the sources of an incidence in one task, so that one
        frequency response serves them all).
    executor : Executor from :func:`make_executor`, optional
        Where to run the tasks; else one is made from ``scheduler`` and ``workers``.
    scheduler : str, optional
        Address of a Dask distributed scheduler.
    workers : int, optional
        Local worker processes (default ``min(2, cpu_count)``; 0 = in-process).
    retries : int
        How many times the tasks of a lost worker are resubmitted.
    connect_timeout_s : float
        How long to try to reach the scheduler, seconds.
    keep_parts : bool
        Keep ``<output>.parts/`` after the table is assembled.
    progress : callable, optional
        ``progress(done, total)`` after each chunk.
    polarimetric : bool
        Also write ``mueller`` (theta_i, source_ratio, wavelength, v, u, row, col), the
        Mueller-matrix BRDF of every entry (float32, 1/sr; ``mueller[..., 0, 0]`` is ``brdf``;
        :mod:`scatterkit.mueller`), made from the entries at assembly (the chunks do not
        change): 64 bytes per value of ``brdf``, eight times the rest of the table.

    Returns
    -------
    TableResult

    Raises
    ------
    ScatterkitValueError
        For a grid the surface cannot resolve (:func:`check_grid`) or parts of another sweep.
    ExecutorError
        Unreachable scheduler.
    SweepError
        The disk filled up, a task failed or workers kept dying; the finished chunks are kept.
    """
    from .heightmap import HeightMap

    t0 = time.perf_counter()
    if not isinstance(surface, HeightMap):
        from scatterkit.data_formats import read

        surface = read(surface)
    spec = make_spec(surface, theta_i_rad=theta_i_rad, phi_i_rad=phi_i_rad,
                     source_ratio=source_ratio, source_radius_m=source_radius_m,
                     source_distance_m=source_distance_m, material=material,
                     wavelengths=wavelengths, spectrum=spectrum, resolution=resolution,
                     kernel=kernel, model=model, window=window, rtol=rtol,
                     sources_per_chunk=sources_per_chunk, polarization=polarization)
    if polarimetric:
        _mueller_treatment(spec)  # a treatment without a Mueller form is refused first
    notes = check_grid(surface, spec)
    for note in notes:
        warnings.warn(note, SamplingWarning, stacklevel=2)
    output = Path(output)
    digest = spec.digest(_surface_digest(surface))
    chunks = spec.chunks()
    result = TableResult(path=output, n_chunks=len(chunks), notes=notes)
    if output.is_file() and _table_digest(output) == digest and (
            not polarimetric or _has_variable(output, "mueller")):
        result.skipped = len(chunks)
        result.seconds = time.perf_counter() - t0
        return result
    parts = _prepare_parts(output, digest, spec)
    results: dict[tuple[int, int], dict] = {}
    todo = []
    for i, src in chunks:
        chunk = _load_chunk(_chunk_path(parts, i, src), spec, len(src))
        if chunk is None:
            todo.append((i, src))
        else:
            results[(i, src[0])] = chunk
    result.skipped = len(chunks) - len(todo)
    if progress is not None:
        progress(result.skipped, len(chunks))
    if todo:
        own = executor is None
        ex = make_executor(scheduler, workers, timeout_s=connect_timeout_s) if own else executor
        try:
            _run_tasks(ex, surface, spec, todo, parts, results, result, retries, progress,
                       _task or compute_chunk)
        finally:
            if own:
                ex.shutdown(wait=False, cancel_futures=True)
    try:
        _assemble(output, spec, results, digest, surface, polarimetric=polarimetric)
    except OSError as exc:
        raise SweepError(_disk_full_message(output, exc, len(chunks), len(chunks))) from None
    if not keep_parts:
        import shutil

        shutil.rmtree(parts, ignore_errors=True)
    result.seconds = time.perf_counter() - t0
    return result


def _prepare_parts(output: Path, digest: str, spec: TableSpec) -> Path:
    parts = output.with_name(output.name + ".parts")
    manifest = parts / "sweep.json"
    if parts.is_dir() and manifest.is_file():
        try:
            old = json.loads(manifest.read_text())
        except (OSError, ValueError):
            old = {}
        if old.get("digest") != digest:
            raise ScatterkitValueError(
                f"{parts} holds the chunks of a different sweep (other surface or arguments); "
                "delete that folder to start afresh or choose another output")
    parts.mkdir(parents=True, exist_ok=True)
    for stale in parts.glob(".*.tmp"):  # temporary files of an interrupted write
        with contextlib.suppress(OSError):
            stale.unlink()
    if not manifest.is_file():
        text = json.dumps({"digest": digest, "spec": asdict(spec)}, indent=1).encode()
        atomic_write(manifest, lambda fh: write_bytes(fh, text))
    return parts


def _run_tasks(ex, surface, spec, todo, parts, results, result, retries, progress, task):
    hm_handle = ex.share(SurfacePayload(surface))
    attempts = dict.fromkeys(((i, src) for i, src in todo), 0)
    pending: dict[Any, tuple[int, tuple[int, ...]]] = {}

    def submit(item):
        pending[ex.submit(task, hm_handle, spec, item[0], item[1])] = item

    for item in todo:
        submit(item)
    total = result.n_chunks
    try:
        while pending:
            done, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
            lost = []
            failed: list[tuple[tuple[int, tuple[int, ...]], BaseException]] = []
            # in submission order, and every finished chunk is saved before a failure is
            # reported (a set of futures has no order)
            for fut in sorted(done, key=lambda f: pending[f]):
                item = pending.pop(fut)
                i, src = item
                try:
                    chunk = fut.result()
                except BaseException as exc:
                    if isinstance(exc, KeyboardInterrupt):
                        raise
                    if _lost_worker(exc):
                        lost.append(item)
                    else:
                        failed.append((item, exc))
                    continue
                path = _chunk_path(parts, i, src)
                try:
                    _save_chunk(path, chunk)
                except OSError as exc:
                    raise SweepError(_disk_full_message(path, exc, len(results), total)) from None
                results[(i, src[0])] = chunk
                result.computed += 1
                result.task_seconds.append(float(chunk["seconds"]))
                result.workers.add(str(chunk.get("worker", "")))
                if progress is not None:
                    progress(len(results), total)
            if failed:
                (i, src), exc = failed[0]
                where = (f"theta_i = {math.degrees(spec.theta_i_rad[i]):.4g} deg, "
                         f"sources {src[0]}..{src[-1]}")
                if isinstance(exc, ScatterkitError):
                    raise SweepError(
                        f"the chunk at {where} failed: {exc}; {len(results)} of {total} chunks "
                        "are saved and a rerun resumes from them") from exc
                raise exc
            if lost:
                # a broken local pool fails all its pending tasks: restart and resubmit them
                for fut in list(pending):
                    if fut.done() and fut.exception() is not None and _lost_worker(
                            fut.exception()):
                        lost.append(pending.pop(fut))
                ex.restart()
                if getattr(ex, "kind", "") == "local":
                    lost.extend(pending.pop(f) for f in list(pending))
                for item in lost:
                    attempts[item] += 1
                    if attempts[item] > retries:
                        raise SweepError(
                            f"workers were lost {attempts[item]} times while computing "
                            f"theta_i = {math.degrees(spec.theta_i_rad[item[0]]):.4g} deg; "
                            f"{len(results)} of {total} chunks are saved and a rerun resumes "
                            "from them")
                    result.retries += 1
                    submit(item)
    except BaseException:
        for fut in pending:
            fut.cancel()
        raise


def _has_variable(path: Path, name: str) -> bool:
    try:
        import h5netcdf

        with h5netcdf.File(path, "r") as f:
            return name in f.variables
    except Exception:
        return False


def _mueller_treatment(spec: TableSpec) -> str:
    """The Mueller treatment of a table's entries (as :func:`scatterkit.mueller.treatment_of`)."""
    from .mueller import MUELLER_FACTORS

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
    from .lobe import direction_grid
    from .mueller import normalised_mueller, outgoing_angles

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

    from . import __version__
    from .lobe import ERROR_DESCRIPTION, direction_grid
    from .measurement import brdf_luminance
    from .spectra import SpectralSampling, resolve_spectrum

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
        from .mueller import MUELLER_ATTRS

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
