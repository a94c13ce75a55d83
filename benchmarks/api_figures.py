"""Deterministic figures of the public API, for "no behaviour change" checks across refactors.

A refactor (a module split into a package, a helper made public, every FFT through the shim)
must not change a single number. This script computes a fixed set of products through the public
API only (synthetic surfaces and their ISO 25178 parameters and PSDs, a real file's height
parameters, fast / exact / rough lobes, flatland's method and radiator truth, a small render),
writes them to an ``.npz``, and compares two such files array by array::

    python benchmarks/api_figures.py write before.npz      # in the old checkout
    python benchmarks/api_figures.py write after.npz       # in the new one
    python benchmarks/api_figures.py compare before.npz after.npz

``compare`` prints, per array, whether it is bit-for-bit identical and the largest relative
difference, and exits with status 1 when any array differs. Seeds are fixed; the results do not
depend on the thread count (the compiled sums add their partials in order).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def figures() -> dict[str, np.ndarray]:
    """The fixed set of products (arrays keyed by name)."""
    import scatterkit
    from scatterkit import flatland, roughness, synth
    from scatterkit.render import load_scene, render
    from scatterkit.source import NaturalSource

    out: dict[str, np.ndarray] = {}
    maps = {
        "gauss": synth.gaussian_random_surface((128, 128), 0.1e-6, 5e-9, 1e-6, seed=1),
        "brushed": synth.brushed_surface((128, 128), 0.1e-6, 5e-9, 3e-6, 0.5e-6, seed=2),
        "scratched": synth.scratched_surface((128, 128), 0.1e-6, 20e-9, 0.5e-6, 2e4,
                                             roughness_rms_m=2e-9,
                                             roughness_correlation_length_m=1e-6, seed=3),
    }
    for name, hm in maps.items():
        out[f"synth_{name}"] = hm.heights_m
        hp = roughness.height_parameters(hm)
        out[f"rough_{name}"] = np.array([hp[k] for k in sorted(hp)])
        out[f"sdq_{name}"] = np.array(roughness.sdq(hm))
        sp = roughness.spatial_parameters(hm)
        out[f"spatial_{name}"] = np.array([float(sp[k]) for k in sorted(sp) if np.isscalar(sp[k])])
        out[f"psd_{name}"] = np.asarray(roughness.radial_psd(hm).values)
    real = scatterkit.read(REPO / "tests" / "data" / "sdf1.sdf")
    hp = roughness.height_parameters(real)
    out["rough_real"] = np.array([hp[k] for k in sorted(hp)])

    hm = synth.gaussian_random_surface((96, 96), 0.25e-6, 5e-9, 2e-6, seed=11)
    src = NaturalSource(5e-3, 0.2, theta_i_rad=0.5)
    for method in ("fast", "exact"):
        kw = {} if method == "fast" else {"method": "exact"}
        ds = scatterkit.brdf(hm, src, wavelengths="450nm:650nm:3", resolution=24, **kw)
        out[f"lobe_{method}"] = ds["brdf"].values
        out[f"albedo_{method}"] = ds["albedo"].values
    rough = synth.gaussian_random_surface((96, 96), 0.25e-6, 0.4e-6, 1.5e-6, seed=5)
    lobe = scatterkit.brdf(rough, src, wavelengths="550nm", resolution=24)
    out["lobe_rough"] = lobe["brdf"].values

    prof = np.random.default_rng(4).normal(scale=20e-9, size=1024)
    th = flatland.angle_grid(256)
    out["flat_method"] = flatland.flatland_brdf(prof, 0.5, th, [500e-9, 600e-9], 2.25,
                                                pitch_m=0.1e-6)
    out["flat_truth"] = flatland.ground_truth_brdf(prof, 0.5, th[::8], [550e-9], 2.25,
                                                   pitch_m=0.1e-6)

    scene = load_scene(REPO / "examples" / "render" / "classic.toml")
    settings = dataclasses.replace(scene.settings, width=16, height=12, spp=2, camera_spp=1,
                                   max_depth=3)
    img = render(dataclasses.replace(scene, settings=settings), seed=2, progress=False)
    out["render"] = np.asarray(img["radiance"].values)
    return out


def compare(before: Path, after: Path) -> int:
    a, b = np.load(before), np.load(after)
    differ = 0
    for k in sorted(set(a) | set(b)):
        if k not in a or k not in b:
            print(f"{k:18s} only in one file")
            differ += 1
            continue
        x, y = a[k].astype(float), b[k].astype(float)
        if x.shape != y.shape:
            print(f"{k:18s} shapes differ: {x.shape} {y.shape}")
            differ += 1
            continue
        same = bool(np.array_equal(x, y, equal_nan=True))
        ok = np.isfinite(x) & np.isfinite(y)
        d = np.abs(x[ok] - y[ok])
        s = np.abs(x[ok])
        rel = float(np.max(np.where(s > 0, d / np.where(s > 0, s, 1.0), d))) if d.size else 0.0
        print(f"{k:18s} identical={same!s:5s} max_rel={rel:.2e}")
        differ += not same
    print(f"{differ} of {len(set(a) | set(b))} arrays differ")
    return 1 if differ else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write")
    w.add_argument("path", type=Path)
    c = sub.add_parser("compare")
    c.add_argument("before", type=Path)
    c.add_argument("after", type=Path)
    args = ap.parse_args()
    if args.cmd == "compare":
        return compare(args.before, args.after)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = figures()
    np.savez(args.path, **out)
    print(f"wrote {len(out)} arrays to {args.path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
