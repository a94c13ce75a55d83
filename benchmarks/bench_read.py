"""Read time of large height maps: 4096 x 4096 float32 X3P and TIFF (and NPZ, SDF for scale).

Run: ``python benchmarks/bench_read.py [--size 4096] [--repeat 3]``. Prints the best of
``repeat`` reads for each format, the throughput, and the peak of the traced Python allocations.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from scatterkit.data_formats import read, write
from scatterkit.heightmap import HeightMap


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=4096)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    n = args.size
    rng = np.random.default_rng(0)
    h = rng.normal(scale=1e-7, size=(n, n)).astype(np.float32).astype(np.float64)
    hm = HeightMap(h, 0.1e-6, 0.1e-6)
    print(f"{n} x {n} float32 heights ({n * n * 4 / 2**20:.0f} MiB as float32)")
    with tempfile.TemporaryDirectory() as tmp:
        cases = [
            ("x3p", Path(tmp) / "big.x3p", {"dtype": "float32"}),
            ("tiff", Path(tmp) / "big.tif", {"dtype": "float32"}),
            ("sdf", Path(tmp) / "big.sdf", {"dtype": "float32"}),
            ("npz", Path(tmp) / "big.npz", {}),
        ]
        for name, path, opts in cases:
            try:
                t0 = time.perf_counter()
                write(hm, path, **opts)
                t_write = time.perf_counter() - t0
            except TypeError:
                t0 = time.perf_counter()
                write(hm, path)
                t_write = time.perf_counter() - t0
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                back = read(path)
                times.append(time.perf_counter() - t0)
            tracemalloc.start()
            read(path)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            assert back.shape == (n, n)
            size_mb = path.stat().st_size / 2**20
            best = min(times)
            print(f"{name:5s} file {size_mb:7.1f} MiB  write {t_write:6.2f} s  read {best:6.3f} s "
                  f"({n * n / best / 1e6:6.1f} Mpoints/s)  peak alloc {peak / 2**20:7.1f} MiB")


if __name__ == "__main__":
    main()
