"""Cost of the polarimetric output (``scatterkit.brdf(..., polarimetric=True)``, issue 15).

For a few lobe sizes: the CPU time (process_time, median of 3 after a warm-up) of the scalar
lobe and of the Mueller matrices added to it (:func:`scatterkit.mueller.add_polarimetric` on
the finished lobe, which is what ``polarimetric=True`` runs after the scalar route), the peak
numpy allocation of that step (tracemalloc) against
:func:`scatterkit.workload.polarimetric_bytes`, and the file size with and without ``mueller``.

Run: ``python benchmarks/bench_mueller.py``
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
import tracemalloc
import warnings
from importlib.metadata import version
from pathlib import Path

import numpy as np

import scatterkit
from scatterkit.heightmap import HeightMap
from scatterkit.mueller import add_polarimetric
from scatterkit.source import NaturalSource
from scatterkit.workload import polarimetric_bytes

CASES = [(128, 64, "400nm:700nm:8"), (128, 128, "400nm:700nm:8"), (128, 256, "380nm:730nm:32")]


def machine() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    libs = ", ".join(f"{n} {version(n)}" for n in ("numpy", "xarray"))
    return (f"{os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
            f"Python {sys.version.split()[0]}; {libs}")


def cpu(fn, *args, **kw) -> tuple[float, object]:
    t = time.process_time()
    out = fn(*args, **kw)
    return time.process_time() - t, out


def main() -> None:
    print(machine())
    rng = np.random.default_rng(0)
    src = NaturalSource(8e-3, 0.3, theta_i_rad=0.5)
    print(f"{'map':>4} {'res':>4} {'n_wl':>4} | {'lobe cpu s':>10} {'mueller cpu s':>13} | "
          f"{'est MB':>7} {'peak MB':>7} | {'file MB':>7} {'+mueller MB':>11}")
    for n, res, wl in CASES:
        hm = HeightMap(rng.normal(scale=5e-9, size=(n, n)), 0.1e-6, 0.1e-6)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            lobe_t, mu_t = [], []
            ds = scatterkit.brdf(hm, src, wavelengths=wl, resolution=res)  # warm-up
            add_polarimetric(ds)
            for _ in range(3):
                t, ds = cpu(scatterkit.brdf, hm, src, wavelengths=wl, resolution=res)
                lobe_t.append(t)
                t, pol = cpu(add_polarimetric, ds)
                mu_t.append(t)
            tracemalloc.start()
            pol = add_polarimetric(ds)
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        n_wl = ds.sizes["wavelength"]
        est, _ = polarimetric_bytes(res * res, n_wl, mueller=True)
        with tempfile.TemporaryDirectory() as tmp:
            a, b = Path(tmp) / "a.nc", Path(tmp) / "b.nc"
            ds.to_netcdf(a, engine="h5netcdf")
            pol.to_netcdf(b, engine="h5netcdf")
            sa, sb = a.stat().st_size / 1e6, b.stat().st_size / 1e6
        print(f"{n:>4} {res:>4} {n_wl:>4} | {statistics.median(lobe_t):>10.3f} "
              f"{statistics.median(mu_t):>13.3f} | {est / 1e6:>7.1f} {peak / 1e6:>7.1f} | "
              f"{sa:>7.1f} {sb:>11.1f}")


if __name__ == "__main__":
    main()
