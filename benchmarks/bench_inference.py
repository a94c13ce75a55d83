"""Benchmarks of scatterkit.inference: cost of one likelihood, and coverage of the posterior.

Run: ``python benchmarks/bench_inference.py [--coverage N]``. Prints

1. the precomputation time and the cost of one vectorised log-posterior call (32 walkers) for
   a few hundred measured directions, one and eight wavelengths (per walker = per likelihood);
2. the coverage of the 68 % and 95 % credible intervals of rho/s over N simulated noise draws
   for several true sources (a calibrated Gaussian-noise model should cover at the stated
   rates, within binomial scatter sqrt(p(1-p)/N)).
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np

from scatterkit import synth
from scatterkit.inference import (
    ForwardModel,
    Measurement,
    Prior,
    _LogPosterior,
    fit,
    simulate_measurement,
)

THETA = math.radians(20)


def _grid(n: int, half: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    u0 = -math.sin(THETA)
    uu, vv = np.meshgrid(u0 + np.linspace(-half, half, n), np.linspace(-half, half, n))
    return uu.ravel(), vv.ravel()


def bench_likelihood(surface) -> None:
    u, v = _grid(17)  # 289 directions
    for wl in ([0.5e-6], list(np.linspace(450e-9, 650e-9, 8))):
        m = Measurement(THETA, 0.0, u, v, np.ones(u.size), None, wl, np.ones(len(wl)))
        t = time.perf_counter()
        model = ForwardModel.build(surface, m, u_max=0.4)
        pre = time.perf_counter() - t
        truth = model.band([0.02])[0]
        data = simulate_measurement(Measurement(THETA, 0.0, u, v, truth, None, wl,
                                                np.ones(len(wl))), noise=0.02, seed=0)
        logp = _LogPosterior([model], [data], np.zeros(1), Prior.parse("1mm:2cm"),
                             Prior.parse("5cm:1m"), "gaussian", "relative", 0.0, 0.4)
        x = np.tile([math.log(4e-3), math.log(0.2), 0.0], (32, 1))
        x[:, :2] += 1e-3 * np.random.default_rng(0).standard_normal((32, 2))
        logp(x)
        best = np.inf
        for _ in range(5):
            t = time.perf_counter()
            for _ in range(100):
                logp(x)
            best = min(best, (time.perf_counter() - t) / 100)
        tier = model.tier(0.02)
        print(f"{u.size} directions x {len(wl)} wavelengths: precompute {pre:.2f} s, "
              f"{model.n_nodes} radial nodes (tier {tier}: {model._tiers[tier].shape[-1]} "
              f"nodes at rho/s = 0.02); one call of 32 walkers {best * 1e3:.3f} ms = "
              f"{best / 32 * 1e6:.1f} us per likelihood")


def bench_coverage(surface, n_draws: int) -> None:
    u, v = _grid(7, 0.12)
    for ratio in (0.015, 0.03):
        base = Measurement(THETA, 0.0, u, v, np.ones(u.size), None, [0.5e-6], [1.0])
        truth = ForwardModel.build(surface, base, u_max=0.1).band([ratio])[0]
        clean = Measurement(THETA, 0.0, u, v, truth, None, [0.5e-6], [1.0])
        hits68 = hits95 = conv = 0
        widths = []
        for seed in range(n_draws):
            data = simulate_measurement(clean, noise=0.02, seed=100 + seed)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = fit(data, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", seed=seed,
                          max_steps=6000)
            q = res.summary()["angular_radius"]
            hits68 += q["q16"] < ratio < q["q84"]
            hits95 += q["q2.5"] < ratio < q["q97.5"]
            conv += res.converged
            widths.append((q["q84"] - q["q16"]) / 2 / q["median"])
        print(f"rho/s = {ratio}: 68 % interval covers {hits68}/{n_draws}, 95 % covers "
              f"{hits95}/{n_draws}; converged {conv}/{n_draws}; median relative 1-sigma "
              f"width {np.median(widths):.4f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--coverage", type=int, default=20, help="noise draws per true source")
    args = ap.parse_args()
    surf = synth.gaussian_random_surface((128, 128), 0.25e-6, 0.03e-6, 3e-6, seed=1)
    bench_likelihood(surf)
    if args.coverage:
        bench_coverage(surf, args.coverage)
