"""Make the height maps and BRDF tables that the example scenes of this folder read.

Writes, into ``assets/`` next to this script (generated files: not committed):

``brushed_al.x3p``, ``scratched_cu.x3p``
    The two surfaces (:mod:`scatterkit.synth`): brushed aluminium, an anisotropic Gaussian
    surface (rms 60 nm, correlation 30 um along the brushing = the map's x axis, 2 um across
    it), and isotropically scratched copper, the union (deepest wins) of 24 families of random
    parallel scratches at random orientations (80 nm deep, 3 um wide at half depth, 150 per mm in
    all) on 3 nm rms fine roughness (correlation 0.6 um).
``brushed_al_phi000.nc``, ``brushed_al_phi045.nc``, ``brushed_al_phi090.nc``
    Wave-optics BRDF tables of the brushed map (:func:`scatterkit.tables.brdf_table`, the same
    computation as ``scatterkit table``) for source azimuths 0, 45 and 90 degrees from the
    brushing direction (``symmetry = "mirror"`` in the scenes).
``scratched_cu.nc``
    The table of the scratched map at azimuth 0 (``symmetry = "isotropic"``).

Both modes write the same file names, so the scenes run with either; ``--quick`` makes smaller
maps, coarser grids and 64 x 64 directions (about a minute on 2 cores) for trying the scenes, the
default makes the tables the README describes (about 15-20 minutes on 2 cores). A rerun
with the same arguments reuses tables that are already complete (their sweep digest matches);
an interrupted run resumes from the chunks in ``*.nc.parts/``.

Every grid is checked against what the scenes need (incidence angles, source sizes rho/s and
folded azimuths from every source to the corners, edge midpoints and centre of every
diffractive rect of ``fig8.toml`` and ``fig1_simple.toml``), and at the end each scene is
loaded with :func:`scatterkit.render.scene.load_scene`, which checks the same again.

Run: ``python examples/render/make_assets.py [--quick] [--workers N] [--out DIR]``
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: Spectral bins of the tables; the scenes use the same ``[render] wavelengths`` (the scene's bin
#: centres must lie inside the table's).
WAVELENGTHS = "400nm:700nm:8"

#: Map size (square, pixels), pitch (m), direction resolution, incidence angles (deg), source
#: sizes rho/s and azimuths (deg) of the brushed tables.
CONFIGS = {
    "full": {
        "shape": 768,
        "pitch_m": 0.25e-6,
        "resolution": 128,
        "theta_deg": (0.0, 15.0, 30.0, 45.0, 60.0, 75.0),
        "ratios": tuple(float(r) for r in np.geomspace(3e-4, 0.2, 6)),
        "phis_deg": (0.0, 45.0, 90.0),
    },
    "quick": {
        "shape": 256,
        "pitch_m": 0.25e-6,
        "resolution": 64,
        "theta_deg": (0.0, 25.0, 50.0, 75.0),
        "ratios": tuple(float(r) for r in np.geomspace(3e-4, 0.2, 4)),
        "phis_deg": (0.0, 45.0, 90.0),
    },
}

BRUSHED = {"rms_m": 60e-9, "along_m": 30e-6, "across_m": 2e-6, "seed": 1}
SCRATCHED = {"depth_m": 80e-9, "width_m": 3e-6, "density_per_m": 1.5e5, "families": 24,
             "rough_rms_m": 3e-9, "rough_corr_m": 0.6e-6, "seed": 2}

SCENES = ("fig8.toml", "fig1_simple.toml", "classic.toml")


# -- surfaces ----------------------------------------------------------------------------------
def brushed_aluminium(shape: int, pitch_m: float):
    """Brushed aluminium: brushing along the map's x axis (the bars' length in fig8.toml)."""
    from scatterkit import synth

    p = BRUSHED
    return synth.brushed_surface(shape, pitch_m, p["rms_m"], p["along_m"], p["across_m"],
                                 angle_rad=0.0, seed=p["seed"])


def scratched_copper(shape: int, pitch_m: float):
    """Isotropically scratched copper: scratch families at uniformly random orientations."""
    from scatterkit import synth
    from scatterkit.heightmap import HeightMap

    p = SCRATCHED
    rng = np.random.default_rng(p["seed"])
    angles = rng.uniform(0.0, math.pi, p["families"])
    heights = np.zeros((shape, shape))
    n_scratches = 0
    for angle in angles:
        fam = synth.scratched_surface(shape, pitch_m, p["depth_m"], p["width_m"],
                                      p["density_per_m"] / p["families"],
                                      angle_rad=float(angle), seed=rng)
        np.minimum(heights, fam.heights_m, out=heights)  # material is removed once
        n_scratches += int(fam.metadata["n_scratches"])
    rough = synth.gaussian_random_surface(shape, pitch_m, p["rough_rms_m"], p["rough_corr_m"],
                                          seed=rng)
    meta = {"synthetic_kind": "isotropic scratches (examples/render/make_assets.py)",
            "n_scratches": n_scratches, **{k: v for k, v in p.items()}}
    return HeightMap(heights + rough.heights_m, pitch_m, pitch_m, format="synthetic",
                     instrument="scatterkit.synth", z_unit_source="user", pitch_source="user",
                     metadata=meta)


def describe(hm) -> str:
    h = hm.heights_m
    sx = np.diff(h, axis=1) / hm.pitch_x_m
    sy = np.diff(h, axis=0) / hm.pitch_y_m
    gamma = 2 * (2 * math.pi / 400e-9)  # the largest gamma of the tables
    # the largest height step between neighbours (scatterkit.response.prepare_field's check)
    step = max(float(np.abs(np.diff(h, axis=1)).max()), float(np.abs(np.diff(h, axis=0)).max()))
    return (f"{h.shape[0]}x{h.shape[1]} at {hm.pitch_x_m * 1e6:.3g} um "
            f"({hm.size_m[0] * 1e6:.0f} um), rms {h.std() * 1e9:.1f} nm, slope rms x "
            f"{sx.std():.3f} y {sy.std():.3f}, largest phase step {gamma * step:.2f} rad "
            "(limit pi/2)")


# -- what the scenes need -----------------------------------------------------------------------
def _length(v) -> float:
    from scatterkit.units import parse_length

    return float(v) if isinstance(v, int | float) else float(parse_length(str(v)))


def _vec(v) -> np.ndarray:
    return np.array([_length(x) for x in v], dtype=float)


def scene_needs(path: Path) -> dict[str, dict]:
    """Incidence angles (deg), rho/s and folded azimuths (deg) of every diffractive rect,
    per table file, from every source to the rect's corners, edge midpoints and centre."""
    doc = tomllib.loads(path.read_text())
    mats = doc.get("material", {})
    sources = [(_vec(s["position"]), _length(s["radius"])) for s in doc.get("source", [])]
    needs: dict[str, dict] = {}
    for obj in doc.get("object", []):
        mat = mats.get(obj.get("material"), {})
        if mat.get("type") != "diffractive" or mat.get("mode", "wave") != "wave":
            continue
        if obj.get("shape") != "rect":
            raise SystemExit(f"{path.name}: make_assets.py checks diffractive rects only")
        c = _vec(obj["center"])
        a, b = (_length(x) for x in obj["size"])
        n = np.asarray(obj.get("normal", [0, 0, 1]), float)
        n /= np.linalg.norm(n)
        t = np.asarray(obj.get("tangent", [1, 0, 0]), float)
        t -= (t @ n) * n
        t /= np.linalg.norm(t)
        bt = np.cross(n, t)
        tables = mat["tables"] if isinstance(mat["tables"], list) else [mat["tables"]]
        for name in tables:
            d = needs.setdefault(Path(name).name, {"theta": [], "ratio": [], "phi": []})
            for i in (-1, 0, 1):
                for j in (-1, 0, 1):
                    p = c + 0.5 * a * i * t + 0.5 * b * j * bt
                    for pos, radius in sources:
                        w = pos - p
                        dist = float(np.linalg.norm(w))
                        w /= dist
                        if w @ n <= 0:
                            continue
                        d["theta"].append(math.degrees(math.acos(min(1.0, w @ n))))
                        d["ratio"].append(radius / dist)
                        phi = math.degrees(math.atan2(abs(w @ bt), abs(w @ t)))  # folded
                        d["phi"].append(phi)
    return needs


def check_coverage(cfg: dict, out: Path) -> None:
    """Refuse grids that do not cover the scenes' primary sources (the renderer's rules)."""
    th = np.asarray(cfg["theta_deg"])
    half = 0.5 * float(np.min(np.diff(th)))
    for scene in SCENES:
        for table, d in scene_needs(HERE / scene).items():
            if not d["theta"]:
                continue
            tmin, tmax = min(d["theta"]), max(d["theta"])
            rmin, rmax = min(d["ratio"]), max(d["ratio"])
            print(f"  {scene}: {table}: theta_i {tmin:.1f}..{tmax:.1f} deg, rho/s "
                  f"{rmin:.3g}..{rmax:.3g}, folded phi_i {min(d['phi']):.0f}..{max(d['phi']):.0f}"
                  " deg")
            problems = []
            if tmax > th.max() + half or tmin < th.min() - half:
                problems.append(f"theta_i outside {th.min():g}..{th.max():g} deg (+- {half:g})")
            if rmin < min(cfg["ratios"]):
                problems.append(f"rho/s {rmin:.3g} below the table's {min(cfg['ratios']):.3g}")
            if problems:
                raise SystemExit(f"the table grid does not cover {scene}: {'; '.join(problems)}")


# -- tables -------------------------------------------------------------------------------------
def make_table(hm, path: Path, material: str, phi_deg: float, cfg: dict, workers: int) -> dict:
    from scatterkit.errors import SamplingWarning
    from scatterkit.tables import brdf_table, make_spec

    kw = dict(theta_i_rad=np.radians(cfg["theta_deg"]), phi_i_rad=math.radians(phi_deg),
              source_ratio=cfg["ratios"], material=material, wavelengths=WAVELENGTHS,
              resolution=cfg["resolution"])
    spec = make_spec(hm, **kw)
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SamplingWarning)
        res = brdf_table(hm, path, workers=workers, **kw)
    wall = time.perf_counter() - t0
    n_nodes = len(cfg["theta_deg"]) * len(cfg["ratios"])
    task = float(np.sum(res.task_seconds)) if res.task_seconds else float("nan")
    info = {
        "file": path.name, "material": material, "phi_i_deg": phi_deg,
        "nodes": n_nodes, "computed_chunks": res.computed, "reused_chunks": res.skipped,
        "wall_s": wall, "worker_s_per_node": task / n_nodes if res.computed else None,
        "brdf_bytes": spec.nbytes(), "file_bytes": path.stat().st_size,
    }
    per = (f"{info['worker_s_per_node']:.2f} worker-s per (theta, rho/s) node"
           if res.computed else "reused")
    print(f"  {path.name}: {wall:.1f} s wall, {per}, brdf {spec.nbytes() / 1e6:.1f} MB in "
          f"memory, file {info['file_bytes'] / 1e6:.1f} MB")
    for w in caught:
        print(f"    note: {w.message}")
    return info


def check_scenes() -> None:
    try:
        from scatterkit.render.scene import load_scene
    except ImportError as exc:  # the renderer is optional for this script
        print(f"  (cannot import scatterkit.render.scene: {exc})")
        return
    for scene in SCENES:
        try:
            load_scene(HERE / scene)
        except Exception as exc:  # report and go on: the tables are written already
            print(f"  {scene}: NOT OK: {exc}")
        else:
            print(f"  {scene}: ok")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="small maps and coarse grids (about a minute on 2 cores)")
    ap.add_argument("--workers", type=int, default=None,
                    help="local worker processes for the tables (default min(2, cores))")
    ap.add_argument("--out", type=Path, default=HERE / "assets",
                    help="output folder (default: assets/ next to this script; the scenes read "
                         "from there)")
    args = ap.parse_args(argv)
    from scatterkit.data_formats import write

    mode = "quick" if args.quick else "full"
    cfg = CONFIGS[mode]
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    print(f"mode {mode}: {cfg['shape']}^2 maps at {cfg['pitch_m'] * 1e6:g} um, "
          f"{len(cfg['theta_deg'])} incidences x {len(cfg['ratios'])} source sizes x "
          f"{WAVELENGTHS} x {cfg['resolution']}^2 directions")
    print("coverage the scenes need (primary sources):")
    check_coverage(cfg, out)

    print("surfaces:")
    t0 = time.perf_counter()
    al = brushed_aluminium(cfg["shape"], cfg["pitch_m"])
    cu = scratched_copper(cfg["shape"], cfg["pitch_m"])
    write(al, out / "brushed_al.x3p", dtype="float32")
    write(cu, out / "scratched_cu.x3p", dtype="float32")
    t_surf = time.perf_counter() - t0
    print(f"  brushed_al.x3p: {describe(al)}")
    print(f"  scratched_cu.x3p: {describe(cu)}")
    print(f"  {t_surf:.1f} s")

    print("tables:")
    # tables from the maps as written (the geometric mode of the scenes reads the same files)
    from scatterkit.data_formats import read

    al, cu = read(out / "brushed_al.x3p"), read(out / "scratched_cu.x3p")
    infos = [make_table(al, out / f"brushed_al_phi{int(phi):03d}.nc", "aluminium", phi, cfg,
                        args.workers) for phi in cfg["phis_deg"]]
    infos.append(make_table(cu, out / "scratched_cu.nc", "copper", 0.0, cfg, args.workers))
    total = time.perf_counter() - t_start
    manifest = {"mode": mode, "config": cfg, "wavelengths": WAVELENGTHS, "brushed": BRUSHED,
                "scratched": SCRATCHED, "surface_s": t_surf, "tables": infos, "total_s": total}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    print("scenes:")
    check_scenes()
    print(f"done in {total:.1f} s ({out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
