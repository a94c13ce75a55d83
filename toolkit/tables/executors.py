"""Executors of a table sweep: serial, local worker processes, a Dask cluster."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..errors import ScatterkitError, ScatterkitValueError


class ExecutorError(ScatterkitError):
    """The executor cannot run tasks (unreachable scheduler, workers lost for good)."""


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
    from .. import _fft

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
