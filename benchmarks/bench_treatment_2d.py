"""The 2-D engine's treatments against the exact flatland solver on 1-D-corrugated surfaces.

A 2-D map whose heights depend on x only (a Gaussian profile repeated along y) scatters in the
plane of incidence; integrated over the transverse direction cosine v, its 2-D lobe is a
flatland lobe that the exact boundary-integral solver (:mod:`scatterkit.rigorous`) gives for
the same profile (perfect conductor, natural light = mean of s and p, the same Hann-windowed lit
part, coherent illumination). Speckle-averaged over a few realisations. Prints per case and
treatment of the 2-D engine (levels route, ``scatterkit.lobe.evaluate``, energy compensation
on): the albedo ratio 2-D / exact and, per 15-degree bin centred on specular holding more than
1 % of the incident power, the ratio of the bin energies; the flatland method's ("auto") ratios
for comparison.

``python benchmarks/bench_treatment_2d.py [--realisations 4]`` (a few minutes on 2 shared
cores).
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import time
import warnings

import numpy as np

CASES = ((0.05, 1.0, 30.0), (0.2, 1.0, 30.0), (0.5, 2.0, 30.0), (0.5, 2.0, 60.0),
         (0.3, 0.7, 60.0))
TREATMENTS = ("auto", "kirchhoff", "church")
ROWS = 64  # transverse samples at lambda / 2: a 32-wavelength window along y


def _lobe_2d(lit, pitch, lam, theta_i, treatments, u, v):
    """v-integrated 2-D lobe per unit u (1/rad after the Jacobian) and the albedo."""
    from scatterkit.heightmap import HeightMap
    from scatterkit.lobe import evaluate
    from scatterkit.regime import PEC_EPS
    from scatterkit.response import FrequencyResponse

    h = np.repeat(lit[None, :], ROWS, axis=0)
    hm = HeightMap(h, pitch, lam / 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        resp = FrequencyResponse.compute(hm, theta_i_rad=theta_i, wavelength_range_m=(lam, lam),
                                         level_degree=-1)
        uu, vv = np.meshgrid(u, v)
        out = {}
        for tr in treatments:
            lobe = evaluate(resp, source_ratio=0.0, wavelengths_m=[lam],
                            directions=(uu.ravel(), vv.ravel()), eps=PEC_EPS, polarization=tr,
                            normalise_energy=True)
            f = np.nan_to_num(lobe.brdf[0].reshape(vv.shape))
            per_u = np.trapezoid(f, v, axis=0)  # power per unit u over the incident power
            out[tr] = (per_u, float(lobe.albedo[0]))
    return out


def main() -> None:
    from scatterkit.rigorous.compare import _profile, _setup, gaussian_ensemble

    ap = argparse.ArgumentParser()
    ap.add_argument("--realisations", type=int, default=4)
    ap.add_argument("--lit", type=float, default=32.0, help="lit length, wavelengths")
    args = ap.parse_args()
    print(f"# {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}; realisations "
          f"{args.realisations}, lit length {args.lit:g} lambda, perfect conductor, natural")
    u = np.linspace(-0.9995, 0.9995, 2001)
    v = np.linspace(-0.12, 0.12, 97)
    for sigma, ell, th in CASES:
        t0 = time.perf_counter()
        ds = gaussian_ensemble(sigma, ell, [th], eps=np.inf, realisations=args.realisations,
                               lit_length_wavelengths=args.lit, treatments=("auto",))
        t_exact = time.perf_counter() - t0
        c = _setup(sigma, ell, [th], args.lit, 0.5, args.realisations, 0, "hann")
        to = ds["theta_o"].values
        dth = float(to[1] - to[0])
        rig = ds["rigorous_total"].mean("state").values[0]  # natural light, 1/rad
        flat = ds["method_total"].sel(treatment="auto").mean("state").values[0]
        # bins centred on specular (-theta_i), as the regime map
        centre = -th
        e = np.arange(centre - 7.5 - 15 * 12, centre + 7.5 + 15 * 12 + 1, 15.0)
        e = e[(e > -90) & (e < 90)]
        e = np.concatenate([[-90.0], e, [90.0]])
        deg = np.degrees(to)

        def bins_theta(p, e=e, deg=deg, dth=dth):
            return np.array([np.sum(p[(deg >= a) & (deg < b)]) * dth
                             for a, b in itertools.pairwise(e)])

        rb = bins_theta(rig)
        fb = bins_theta(flat)
        acc = {tr: (np.zeros(u.size), 0.0) for tr in TREATMENTS}
        t0 = time.perf_counter()
        for r in range(args.realisations):
            h = _profile(c, r)
            lit = h[c.off:c.off + c.n_lit]
            res = _lobe_2d(lit, c.pitch, c.lam, math.radians(th), TREATMENTS, u, v)
            for tr in TREATMENTS:
                acc[tr] = (acc[tr][0] + res[tr][0] / args.realisations,
                           acc[tr][1] + res[tr][1] / args.realisations)
        t_2d = time.perf_counter() - t0
        # u = sin(theta_o) in the plane (u > 0 towards the source: flatland's theta_o > 0)
        ue = np.sin(np.radians(e))
        du = float(u[1] - u[0])
        sig = rb > 0.01
        print(f"\nsigma {sigma:g} lambda, l {ell:g} lambda, rms slope "
              f"{math.sqrt(2) * sigma / ell:.2f}, theta_i {th:g} deg (exact {t_exact:.0f} s, "
              f"2-D {t_2d:.0f} s); exact albedo {np.sum(rig) * dth:.4f}")
        print("  bins (deg): " + " ".join(f"[{a:.0f},{b:.0f})" for a, b, s in
                                           zip(e[:-1], e[1:], sig, strict=True) if s))
        print("  exact bin energies: " + " ".join(f"{x:.4f}" for x in rb[sig]))
        print(f"  flatland auto: albedo ratio {np.sum(flat) * dth / (np.sum(rig) * dth):.3f}, "
              "bins " + " ".join(f"{x:.2f}" for x in (fb / rb)[sig]))
        for tr in TREATMENTS:
            per_u, albedo = acc[tr]
            b2 = np.array([np.sum(per_u[(u >= a) & (u < b)]) * du
                           for a, b in itertools.pairwise(ue)])
            print(f"  2-D {tr:9s}: albedo ratio {albedo / (np.sum(rig) * dth):.3f} "
                  f"(ridge integral {np.sum(per_u) * du / (np.sum(rig) * dth):.3f}), bins "
                  + " ".join(f"{x:.2f}" for x in (b2 / rb)[sig]))


if __name__ == "__main__":
    main()
