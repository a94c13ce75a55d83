"""Flatland validation benchmark (paper Sec. 8.2, Fig. 7): full-size figures and timings.

Prints, for the built-in scratched-aluminium and rough-gold profiles at s = 5 cm and 50 cm
(rho = 1 mm, theta_i = 30 deg, 32 wavelengths over 380-780 nm, 1024 angles, radiator pitch
8 um = 49 077 radiators): the method and ground-truth times and the agreement of the broadband
curves (R, G, B, luminance Y; each normalised to its maximum: max |diff|, RMS, peak ratio).
Then the convergence of the ground truth with radiator pitch (8, 16, 32 um) and the effect of
the exact source mapping and the curvature phase over s and the profile length L.

Run: ``python benchmarks/bench_flatland.py [--quick]`` (--quick: 8 wavelengths, no 8 um runs
beyond the first case).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from scatterkit import flatland as F
from scatterkit.materials import Material
from scatterkit.spectra import SpectralSampling
from scatterkit.synth import gaussian_random_surface

TI = math.radians(30.0)


def _curves(f, sampling):
    return F.broadband_curves(f, sampling)


def _line(tag, cm, cg):
    parts = []
    for key in ("R", "G", "B", "Y"):
        a = F.agreement(cm[key], cg[key])
        parts.append(f"{key} {100 * a['max_abs']:.2f}%/{100 * a['rms']:.3f}%/"
                     f"{a['peak_ratio']:.4f}")
    print(f"  {tag}: " + "  ".join(parts) + "   (max|diff| / RMS / peak ratio)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    sampling = SpectralSampling.uniform(380e-9, 780e-9, 8 if args.quick else 32)
    wl = sampling.wavelengths_m
    to = F.angle_grid(1024)

    print(f"== full validation: 1024 angles, {wl.size} wavelengths, radiator pitch 8 um")
    for name, case in F.BUILTIN_PROFILES.items():
        hm = case.make()
        eps = Material.resolve(case.material).permittivity(wl)
        for s in (0.05, 0.5):
            n_rad = F.radiator_positions(TI, 1e-3, s, 8e-6).shape[0]
            F.flatland_brdf(hm, TI, to, wl, eps, source_distance_m=s)  # warm-up
            t0 = time.perf_counter()
            fm = F.flatland_brdf(hm, TI, to, wl, eps, source_distance_m=s)
            tm = time.perf_counter() - t0
            t0 = time.perf_counter()
            fg = F.ground_truth_brdf(hm, TI, to, wl, eps, source_distance_m=s,
                                     radiator_pitch_m=8e-6)
            tg = time.perf_counter() - t0
            print(f"{name}, s = {s * 100:g} cm: method {tm:.3f} s, ground truth {tg:.1f} s "
                  f"({n_rad} radiators)")
            cg = _curves(fg, sampling)
            _line("method (exact mapping)", _curves(fm, sampling), cg)
            for mapping, curv in (("paraxial", False), ("paraxial", True), ("exact", True)):
                f = F.flatland_brdf(hm, TI, to, wl, eps, source_distance_m=s,
                                    source_mapping=mapping, curvature=curv)
                _line(f"{mapping}{' + curvature' if curv else ''}", _curves(f, sampling), cg)
            if s == 0.05 and (name == "scratched-aluminium" or not args.quick):
                print("  ground-truth convergence with radiator pitch (vs 8 um):")
                for pitch in (16e-6, 32e-6):
                    fp = F.ground_truth_brdf(hm, TI, to, wl, eps, source_distance_m=s,
                                             radiator_pitch_m=pitch)
                    _line(f"pitch {pitch * 1e6:g} um", _curves(fp, sampling), cg)

    print("== options over s and L (rough profile 40 nm / 1 um, 550 nm & 450 nm, pitch 16 um)")
    wl2 = np.array([450e-9, 550e-9])
    eps2 = Material.resolve("gold").permittivity(wl2)
    for n in (1024, 4096):
        hm = gaussian_random_surface((1, n), 0.125e-6, 40e-9, 1e-6, seed=5)
        for s in (0.01, 0.02, 0.05, 0.2):
            fresnel = (n * 0.125e-6 / 2) ** 2 * math.cos(TI) ** 2 / (550e-9 * s)
            fg = F.ground_truth_brdf(hm, TI, to, wl2, eps2, source_distance_m=s,
                                     radiator_pitch_m=16e-6)
            out = []
            for mapping in ("paraxial", "exact"):
                for curv in (False, True):
                    f = F.flatland_brdf(hm, TI, to, wl2, eps2, source_distance_m=s,
                                        source_mapping=mapping, curvature=curv)
                    a = [F.agreement(f[i], fg[i]) for i in range(2)]
                    out.append(f"{mapping[:4]}{'+c' if curv else '  '} "
                               f"{100 * max(x['max_abs'] for x in a):.2f}%/"
                               f"{100 * max(x['rms'] for x in a):.3f}%")
            print(f"  L {n * 0.125:g} um, s {s * 100:g} cm, Fresnel {fresnel:.2f}: "
                  + "  ".join(out))


if __name__ == "__main__":
    main()
