"""Benchmarks of scatterkit.inference: cost of one likelihood, and coverage of the posterior.

Run: ``python benchmarks/bench_inference.py [--coverage N] [--ratios 0.015,0.03]``. Prints

1. the precomputation time and the cost of one vectorised log-posterior call (32 walkers) for
   a few hundred measured directions, one and eight wavelengths (per walker = per likelihood);
2. the coverage of the 68 % and 95 % credible intervals of rho/s over N simulated noise draws
   for several true sources (a calibrated Gaussian-noise model should cover at the stated
   rates, within binomial scatter sqrt(p(1-p)/N)), and the mean and sd of the z-scores of the
   posterior means (should be 0 +- 1/sqrt(N) and 1 +- 1/sqrt(2(N-1))).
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


def _binomial(k: int, n: int, p: float) -> str:
    """``k/n = f +- sqrt(p(1-p)/n)`` and how many binomial sigmas f lies from p."""
    err = math.sqrt(p * (1 - p) / n)
    return f"{k}/{n} = {k / n:.3f} (expected {p:.3f} +- {err:.3f}, {(k / n - p) / err:+.1f} sigma)"


def bench_coverage(surface, n_draws: int, ratios=(0.015, 0.03)) -> None:
    """Coverage of the rho/s intervals over simulated noise draws.

    The noise-free data come from an independent, converged forward model (nodes four times
    finer than the fit's finest, finest tier: a sixteenth of its binning error), not from the
    model the fit uses (radial tiers chosen from the noise), so that the
    discretisation error of the fit's model is part of what the coverage measures. Besides the
    interval counts it reports z = (posterior mean - truth) / posterior sd of ln(rho/s), which
    should be N(0, 1): its mean and sd are sharper tests than the counts. The same statistics
    of the ideal estimator (least squares with the model linearised at the truth) on the same
    draws tell the luck of the draws from a fault of the fit: z(fit) - z(ideal) should be 0
    up to the Monte Carlo error of the posterior mean (~1/sqrt(ESS)) and the model error.
    """
    u, v = _grid(7, 0.12)
    for ratio in ratios:
        base = Measurement(THETA, 0.0, u, v, np.ones(u.size), None, [0.5e-6], [1.0])
        # the priors below give fit u_max = 2cm / 5cm = 0.4; a quarter of its node spacing
        reference = ForwardModel.build(surface, base, u_max=0.4, bin_fraction=0.005,
                                       max_nodes=16384)
        truth = reference.band([ratio], tier=0)[0]
        clean = Measurement(THETA, 0.0, u, v, truth, None, [0.5e-6], [1.0])
        # the ideal estimator on the same draws: least squares of the model linearised at the
        # truth (free ln scale), whose z is exactly N(0, 1); pairing removes the draws' luck
        h = 1e-4
        grad = (np.log(reference.band([ratio * (1 + h)], tier=0)[0])
                - np.log(reference.band([ratio * (1 - h)], tier=0)[0])) / (2 * h)
        design = np.stack([grad, np.ones_like(grad)], axis=1)
        inv = np.linalg.inv(design.T @ design)
        row, sd_lin = (inv @ design.T)[0], 0.02 * math.sqrt(inv[0, 0])
        hits68 = hits95 = conv = 0
        widths, zs, errs, z_ideal = [], [], [], []
        t0 = time.perf_counter()
        for seed in range(n_draws):
            data = simulate_measurement(clean, noise=0.02, seed=100 + seed)
            z_ideal.append(row @ ((data.value - truth) / truth) / sd_lin)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = fit(data, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", seed=seed,
                          max_steps=6000)
            q = res.summary()["angular_radius"]
            hits68 += q["q16"] < ratio < q["q84"]
            hits95 += q["q2.5"] < ratio < q["q97.5"]
            conv += res.converged
            widths.append((q["q84"] - q["q16"]) / 2 / q["median"])
            ln_u = np.log(res.samples["angular_radius"].ravel())
            zs.append((ln_u.mean() - math.log(ratio)) / ln_u.std())
            errs.append(res.attrs["model_error_sd"][0])
        zs, z_ideal = np.asarray(zs), np.asarray(z_ideal)
        ideal68, ideal95 = int(np.sum(np.abs(z_ideal) < 1)), int(np.sum(np.abs(z_ideal) < 1.96))
        print(f"rho/s = {ratio} ({n_draws} draws, {time.perf_counter() - t0:.0f} s): "
              f"68 % interval covers {_binomial(hits68, n_draws, 0.6827)}; 95 % covers "
              f"{_binomial(hits95, n_draws, 0.9545)}; converged {conv}/{n_draws}; z = "
              f"(mean - truth)/sd of ln(rho/s): mean {zs.mean():+.2f} +- "
              f"{1 / math.sqrt(n_draws):.2f}, sd {zs.std(ddof=1):.2f} +- "
              f"{1 / math.sqrt(2 * (n_draws - 1)):.2f}; median relative 1-sigma width "
              f"{np.median(widths):.4f}; model error {np.median(errs):.3f} noise sd\n"
              f"    ideal estimator on the same draws: 68 % {ideal68}/{n_draws}, 95 % "
              f"{ideal95}/{n_draws}, z sd {z_ideal.std(ddof=1):.2f}; fit - ideal: z differs by "
              f"{np.mean(zs - z_ideal):+.3f} on average, rms {np.std(zs - z_ideal):.3f}",
              flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--coverage", type=int, default=40, help="noise draws per true source")
    ap.add_argument("--ratios", default="0.015,0.03", help="true rho/s, comma-separated")
    ap.add_argument("--no-likelihood", action="store_true", help="skip the timing benchmark")
    args = ap.parse_args()
    surf = synth.gaussian_random_surface((128, 128), 0.25e-6, 0.03e-6, 3e-6, seed=1)
    if not args.no_likelihood:
        bench_likelihood(surf)
    if args.coverage:
        bench_coverage(surf, args.coverage, [float(r) for r in args.ratios.split(",")])
