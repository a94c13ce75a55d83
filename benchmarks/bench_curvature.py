"""Wavefront curvature in the 2-D engine (issue 15): its effect on the lobe and its cost.

Part 1 (effect, exact route): a 64 x 64 smooth Gaussian patch (1 um pitch, rms 15 nm,
l 3 um), theta_i 20 deg, 600 nm; the lobe with the curvature against the lobe without it on
cuts through the specular direction, relative difference at the directions holding more than
1e-3 of the peak (max and 95th percentile), for edge phases 0.05-2 rad and sources whose
angular radius ranges from a sixth to thirty times the incidence spread a/s. This is the
measurement behind ``AUTO_PHASE_RAD`` of :mod:`scatterkit.curvature`.

Part 2 (cost, default route): :func:`scatterkit.lobe.evaluate` with ``curvature="on"`` against
``"off"`` on a 256 x 256 map at 0.25 um, 8 wavelengths 400-700 nm, 64 x 64 directions, fresh
response per call; median of ``--repeats`` calls, CPU and wall time, after a warm-up.

Run: ``python benchmarks/bench_curvature.py [--repeats 3] [--part effect|cost|both]``
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
import warnings

import numpy as np


def _machine() -> str:
    import numba
    import scipy

    import scatterkit

    load = os.getloadavg()
    return (f"CPUs {os.cpu_count()}, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
            f"python {sys.version.split()[0]}, numpy {np.__version__}, scipy {scipy.__version__}, "
            f"numba {numba.__version__}, scatterkit {scatterkit.__version__}")


def _surface(n, pitch, sigma, ell, seed=3):
    from scatterkit.heightmap import HeightMap

    rng = np.random.default_rng(seed)
    f = np.fft.fftfreq(n, pitch)
    g = np.exp(-(np.pi * ell) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2) / 2)
    h = np.fft.ifft2(np.fft.fft2(rng.normal(size=(n, n))) * g).real
    return HeightMap(h * sigma / h.std(), pitch, pitch)


def effect() -> None:
    from scatterkit.lobe import evaluate
    from scatterkit.response import FrequencyResponse

    wl, ti = 0.6e-6, math.radians(20)
    eps = complex(0.958, 6.69) ** 2
    resp = FrequencyResponse.compute(_surface(64, 1e-6, 15e-9, 3e-6), theta_i_rad=ti,
                                     wavelength_range_m=(wl, wl))
    t = np.linspace(-0.08, 0.08, 33)
    ex = np.concatenate([-math.sin(ti) + t, np.full(t.size, -math.sin(ti))])
    ey = np.concatenate([np.zeros(t.size), t])
    a = 32e-6
    print("| edge phase (rad) | a/rho | max rel. change | 95th pct |")
    print("|---|---|---|---|")
    for phase in (0.05, 0.1, 0.3, 1.0, 2.0):
        s = math.pi * a * a / (wl * phase)
        for blur in (0.03, 0.1, 0.3, 1.0, 6.0):
            ratio = (a / s) / blur
            if ratio >= 0.5:
                continue
            kw = dict(source_ratio=ratio, wavelengths_m=[wl], directions=(ex, ey), eps=eps,
                      method="exact", source_distance_m=s)
            on = evaluate(resp, curvature="on", **kw).brdf[0]
            off = evaluate(resp, curvature="off", **kw).brdf[0]
            sel = on > 1e-3 * on.max()
            d = np.abs(off / on - 1)[sel]
            print(f"| {phase:g} | {blur:g} | {d.max():.3g} | {np.percentile(d, 95):.3g} |")


def cost(repeats: int) -> None:
    from scatterkit.lobe import direction_grid, evaluate
    from scatterkit.response import FrequencyResponse

    wls = np.linspace(400e-9, 700e-9, 8)
    eps = complex(0.958, 6.69) ** 2
    hm = _surface(256, 0.25e-6, 5e-9, 2e-6)
    u, v = direction_grid(64)
    uu, vv = np.meshgrid(u, v)

    def run(mode, size=hm):
        resp = FrequencyResponse.compute(size, theta_i_rad=math.radians(30),
                                         wavelength_range_m=(wls[0], wls[-1]), precompute=False)
        return evaluate(resp, source_ratio=0.001, wavelengths_m=wls, directions=(uu.ravel(),
                        vv.ravel()), eps=eps, curvature=mode, source_distance_m=0.01)

    run("on", _surface(32, 0.25e-6, 5e-9, 2e-6))  # warm-up: numba, FFT plans
    rows = {}
    for mode in ("off", "on"):
        walls, cpus = [], []
        for _ in range(repeats):
            c0, t0 = time.process_time(), time.perf_counter()
            lobe = run(mode)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        rows[mode] = (statistics.median(walls), statistics.median(cpus),
                      lobe.diagnostics["curvature_applied"])
    for mode, (wall, cpu, applied) in rows.items():
        print(f"curvature={mode}: applied {applied}, wall {wall:.2f} s, CPU {cpu:.2f} s "
              f"(median of {repeats})")
    print(f"ratio on/off: wall {rows['on'][0] / rows['off'][0]:.2f}, "
          f"CPU {rows['on'][1] / rows['off'][1]:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--part", choices=("effect", "cost", "both"), default="both")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    print(_machine())
    if args.part in ("effect", "both"):
        effect()
    if args.part in ("cost", "both"):
        cost(args.repeats)


if __name__ == "__main__":
    main()
