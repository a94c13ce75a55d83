"""The sweep: specification, resume, tasks on an executor, retries, progress."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import math
import os
import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SamplingWarning, ScatterkitError, ScatterkitValueError
from ..output import atomic_write, write_bytes
from .assemble import _assemble, _has_variable, _mueller_treatment, _table_digest
from .chunks import (
    SurfacePayload,
    _chunk_path,
    _disk_full_message,
    _load_chunk,
    _save_chunk,
    check_grid,
    compute_chunk,
)
from .executors import make_executor
from .spec import SweepError, TableSpec, _surface_digest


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
    from ..lobe import DEFAULT_POLARIZATION
    from ..materials import Material
    from ..spectra import SpectralSampling
    from ..treatment import check_treatment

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
    from ..heightmap import HeightMap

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
