"""Speed and memory of the BRDF engine on the issue's reference case.

1024 x 1024 height map at 0.1 um pitch, 32 wavelengths (380-730 nm), theta_i = 30 deg,
256 x 256 outgoing directions, source rho = 8 mm at s = 30 cm, aluminium. Two surfaces: polished
(Gaussian, rms 5 nm) and rough (Gaussian, rms 0.2 um, correlation length 2 um).

For each case, in a fresh process (so that the peak resident memory is the case's own):

- one call of :func:`scatterkit.brdf` (height map to Dataset), median of ``--repeats`` runs;
- the source-independent precomputation (:meth:`FrequencyResponse.compute`);
- a new source (rho 8 mm at 25 cm) on the precomputed response (:func:`scatterkit.lobe.evaluate`),
  median of ``--repeats`` runs;
- the floor of the full-size FFTs the route cannot avoid, timed in the same process (one
  forward FFT per gamma level, one Hermitian FFT per (wavelength, level) pair, one smoothing
  FFT per wavelength for the coherent part), and the ratios call / floor;
- where a new source's time goes: one more (instrumented) new-source call after the timed
  ones, with CPU time accumulated in the Hermitian smoothing transforms, the direct lag sums
  of the residual and the coherent part, and the rest (bookkeeping, interpolation, albedo);
- wall and CPU time, peak RSS, CPU count, load average and library versions, at the start
  and the end of each case.

A warm-up call on a small map (numba compilation, FFT plans, imports) runs outside the timers.

Run: ``python benchmarks/bench_brdf.py [--size 1024] [--case polished|rough|both]
[--repeats 3] [--wavelengths 32] [--resolution 256]``
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import subprocess
import sys
import time
import warnings

import numpy as np


def _peak_rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def _machine() -> str:
    import numba
    import scipy

    import scatterkit

    load = os.getloadavg()
    return (f"CPUs {os.cpu_count()}, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
            f"python {sys.version.split()[0]}, numpy {np.__version__}, scipy {scipy.__version__}, "
            f"numba {numba.__version__}, scatterkit {scatterkit.__version__}")


class _StageClock:
    """CPU seconds spent inside some functions of the engine (instrumentation of one run)."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._undo: list = []

    def wrap(self, module, name: str, label: str) -> None:
        original = getattr(module, name)

        def timed(*args, **kwargs):
            c0 = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                self.cpu[label] = self.cpu.get(label, 0.0) + time.process_time() - c0
                self.calls[label] = self.calls.get(label, 0) + 1

        setattr(module, name, timed)
        self._undo.append((module, name, original))

    def restore(self) -> None:
        for module, name, original in reversed(self._undo):
            setattr(module, name, original)
        self._undo.clear()


def _timed(fn, repeats: int) -> tuple[float, float, list[float], object]:
    """Median wall and CPU seconds over ``repeats`` calls of ``fn`` (and the last result)."""
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        out = None
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), walls, out


def _fft_unit_times(shape: tuple[int, int], dtype: type) -> tuple[float, float]:
    """Seconds of one complex fft2 and one hfft2 of ``shape`` in the given complex dtype."""
    from scatterkit import _fft

    x = (np.random.default_rng(0).normal(size=shape) + 0j).astype(dtype)
    _fft.fft2(x)
    t0 = time.perf_counter()
    for _ in range(3):
        _fft.fft2(x)
    t_fft = (time.perf_counter() - t0) / 3
    half = _fft.ihfft2(x.real.copy())
    _fft.hfft2(half, s=shape)
    t0 = time.perf_counter()
    for _ in range(3):
        _fft.hfft2(half, s=shape)
    return t_fft, (time.perf_counter() - t0) / 3


def run_case(name: str, size: int, resolution: int, repeats: int, n_wavelengths: int = 32
             ) -> None:
    from scatterkit import _fft, lobe, synth
    from scatterkit.lobe import brdf, evaluate, level_pairs
    from scatterkit.lobe.engine import _auto_refine
    from scatterkit.response import FrequencyResponse
    from scatterkit.source import NaturalSource

    warnings.simplefilter("ignore")
    start = _machine()
    # the 32 bins over 380-730 nm are the engine's default sampling
    wavelengths = None if n_wavelengths == 32 else f"380nm:730nm:{n_wavelengths}"
    src = NaturalSource(8e-3, 0.30, theta_i_rad=math.radians(30))
    # a second source of similar angular size (same smoothing grid): rho 8 mm at 25 cm
    src2 = NaturalSource(8e-3, 0.25, theta_i_rad=math.radians(30))
    # warm-up outside the timers: numba compilation, imports, FFT plans of another size
    warm = synth.gaussian_random_surface((64, 64), 0.1e-6, 5e-9, 1e-6, seed=0)
    brdf(warm, src, material="aluminium", wavelengths="400nm:700nm:4", resolution=32)
    if name == "polished":
        hm = synth.gaussian_random_surface((size, size), 0.1e-6, 5e-9, 1e-6, seed=1)
    else:
        hm = synth.gaussian_random_surface((size, size), 0.1e-6, 0.2e-6, 2e-6, seed=2)
    t_full, c_full, walls_full, ds = _timed(
        lambda: brdf(hm, src, material="aluminium", wavelengths=wavelengths,
                     resolution=resolution), repeats)
    wl = ds.wavelength.values
    eps = (ds.n.values + 1j * ds.kappa.values) ** 2
    t_pre, c_pre, _, resp = _timed(
        lambda: FrequencyResponse.compute(hm, theta_i_rad=src.theta_i_rad,
                                          wavelength_range_m=(float(wl.min()),
                                                              float(wl.max()))), 1)
    u = ds.u.values
    uu, vv = np.meshgrid(u, u)
    t_new, c_new, walls_new, _ = _timed(
        lambda: evaluate(resp, source_ratio=src2.ratio, wavelengths_m=wl,
                         directions=(uu.ravel(), vv.ravel()), eps=eps), repeats)
    # where a new source's time goes: one more call, instrumented (not among the timed ones)
    clock = _StageClock()
    clock.wrap(_fft, "hfft2_rows", "smoothing transforms")
    clock.wrap(lobe, "_residual_direct", "direct residual sums")
    clock.wrap(lobe, "_coherent_direct_at", "direct coherent sums")
    clock.wrap(lobe, "_coherent_series", "coherent series")
    c0 = time.process_time()
    evaluate(resp, source_ratio=src2.ratio, wavelengths_m=wl,
             directions=(uu.ravel(), vv.ravel()), eps=eps)
    c_instr = time.process_time() - c0
    clock.restore()
    refine = _auto_refine(resp, src2.ratio, float(wl.max()), "ball")
    dtype = getattr(resp, "spectrum_dtype", np.complex64)
    t_fft, _ = _fft_unit_times(resp.fft_shape, dtype)
    _, t_hfft = _fft_unit_times(tuple(refine * m for m in resp.fft_shape), dtype)
    n_pairs = int(level_pairs(resp, wl).sum())
    n_coh = wl.size if "brdf_rel_error" in ds else 0  # one coherent-part FFT per wavelength
    floor_new = n_pairs * t_hfft + n_coh * t_hfft
    floor_full = resp.n_levels * t_fft + floor_new
    rel = ds.get("brdf_rel_error")
    print(f"--- {name}: {hm.shape[0]}x{hm.shape[1]}, sigma {resp.field.sigma_m * 1e9:.3g} nm, "
          f"FFT {resp.fft_shape} {np.dtype(dtype).name}, {resp.n_levels} gamma levels, "
          f"{n_pairs} (wavelength, level) pairs, smoothing grid x{refine}")
    print(f"    one call (map to Dataset)      {t_full:7.2f} s wall (median of "
          f"{', '.join(f'{w:.2f}' for w in walls_full)}), {c_full:7.2f} s CPU")
    print(f"    precompute (source-independent) {t_pre:7.2f} s wall, {c_pre:7.2f} s CPU")
    print(f"    new source on precomputed part {t_new:7.2f} s wall (median of "
          f"{', '.join(f'{w:.2f}' for w in walls_new)}), {c_new:7.2f} s CPU")
    print(f"    unavoidable FFTs, one call     {floor_full:7.2f} s  (fft2 {t_fft * 1e3:.1f} ms x "
          f"{resp.n_levels}, hfft2 {t_hfft * 1e3:.1f} ms x {n_pairs + n_coh})")
    print(f"    ratio one call / its FFTs      {t_full / floor_full:7.2f}")
    parts = ", ".join(f"{k} {v:.2f} s ({clock.calls[k]} calls)" for k, v in clock.cpu.items())
    rest = c_instr - sum(clock.cpu.values())
    print(f"    new source, CPU by stage       {c_instr:7.2f} s: {parts}, rest {rest:.2f} s")
    print(f"    ratio new source / its FFTs    {t_new / floor_new:7.2f}")
    print(f"    albedo 550 nm {float(ds.albedo.interp(wavelength=550e-9)):.4f}, "
          f"specular {float(ds.albedo_specular.interp(wavelength=550e-9)):.4f}"
          + (f", median brdf_rel_error {float(np.nanmedian(rel.values)):.2g}"
             if rel is not None else ""))
    print(f"    peak RSS {_peak_rss_gb():.2f} GiB, response cache {resp.nbytes / 2**20:.0f} MiB "
          f"({resp.level_nbytes / 2**20:.0f} MiB of level autocorrelations)")
    print(f"    start: {start}")
    print(f"    end:   {_machine()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--wavelengths", type=int, default=32,
                        help="bins over 380-730 nm (32: the engine's default sampling)")
    parser.add_argument("--case", choices=("polished", "rough", "both"), default="both")
    parser.add_argument("--inline", action="store_true", help="run in this process")
    args = parser.parse_args()
    cases = ("polished", "rough") if args.case == "both" else (args.case,)
    if args.inline:
        for name in cases:
            run_case(name, args.size, args.resolution, args.repeats, args.wavelengths)
        return
    print(f"benchmark {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}: "
          f"{args.size}x{args.size} map, pitch 0.1 um, {args.wavelengths} wavelengths, "
          f"theta_i 30 deg, "
          f"{args.resolution}^2 directions, rho 8 mm, s 30 cm (new source: rho 8 mm, s 25 cm); "
          f"{args.repeats} repeats, median")
    print(f"    start: {_machine()}", flush=True)
    for name in cases:  # one process per case: its own peak RSS
        subprocess.run([sys.executable, __file__, "--inline", "--case", name, "--size",
                        str(args.size), "--resolution", str(args.resolution), "--repeats",
                        str(args.repeats), "--wavelengths", str(args.wavelengths)], check=True)


if __name__ == "__main__":
    main()
