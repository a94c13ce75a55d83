"""Error of the fast BRDF route against the exact evaluation on the benchmark surfaces.

The exact method computes, for every (wavelength, direction), the autocorrelation at the exact
gamma and the direct Fourier sum at the exact G0; it costs two full-size FFTs per point, so it
is run on a random subset of directions of the 1024 x 1024 benchmark case (rho = 8 mm,
s = 30 cm, theta_i = 30 deg) and on a near-coherent source. Prints the relative L1 error over
the subset, and its maximum relative to the lobe peak.

Run: ``python benchmarks/bench_brdf_accuracy.py [--size 1024] [--points 40]``
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np

from scatterkit import synth
from scatterkit.lobe import _auto_refine, evaluate
from scatterkit.materials import Material
from scatterkit.response import FrequencyResponse


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--points", type=int, default=40)
    parser.add_argument("--case", choices=("polished", "rough", "both"), default="both")
    parser.add_argument("--refine", type=int, default=None, help="override the automatic choice")
    parser.add_argument("--ratios", default="0.026667,0.0002",
                        help="comma-separated rho/s values (default 8 mm / 30 cm and 2e-4)")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    n = args.size
    wl = np.array([385e-9, 550e-9, 725e-9])
    eps = Material.resolve("aluminium").permittivity(wl)
    rng = np.random.default_rng(0)
    cases = [c for c in (("polished", 5e-9, 1e-6), ("rough", 0.2e-6, 2e-6))
             if args.case in (c[0], "both")]
    for name, rms, corr in cases:
        hm = synth.gaussian_random_surface((n, n), 0.1e-6, rms, corr, seed=1)
        for ratio in (float(v) for v in args.ratios.split(",")):
            resp = FrequencyResponse.compute(hm, theta_i_rad=math.radians(30),
                                             wavelength_range_m=(wl.min(), wl.max()))
            refine = args.refine or _auto_refine(resp, ratio, wl.max(), "ball")
            # (a) a grid over the specular lobe and its tails (what dominates the lobe's L1);
            # (b) random directions over the hemisphere (the diffuse part, relative to itself)
            g = np.linspace(-0.05, 0.05, 11)
            gu, gv = np.meshgrid(-math.sin(math.radians(30)) + g, g)
            k = args.points
            r = np.sqrt(rng.uniform(0, 1, k)) * 0.95
            t = rng.uniform(0, 2 * np.pi, k)
            for label, ex, ey in (("lobe grid", gu.ravel(), gv.ravel()),
                                  ("hemisphere", r * np.cos(t), r * np.sin(t))):
                for refine_used in sorted({refine, 2}):
                    t0 = time.perf_counter()
                    fast = evaluate(resp, source_ratio=ratio, wavelengths_m=wl,
                                    directions=(ex, ey), eps=eps, refine=refine_used).brdf
                    t_fast = time.perf_counter() - t0
                    if refine_used == min({refine, 2}):
                        t0 = time.perf_counter()
                        exact = evaluate(resp, source_ratio=ratio, wavelengths_m=wl,
                                         directions=(ex, ey), eps=eps, method="exact").brdf
                        t_exact = time.perf_counter() - t0
                    ok = np.isfinite(exact)
                    per_wl = [np.sum(np.abs(fast[i][ok[i]] - exact[i][ok[i]]))
                              / np.sum(exact[i][ok[i]]) for i in range(wl.size)]
                    print(f"{name:8s} rho/s {ratio:.2e} {label:10s} refine {refine_used}"
                          f"{' (auto)' if refine_used == refine else '       '} "
                          f"levels {resp.n_levels:3d}: L1 per wavelength "
                          + " ".join(f"{100 * e:.3f}%" for e in per_wl)
                          + f"  ({ok.sum()} points; fast {t_fast:.1f} s, exact {t_exact:.1f} s)")


if __name__ == "__main__":
    main()
