"""How much the default lobe changed with the default treatment "auto" (issue 15).

For the shipped real-data excerpts (tests/data) and a few Gaussian surfaces (smooth to rough),
``scatterkit.brdf`` with ``polarization="church"`` (the previous default, white-furnace
normalisation) and ``"auto"`` (the default since, energy compensation): the albedo of each and
the per-direction ratio auto / church (median and 95th percentile of |ratio - 1| over the
directions whose church value is above 1e-6 of its peak), at 550 nm, 64 x 64 directions.

``python benchmarks/treatment_default_change.py``
"""

from __future__ import annotations

import math
import os
import time
import warnings
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"


def _cases():
    from scatterkit import synth
    from scatterkit.data_formats import read

    for name in sorted(DATA.iterdir()):
        if name.suffix.lower() in (".tif", ".x3p", ".sdf", ".sur"):
            try:
                hm = read(name)
            except Exception as exc:  # report and go on
                print(f"# {name.name}: not read ({exc})")
                continue
            if min(hm.shape) >= 16:
                yield name.name, hm
    for sigma, ell in ((5e-9, 0.5e-6), (0.05e-6, 0.7e-6), (0.15e-6, 0.7e-6)):
        yield (f"gaussian sigma {sigma * 1e6:g} um l {ell * 1e6:g} um",
               synth.gaussian_random_surface((128, 128), 0.1e-6, sigma, ell, seed=2))


def main() -> None:
    import scatterkit
    from scatterkit.source import NaturalSource

    print(f"# {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}, numpy {np.__version__}")
    print("| surface | theta_i | albedo church | albedo auto | median abs(auto/church - 1) "
          "| p95 | seconds church / auto |")
    print("|---|---|---|---|---|---|---|")
    for name, hm in _cases():
        for th in (30.0, 75.0):
            src = NaturalSource(radius_m=8e-3, distance_m=0.3, theta_i_rad=math.radians(th))
            out, secs = {}, {}
            for tr in ("church", "auto"):
                t0 = time.process_time()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    try:
                        ds = scatterkit.brdf(hm, src, wavelengths=[550e-9], resolution=64,
                                             polarization=tr)
                    except Exception as exc:  # report and go on
                        print(f"| {name} | {th:g} | not computed: {exc} |")
                        break
                secs[tr] = time.process_time() - t0
                out[tr] = ds
            if len(out) < 2:
                continue
            if out["auto"].attrs.get("route", "wave") != "wave":
                print(f"| {name} | {th:g} | geometric route (no treatment) |")
                continue
            a = out["church"].brdf.values[0]
            b = out["auto"].brdf.values[0]
            ok = np.isfinite(a) & np.isfinite(b) & (a > 1e-6 * np.nanmax(a))
            d = np.abs(b[ok] / a[ok] - 1.0)
            print(f"| {name} | {th:g} | {float(out['church'].albedo[0]):.4f} | "
                  f"{float(out['auto'].albedo[0]):.4f} | {np.median(d):.3g} | "
                  f"{np.percentile(d, 95):.3g} | {secs['church']:.2f} / {secs['auto']:.2f} |")


if __name__ == "__main__":
    main()
