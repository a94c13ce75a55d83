"""Albedo of the 2-D engine's treatments on a rough Gaussian patch near grazing incidence.

Issue 15: the "auto" energy compensation per incident polarisation state. Gaussian patch sigma
0.15 um, l 0.7 um, 128 x 128 at 0.1 um (seed 2, the surface of tests/test_lobe_treatment.py),
550 nm, rho/s 1e-4, 16 x 16 directions, ``scatterkit.lobe.evaluate(normalise_energy=True)``;
and one smooth patch (sigma 4 nm, l 0.25 um, 30 deg). Usage: ``python
benchmarks/treatment_states.py [THETA_DEG ...]`` (default 60 75 80 85; about 20 s on one
core).
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

from scatterkit import synth
from scatterkit.lobe import evaluate
from scatterkit.regime import PEC_EPS
from scatterkit.response import FrequencyResponse

EPS_AL = complex(0.958, 6.69) ** 2


def _hemisphere(n=16, r_max=0.995):
    c = -1.0 + (np.arange(n) + 0.5) * 2.0 / n
    uu, vv = np.meshgrid(c, c)
    keep = uu**2 + vv**2 < r_max**2
    return uu[keep], vv[keep]


def _row(hm, theta_deg):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        resp = FrequencyResponse.compute(hm, theta_i_rad=math.radians(theta_deg),
                                         wavelength_range_m=(0.55e-6, 0.55e-6))
        out = []
        for name, eps in (("pec", PEC_EPS), ("al", EPS_AL)):
            cells = []
            for pol in ("auto", "kirchhoff"):
                lobe = evaluate(resp, source_ratio=1e-4, wavelengths_m=[0.55e-6],
                                directions=_hemisphere(), eps=eps, normalise_energy=True,
                                polarization=pol)
                d = lobe.diagnostics
                fb = int(d.get("treatment_fallback_wavelengths", 0))
                cells.append(f"{float(lobe.albedo[0]):.4f}" + (" (fallback)" if fb else ""))
                if pol == "auto":
                    nus = [d.get(k) for k in ("energy_compensation_nu_s",
                                              "energy_compensation_nu_p")]
                    nu = ("" if nus[0] is None else
                          f"{float(nus[0][0]):.3f} / {float(nus[1][0]):.3f}")
                    cells.append(f"{float(np.ravel(d['energy_compensation_nu'])[0]):.3f}")
                    cells.append(nu)
            out.append(f"| {theta_deg:g} | {name} | " + " | ".join(cells) + " |")
    return out


def main(angles=(60.0, 75.0, 80.0, 85.0)):
    print(f"cpus {os.cpu_count()}, load {os.getloadavg()}")
    print("| theta_i | material | auto | auto nu | auto nu_s / nu_p | kirchhoff |")
    print("|---|---|---|---|---|---|")
    rough = synth.gaussian_random_surface((128, 128), 0.1e-6, 0.15e-6, 0.7e-6, seed=2)
    for th in angles:
        print("\n".join(_row(rough, th)), flush=True)
    smooth = synth.gaussian_random_surface((128, 128), 0.05e-6, 4e-9, 0.25e-6, seed=3)
    print("smooth (sigma 4 nm, l 0.25 um):")
    print("\n".join(_row(smooth, 30.0)))


if __name__ == "__main__":
    import sys

    main(tuple(float(a) for a in sys.argv[1:]) or (60.0, 75.0, 80.0, 85.0))
