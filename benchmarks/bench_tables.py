"""Scale-out of the BRDF tables: speed-up from 1 to 2 local workers, overhead per task, Dask.

Sweep: a Gaussian surface (``--size`` square, 0.2 um pitch, rms 20 nm, correlation 1.5 um),
``--thetas`` incidences x ``--sources`` source sizes (rho/s log-spaced 1e-3..0.3), 8 wavelengths
over 400-700 nm, 64 x 64 directions, one chunk per incidence. Each configuration writes a
fresh table (pool start-up and assembly included in the wall time); the tables are checked to
be identical.

Overhead per task: 200 empty tasks on each executor, with a shared 1 MB array argument
(sent once), minus nothing: the wall time per task of submission, dispatch and return.

Run: ``python benchmarks/bench_tables.py [--size 128] [--thetas 4] [--sources 4] [--no-dask]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from scatterkit import synth, tables
from scatterkit.errors import SamplingWarning


def _noop(data, i):
    return i


def _overhead(ex, n=200) -> float:
    handle = ex.share(np.zeros(128 * 1024))
    ex.submit(_noop, handle, -1).result()  # start the workers first
    t0 = time.perf_counter()
    futs = [ex.submit(_noop, handle, i) for i in range(n)]
    for f in futs:
        f.result()
    return (time.perf_counter() - t0) / n


def _sweep(hm, path, args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SamplingWarning)
        t0 = time.perf_counter()
        res = tables.brdf_table(
            hm, path, theta_i_rad=np.radians(np.linspace(0, 60, args.thetas)),
            source_ratio=np.geomspace(1e-3, 0.3, args.sources), wavelengths="400nm:700nm:8",
            resolution=64, **kw)
    return time.perf_counter() - t0, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--thetas", type=int, default=4)
    ap.add_argument("--sources", type=int, default=4)
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()
    import xarray as xr

    hm = synth.gaussian_random_surface(args.size, 0.2e-6, 20e-9, 1.5e-6, seed=1)
    tmp = Path(tempfile.mkdtemp(prefix="bench_tables_"))
    print(f"sweep: {args.size}^2 map, {args.thetas} incidences x {args.sources} sources x 8 "
          f"wavelengths x 64^2 directions, {args.thetas} chunks")
    walls = {}
    for label, kw in [("in-process", {"workers": 0}), ("local x1", {"workers": 1}),
                      ("local x2", {"workers": 2})]:
        wall, res = _sweep(hm, tmp / f"{label}.nc", args, **kw)
        walls[label] = wall
        print(f"  {label:11s} wall {wall:6.2f} s, task compute {np.mean(res.task_seconds):.2f} s "
              f"mean on {len(res.workers)} worker(s)")
    print(f"  speed-up 1 -> 2 local workers: {walls['local x1'] / walls['local x2']:.2f}x")
    ref = xr.load_dataset(tmp / "in-process.nc", engine="h5netcdf").brdf.values
    for label in ("local x1", "local x2"):
        other = xr.load_dataset(tmp / f"{label}.nc", engine="h5netcdf").brdf.values
        assert np.array_equal(np.nan_to_num(ref), np.nan_to_num(other)), label
    print("overhead per empty task:")
    for label, kw in [("in-process", {"workers": 0}), ("local x2", {"workers": 2})]:
        with tables.make_executor(**kw) as ex:
            print(f"  {label:11s} {_overhead(ex) * 1e3:7.3f} ms")
    if args.no_dask:
        return
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster):
        ex = tables.make_executor(cluster.scheduler_address)
        print(f"  {'dask x2':11s} {_overhead(ex) * 1e3:7.3f} ms")
        wall, res = _sweep(hm, tmp / "dask.nc", args, executor=ex)
        ex.shutdown()
    other = xr.load_dataset(tmp / "dask.nc", engine="h5netcdf").brdf.values
    assert np.array_equal(np.nan_to_num(ref), np.nan_to_num(other)), "dask"
    print(f"sweep on dask (2 worker processes): wall {wall:.2f} s "
          f"({walls['local x2'] / wall:.2f}x the local x2 speed), identical table")


if __name__ == "__main__":
    main()
