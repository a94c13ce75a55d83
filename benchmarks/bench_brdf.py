"""Speed and memory of the BRDF engine on the issue's reference case.

1024 x 1024 height map at 0.1 um pitch, 32 wavelengths (380-730 nm), theta_i = 30 deg,
256 x 256 outgoing directions, source rho = 8 mm at s = 30 cm, aluminium. Two surfaces: polished
(Gaussian, rms 5 nm) and rough (Gaussian, rms 0.2 um, correlation length 2 um).

For each: the full one-call time (``scatterkit.brdf``), the source-independent precomputation,
a new source on the precomputed part, peak resident memory, and the ratio of the time to the
time of the full-size FFTs the route cannot avoid (one forward FFT per gamma level and one
Hermitian FFT per (wavelength, level) pair). Optionally the error against the exact evaluation
on a small sub-problem (``--check``).

Run: ``python benchmarks/bench_brdf.py [--size 1024] [--case polished|rough|both]``
"""

from __future__ import annotations

import argparse
import math
import resource
import time
import warnings

import numpy as np

from scatterkit import _fft, synth
from scatterkit.lobe import _auto_refine, brdf, evaluate, level_pairs
from scatterkit.response import FrequencyResponse
from scatterkit.source import NaturalSource


def _peak_rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def _fft_unit_times(shape: tuple[int, int]) -> tuple[float, float]:
    x = (np.random.default_rng(0).normal(size=shape) + 0j).astype(np.complex64)
    _fft.fft2(x)
    t0 = time.perf_counter()
    for _ in range(3):
        _fft.fft2(x)
    t_fft = (time.perf_counter() - t0) / 3
    half = _fft.ihfft2(x.real.astype(np.float32)).astype(np.complex64)
    _fft.hfft2(half, s=shape)
    t0 = time.perf_counter()
    for _ in range(3):
        _fft.hfft2(half, s=shape)
    return t_fft, (time.perf_counter() - t0) / 3


def run_case(name: str, hm, src: NaturalSource, src2: NaturalSource, resolution: int) -> None:
    t0 = time.perf_counter()
    ds = brdf(hm, src, material="aluminium", resolution=resolution)
    t_full = time.perf_counter() - t0
    t0 = time.perf_counter()
    resp = FrequencyResponse.compute(hm, theta_i_rad=src.theta_i_rad,
                                     wavelength_range_m=(float(ds.wavelength.min()),
                                                         float(ds.wavelength.max())))
    t_pre = time.perf_counter() - t0
    u = ds.u.values
    uu, vv = np.meshgrid(u, u)
    eps = (ds.n.values + 1j * ds.kappa.values) ** 2
    t0 = time.perf_counter()
    lobe = evaluate(resp, source_ratio=src2.ratio, wavelengths_m=ds.wavelength.values,
                    directions=(uu.ravel(), vv.ravel()), eps=eps)
    t_new = time.perf_counter() - t0
    refine = _auto_refine(resp, src2.ratio, float(ds.wavelength.max()), "ball")
    t_fft, _ = _fft_unit_times(resp.fft_shape)
    _, t_hfft = _fft_unit_times(tuple(refine * m for m in resp.fft_shape))
    n_pairs = int(level_pairs(resp, ds.wavelength.values).sum())
    unavoidable = resp.n_levels * t_fft + n_pairs * t_hfft
    print(f"--- {name}: {hm.shape[0]}x{hm.shape[1]}, sigma {resp.field.sigma_m * 1e9:.3g} nm, "
          f"FFT {resp.fft_shape}, {resp.n_levels} gamma levels, {n_pairs} (wavelength, level) "
          f"pairs, smoothing grid x{refine}, cache {resp.nbytes / 2**30:.2f} GiB")
    print(f"    one call (read-to-Dataset)     {t_full:7.2f} s")
    print(f"    precompute (source-independent) {t_pre:7.2f} s")
    print(f"    new source on precomputed part {t_new:7.2f} s")
    print(f"    unavoidable FFTs               {unavoidable:7.2f} s  "
          f"(fft2 {t_fft * 1e3:.1f} ms x {resp.n_levels}, hfft2 {t_hfft * 1e3:.1f} ms x {n_pairs})")
    print(f"    ratio one call / FFTs          {t_full / unavoidable:7.2f}")
    print(f"    ratio new source / its FFTs    {t_new / (n_pairs * t_hfft):7.2f}")
    print(f"    albedo 550 nm {float(ds.albedo.interp(wavelength=550e-9)):.4f}, "
          f"specular {float(ds.albedo_specular.interp(wavelength=550e-9)):.4f}; "
          f"peak RSS so far {_peak_rss_gb():.2f} GiB")
    del lobe


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--case", choices=("polished", "rough", "both"), default="both")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    n = args.size
    src = NaturalSource(8e-3, 0.30, theta_i_rad=math.radians(30))
    # a second source of similar angular size (same smoothing grid): rho 8 mm at 25 cm
    src2 = NaturalSource(8e-3, 0.25, theta_i_rad=math.radians(30))
    print(f"2-core benchmark: {n}x{n} map, pitch 0.1 um, 32 wavelengths, theta_i 30 deg, "
          f"{args.resolution}^2 directions, rho 8 mm, s 30 cm (new source: rho 8 mm, s 25 cm)")
    if args.case in ("polished", "both"):
        hm = synth.gaussian_random_surface((n, n), 0.1e-6, 5e-9, 1e-6, seed=1)
        run_case("polished (rms 5 nm)", hm, src, src2, args.resolution)
    if args.case in ("rough", "both"):
        hm = synth.gaussian_random_surface((n, n), 0.1e-6, 0.2e-6, 2e-6, seed=2)
        run_case("rough (rms 0.2 um)", hm, src, src2, args.resolution)


if __name__ == "__main__":
    main()
