"""``scatterkit table SURFACE``: the BRDF over incidence x source distance (or angular radius).

A thin wrapper of :func:`scatterkit.tables.brdf_table`; writes one netCDF-4 table (the layout
is documented in :mod:`scatterkit.tables`), resumable, on local processes or a Dask cluster.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import warnings
from pathlib import Path

from . import _output, _types
from ._args import add_preprocess_options, add_read_options, preprocess, read_surface


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "table", help="BRDF table over incidence angles and source distances or sizes",
        description="Compute the BRDF of a height map over a grid of incidence angles and "
                    "source distances (or angular radii), reusing the source-independent "
                    "frequency response of each incidence, and write one netCDF table. "
                    "Grids read START:STOP:N (linear, ends included), START:STOP:N:log, "
                    "a,b,c or one value. Finished chunks are kept in OUTPUT.parts/ and a "
                    "rerun resumes from them.")
    p.add_argument("surface", help="height-map file")
    add_read_options(p)
    add_preprocess_options(p)
    g = p.add_argument_group("grid")
    g.add_argument("--theta-i", type=_types.angle_grid(0, 90), required=True,
                   metavar="DEG-GRID", help="incidence polar angles, degrees in [0, 90), e.g. "
                                            "0:80:9")
    g.add_argument("--phi-i", type=_types.angle(), default=0.0, metavar="DEG",
                   help="azimuth of the source direction from the map's x axis, degrees "
                        "(default 0)")
    g.add_argument("--source-radius", type=_types.length("source"), metavar="LENGTH",
                   help="source radius, e.g. 1mm (with --source-distance; default: none)")
    src = g.add_mutually_exclusive_group(required=True)
    src.add_argument("--source-distance", type=_types.length_grid("distance"),
                     metavar="LENGTH-GRID", help="source distances, e.g. 1cm:10m:16:log")
    src.add_argument("--angular-radius", type=_types.angle_grid(0, 90), metavar="DEG-GRID",
                     help="angular source radii asin(rho/s), degrees, e.g. 0.01:5:12:log")
    g.add_argument("--kernel", choices=_types.KERNEL_CHOICES, default="ball",
                   help="source model: optically thin ball (default) or Lambertian disk")
    spec = g.add_mutually_exclusive_group()
    spec.add_argument("--illuminant", default=None, metavar="NAME",
                      help="spectrum of the luminance channel (a CIE illuminant: D65, A, F1..F12, "
                           "'blackbody:5000K', CSV; default D65)")
    spec.add_argument("--wavelengths", type=_types.wavelengths, metavar="START:STOP:N|L1,L2,..",
                      help="N bins spanning START-STOP (400nm:700nm:16) or a list "
                           f"(450nm,550nm,650nm) (default: {_types.DEFAULT_WAVELENGTHS_TEXT})")
    mat = p.add_argument_group("material")
    mex = mat.add_mutually_exclusive_group()
    mex.add_argument("--material", default=None, metavar="NAME|CSV",
                     help="named material or CSV wavelength_nm,n,k; default aluminium")
    mex.add_argument("--ior", type=_types.complex_index, metavar="N[+Kj]",
                     help="constant complex refractive index, e.g. 0.96+6.69j (default: the "
                          "--material's)")
    num = p.add_argument_group("numerics and execution")
    num.add_argument("--resolution", type=_types.count(8), default=64,
                     help="direction-cosine samples per axis (default 64: a 9 x 16 x 32 "
                          "table takes 75 MB; 128 takes 302 MB)")
    num.add_argument("--model", choices=_types.MODEL_CHOICES, default="rr",
                     help="normalised form (rr, default) or the paper-literal H.Q form, as for "
                          "'scatterkit brdf'")
    num.add_argument("--polarization", choices=_types.TREATMENT_CHOICES, default=None,
                     help="polarisation and obliquity treatment, as for 'scatterkit brdf' "
                          "(default auto)")
    num.add_argument("--window", choices=_types.WINDOW_CHOICES,
                     default="hann", help="window of the reflected field (default hann)")
    num.add_argument("--rtol", type=_types.number(0, 1, lo_open=True, hi_open=True),
                     default=0.01,
                     help="target relative L1 error of the fast route (default 0.01)")
    num.add_argument("--sources-per-chunk", type=_types.count(1), default=None, metavar="N",
                     help="sources per task (default: all sources of an incidence)")
    num.add_argument("--scheduler", metavar="ADDRESS",
                     help="run on an existing Dask distributed cluster, e.g. tcp://host:8786 "
                          "(default: local processes)")
    num.add_argument("--connect-timeout", type=float, default=10.0, metavar="SECONDS",
                     help="how long to try to reach the scheduler (default 10 s)")
    num.add_argument("--workers", type=_types.count(0), default=None, metavar="N",
                     help="local worker processes (default min(2, cores); 0 = in-process)")
    num.add_argument("--keep-parts", action="store_true",
                     help="keep OUTPUT.parts/ after the table is assembled")
    num.add_argument("--polarimetric", action="store_true",
                     help="also write the Mueller-matrix BRDF 'mueller' of every entry (theta_i,"
                          " source_ratio, wavelength, v, u, row, col), float32, 1/sr; 64 bytes "
                          "per value, eight times the rest of the table (default: off)")
    p.add_argument("-o", "--output", required=True, help="output netCDF table (table.nc)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    _output.add_force_option(p)
    p.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing but errors (no summary, progress or warnings)")
    p.set_defaults(func=run)


def _progress(enabled: bool):
    from scatterkit.progress import ProgressBar

    bar = ProgressBar("table", enabled=enabled, unit="chunks")
    return (bar if enabled else None), bar.close


def _interrupted(parts: Path, fresh: bool, args: argparse.Namespace) -> None:
    """After Ctrl-C: keep finished chunks for a resume, remove a parts folder with none."""
    import shutil

    chunks = sorted(parts.glob("chunk_*.npz")) if parts.is_dir() else []
    if not chunks and fresh:
        shutil.rmtree(parts, ignore_errors=True)
    elif chunks and not args.quiet:
        print(f"scatterkit: {len(chunks)} finished chunk(s) are kept in {parts}; the same "
              "command resumes from them", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from scatterkit.errors import ScatterkitValueError
    from scatterkit.output import NETCDF_SUFFIXES, OutputSpec
    from scatterkit.spectra import SpectralSampling
    from scatterkit.tables import brdf_table
    from scatterkit.workload import table_estimate

    if args.source_distance is not None and args.source_radius is None:
        raise ScatterkitValueError("--source-distance needs --source-radius (e.g. 1mm)")
    if args.source_distance is not None and np.min(args.source_distance) <= args.source_radius:
        radius = _types.typed(args.source_radius)
        raise ScatterkitValueError(
            f"every --source-distance must exceed --source-radius {radius}; the grid starts at"
            f" {np.min(args.source_distance) * 1e2:.4g} cm: the source "
            "would enclose the surface")
    if args.scheduler:
        _output.require("distributed", command="table --scheduler")
    _output.check(args, OutputSpec(args.output, NETCDF_SUFFIXES, "-o", 0, "table"))
    hm = preprocess(args, read_surface(args, args.surface))
    kw = {}
    if args.source_distance is not None:
        kw.update(source_radius_m=args.source_radius, source_distance_m=args.source_distance)
        ratios = args.source_radius / np.asarray(args.source_distance)
    else:
        deg = np.asarray(args.angular_radius)
        ratios = np.sin(np.radians(deg))
        kw.update(source_ratio=ratios)
    material = args.ior if args.ior is not None else (args.material or "aluminium")
    sampling = args.wavelengths if args.wavelengths is not None else SpectralSampling.uniform()
    workers = args.workers if args.workers is not None else min(2, os.cpu_count() or 1)
    est = table_estimate(hm, n_theta=len(args.theta_i), n_sources=len(ratios),
                         wavelengths_m=sampling.wavelengths_m, resolution=args.resolution,
                         theta_max_rad=math.radians(float(np.max(args.theta_i))),
                         workers=workers, sources_per_chunk=args.sources_per_chunk,
                         rtol=args.rtol, source_ratio_max=float(np.min(ratios)),
                         mueller=args.polarimetric)
    _output.check(args, OutputSpec(args.output, NETCDF_SUFFIXES, "-o", est.disk_bytes, "table"))
    pol = ", leave out --polarimetric" if args.polarimetric else ""
    _output.announce(args, est, remedy=f"lower --resolution {args.resolution}, use fewer "
                                       "wavelengths, fewer --workers or --sources-per-chunk"
                                       f"{pol}, or pass --force to try anyway")
    _output.quiet_pool_shutdown()
    tick, stop = _progress(not args.quiet and sys.stderr.isatty())
    parts = Path(args.output).with_name(Path(args.output).name + ".parts")
    fresh = not parts.exists()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = brdf_table(hm, args.output, theta_i_rad=np.radians(args.theta_i),
                             phi_i_rad=math.radians(args.phi_i), material=material,
                             wavelengths=sampling, spectrum=args.illuminant or "D65",
                             resolution=args.resolution, kernel=args.kernel, model=args.model,
                             window=args.window, rtol=args.rtol,
                             sources_per_chunk=args.sources_per_chunk,
                             polarization=args.polarization,
                             scheduler=args.scheduler, workers=args.workers,
                             connect_timeout_s=args.connect_timeout,
                             keep_parts=args.keep_parts, progress=tick,
                             polarimetric=args.polarimetric, **kw)
        except KeyboardInterrupt:
            _interrupted(parts, fresh, args)
            raise
        finally:
            stop()
    _output.print_warnings(caught, args)
    if args.json:
        import json

        print(json.dumps({"output": str(res.path), "chunks": res.n_chunks,
                          "computed": res.computed, "skipped": res.skipped,
                          "retries": res.retries, "seconds": res.seconds,
                          "workers": sorted(res.workers)}))
    elif not args.quiet:
        n_src = len(args.source_distance if args.source_distance is not None
                    else args.angular_radius)
        print(f"wrote table {res.path}: {len(args.theta_i)} incidences x {n_src} sources, "
              f"{res.n_chunks} chunks ({res.computed} computed, {res.skipped} reused"
              f"{f', {res.retries} resubmitted' if res.retries else ''}) in {res.seconds:.1f} s "
              f"on {len(res.workers) or 0} worker(s)")
    return 0
