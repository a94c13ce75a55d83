"""Cost of the BRDF tables of the example scenes (examples/render): time per node, memory.

For the configuration of ``examples/render/make_assets.py`` (``--config full``, the default, or
``quick``) and each surface (brushed aluminium, scratched copper), at one incidence
(``--theta``, default 45 deg): the source-independent frequency response of the incidence
(computed once per incidence and shared by all its source sizes), then the lobe of every
source size rho/s of the grid, timed one by one -- a table node is one (theta_i, rho/s) pair --
with the smoothing-grid refinement :func:`scatterkit.lobe.evaluate` chooses (``refine = 2``,
four times the FFT work, where the source kernel spans fewer than 6 bins of the padded grid:
the small, coherent sources). The timings run in this process on ``--threads`` threads (default
1: what one of the table's worker processes does; ``brdf_table`` runs ``min(2, cores)`` of them
on the incidences in parallel). Then the memory: the ``brdf`` variable of one table
(4 n_theta n_ratio n_lambda resolution^2 bytes, float32) and what the renderer holds for it
(:class:`scatterkit.render.diffractive.DiffractiveStack`: 4 n_lambda + 24 bytes per cell), and
the time one table takes, extrapolated from the node times (n_theta incidences over the workers).

Measured on the 2-core development machine (Linux, Python 3.11, scipy.fft), 1 thread,
theta_i 45 deg, 8 wavelengths, while other jobs shared the cores (load about 3: expect up to 2x
faster on an idle machine):

* full (768^2 map, 128^2 directions, 6 x 6 nodes): set-up 0.2-0.6 s; per node at
  rho/s = 3e-4, 1.1e-3, 4.0e-3, 0.015, 0.054, 0.2: Al 13.7, 14.3, 14.1, 1.9, 1.8, 2.3 s;
  Cu 18.5, 11.9, 13.3, 1.9, 2.0, 2.9 s. ``brdf`` 18.9 MB per table, 33 MB in the renderer.
* quick (256^2 map, 64^2 directions, 4 x 4 nodes): per node at rho/s = 3e-4, 2.6e-3, 0.023,
  0.2: Al 0.91, 0.76, 0.72, 0.16 s; Cu 0.79, 0.70, 0.66, 0.16 s. ``brdf`` 2.1 MB per table,
  3.7 MB in the renderer.

The small sources cost 6-9 times more per node: their kernel spans fewer than 6 bins of the
padded FFT grid, so the lobe is evaluated on a twice finer grid (``refine = 2``). Per table
(full): about 50 s per incidence on one worker, 2.5 min for the 6 incidences on 2 workers;
``make_assets.py`` took 190-300 s wall per table (17 min for the four) on the shared machine.

Run: ``python benchmarks/bench_render_tables.py [--config full|quick] [--theta 45]
[--surface brushed|scratched|both] [--threads 1]``
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "examples" / "render"))

import make_assets  # noqa: E402  (the example's configuration and surfaces)

from scatterkit import _fft  # noqa: E402
from scatterkit.errors import SamplingWarning  # noqa: E402
from scatterkit.lobe import direction_grid, evaluate  # noqa: E402
from scatterkit.lobe.engine import _auto_refine  # noqa: E402
from scatterkit.materials import Material  # noqa: E402
from scatterkit.response import FrequencyResponse  # noqa: E402
from scatterkit.spectra import SpectralSampling  # noqa: E402


def _threads(n: int) -> None:
    _fft.WORKERS = n
    try:
        import numba

        numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))
    except Exception:  # pragma: no cover - numba is a dependency, but be lenient
        pass


def bench_surface(label: str, hm, material: str, cfg: dict, theta_deg: float) -> dict:
    sampling = SpectralSampling.from_string(make_assets.WAVELENGTHS)
    wl = np.asarray(sampling.wavelengths_m, dtype=float)
    eps = np.asarray(Material.resolve(material).index(wl), dtype=complex) ** 2
    res = cfg["resolution"]
    u, v = direction_grid(res)
    uu, vv = np.meshgrid(u, v)
    ex, ey = uu.ravel(), vv.ravel()
    t0 = time.perf_counter()
    resp = FrequencyResponse.compute(hm, theta_i_rad=math.radians(theta_deg), phi_i_rad=0.0,
                                     wavelength_range_m=(float(wl.min()), float(wl.max())),
                                     window="hann", rtol=0.01, precompute=False)
    t_resp = time.perf_counter() - t0
    # one untimed call compiles the numba kernels
    evaluate(resp, source_ratio=0.2, wavelengths_m=wl[:1], directions=(ex[:4], ey[:4]),
             eps=eps[:1])
    print(f"{label}: {hm.shape[0]}^2 map at {hm.pitch_x_m * 1e6:g} um, FFT grid "
          f"{resp.fft_shape[0]}x{resp.fft_shape[1]}, {resp.n_levels} gamma levels, "
          f"{wl.size} wavelengths, {res}^2 directions, theta_i {theta_deg:g} deg")
    print(f"  frequency response set-up (once per incidence): {t_resp:6.2f} s")
    nodes = []
    for ratio in cfg["ratios"]:
        refine = _auto_refine(resp, float(ratio), float(wl.max()), "ball")
        t0 = time.perf_counter()
        evaluate(resp, source_ratio=float(ratio), wavelengths_m=wl, directions=(ex, ey),
                 eps=eps)
        dt = time.perf_counter() - t0
        nodes.append(dt)
        print(f"  node rho/s = {ratio:8.3g}  refine {refine}: {dt:6.2f} s")
    per_theta = t_resp + sum(nodes)
    n_th, n_r = len(cfg["theta_deg"]), len(cfg["ratios"])
    n_l = wl.size
    table_b = 4 * n_th * n_r * n_l * res * res
    stack_b = n_th * n_r * res * res * (4 * n_l + 24)
    print(f"  per incidence (response + {n_r} nodes): {per_theta:6.1f} s; mean per node "
          f"{per_theta / n_r:5.2f} s")
    for workers in (1, 2):
        est = per_theta * math.ceil(n_th / workers)
        print(f"  one table ({n_th} incidences) on {workers} worker(s): about {est / 60:5.1f} min")
    print(f"  memory per table: brdf {table_b / 1e6:6.1f} MB (float32); in the renderer "
          f"{stack_b / 1e6:6.1f} MB per azimuth table")
    return {"response_s": t_resp, "node_s": nodes, "per_theta_s": per_theta,
            "table_bytes": table_b, "stack_bytes": stack_b}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", choices=tuple(make_assets.CONFIGS), default="full")
    ap.add_argument("--theta", type=float, default=45.0, help="incidence, degrees")
    ap.add_argument("--surface", choices=("brushed", "scratched", "both"), default="both")
    ap.add_argument("--threads", type=int, default=1,
                    help="FFT/numba threads (default 1, as one table worker)")
    args = ap.parse_args()
    _threads(args.threads)
    cfg = make_assets.CONFIGS[args.config]
    warnings.simplefilter("ignore", SamplingWarning)
    print(f"config {args.config}: {len(cfg['theta_deg'])} incidences x {len(cfg['ratios'])} "
          f"source sizes x {make_assets.WAVELENGTHS}; threads {args.threads}")
    results = {}
    if args.surface in ("brushed", "both"):
        hm = make_assets.brushed_aluminium(cfg["shape"], cfg["pitch_m"])
        results["brushed"] = bench_surface("brushed Al", hm, "aluminium", cfg, args.theta)
    if args.surface in ("scratched", "both"):
        hm = make_assets.scratched_copper(cfg["shape"], cfg["pitch_m"])
        results["scratched"] = bench_surface("scratched Cu", hm, "copper", cfg, args.theta)
    n_tables = len(cfg["phis_deg"]) * ("brushed" in results) + ("scratched" in results)
    total = sum(r["per_theta_s"] * len(cfg["theta_deg"]) * (len(cfg["phis_deg"])
                                                              if k == "brushed" else 1)
                for k, r in results.items())
    print(f"all {n_tables} tables of make_assets.py --config {args.config}: about "
          f"{total / 60:.1f} worker-min ({total / 120:.1f} min on 2 workers)")


if __name__ == "__main__":
    main()
