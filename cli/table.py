"""``scatterkit table SURFACE``: the BRDF over incidence x source distance (or angular radius).

A thin wrapper of :func:`scatterkit.tables.brdf_table`; writes one netCDF-4 table (the layout
is documented in :mod:`scatterkit.tables`), resumable, on local processes or a Dask cluster.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings

from ._args import add_preprocess_options, add_read_options, length, preprocess, read_surface
from .brdf import _complex


def _grid(parse):
    def convert(text: str):
        from scatterkit.errors import ScatterkitValueError
        from scatterkit.tables import parse_grid

        try:
            return parse_grid(text, parse=parse)
        except ScatterkitValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return convert


def _length_field(text: str) -> float:
    from scatterkit.units import parse_length

    return parse_length(text)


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
    g.add_argument("--theta-i", type=_grid(float), required=True, metavar="DEG-GRID",
                   help="incidence polar angles, degrees, e.g. 0:80:9")
    g.add_argument("--phi-i", type=float, default=0.0, metavar="DEG",
                   help="azimuth of the source direction from the map's x axis, degrees")
    g.add_argument("--source-radius", type=length, metavar="LENGTH",
                   help="source radius, e.g. 1mm (with --source-distance)")
    src = g.add_mutually_exclusive_group(required=True)
    src.add_argument("--source-distance", type=_grid(_length_field), metavar="LENGTH-GRID",
                     help="source distances, e.g. 1cm:10m:16:log")
    src.add_argument("--angular-radius", type=_grid(float), metavar="DEG-GRID",
                     help="angular source radii asin(rho/s), degrees, e.g. 0.01:5:12:log")
    g.add_argument("--kernel", choices=("ball", "disk"), default="ball",
                   help="source model: optically thin ball (default) or Lambertian disk")
    spec = g.add_mutually_exclusive_group()
    spec.add_argument("--illuminant", default=None, metavar="NAME",
                      help="spectrum of the luminance channel (D65 default, A, F1..F12, "
                           "'blackbody:5000K', CSV); wavelengths default to 32 bins 380-730 nm")
    spec.add_argument("--wavelengths", metavar="START:STOP:N",
                      help="N bins spanning START-STOP, e.g. 400nm:700nm:16")
    mat = p.add_argument_group("material")
    mex = mat.add_mutually_exclusive_group()
    mex.add_argument("--material", default=None, metavar="NAME|CSV",
                     help="named material or CSV wavelength_nm,n,k; default aluminium")
    mex.add_argument("--ior", type=_complex, metavar="N[+Kj]",
                     help="constant complex refractive index, e.g. 0.96+6.69j")
    num = p.add_argument_group("numerics and execution")
    num.add_argument("--resolution", type=int, default=64,
                     help="direction-cosine samples per axis (default 64: a 9 x 16 x 32 "
                          "table takes 75 MB; 128 takes 302 MB)")
    num.add_argument("--model", choices=("rr", "paper"), default="rr")
    num.add_argument("--window", choices=("hann", "blackman-harris", "tukey", "rectangular"),
                     default="hann")
    num.add_argument("--rtol", type=float, default=0.01)
    num.add_argument("--sources-per-chunk", type=int, default=None, metavar="N",
                     help="sources per task (default: all sources of an incidence)")
    num.add_argument("--scheduler", metavar="ADDRESS",
                     help="run on an existing Dask distributed cluster, e.g. tcp://host:8786")
    num.add_argument("--connect-timeout", type=float, default=10.0, metavar="SECONDS",
                     help="how long to try to reach the scheduler (default 10 s)")
    num.add_argument("--workers", type=int, default=None, metavar="N",
                     help="local worker processes (default min(2, cores); 0 = in-process)")
    num.add_argument("--keep-parts", action="store_true",
                     help="keep OUTPUT.parts/ after the table is assembled")
    p.add_argument("-o", "--output", required=True, help="output netCDF table (table.nc)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def _progress(enabled: bool):
    if not enabled:
        return None, lambda: None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(TextColumn("table"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                   TimeRemainingColumn(), transient=True)
    task = bar.add_task("chunks", total=None)
    bar.start()

    def update(done: int, total: int) -> None:
        bar.update(task, completed=done, total=total)

    return update, bar.stop


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from scatterkit.errors import ScatterkitValueError
    from scatterkit.tables import brdf_table

    if args.source_distance is not None and args.source_radius is None:
        raise ScatterkitValueError("--source-distance needs --source-radius (e.g. 1mm)")
    hm = preprocess(args, read_surface(args, args.surface))
    kw = {}
    if args.source_distance is not None:
        kw.update(source_radius_m=args.source_radius, source_distance_m=args.source_distance)
    else:
        deg = np.asarray(args.angular_radius)
        if np.any(deg < 0) or np.any(deg >= 90):
            raise ScatterkitValueError(
                f"angular radii must lie in [0, 90) degrees, got {deg.tolist()}")
        kw.update(source_ratio=np.sin(np.radians(deg)))
    material = args.ior if args.ior is not None else (args.material or "aluminium")
    tick, stop = _progress(not args.quiet and sys.stderr.isatty())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = brdf_table(hm, args.output, theta_i_rad=np.radians(args.theta_i),
                             phi_i_rad=math.radians(args.phi_i), material=material,
                             wavelengths=args.wavelengths, spectrum=args.illuminant or "D65",
                             resolution=args.resolution, kernel=args.kernel, model=args.model,
                             window=args.window, rtol=args.rtol,
                             sources_per_chunk=args.sources_per_chunk,
                             scheduler=args.scheduler, workers=args.workers,
                             connect_timeout_s=args.connect_timeout,
                             keep_parts=args.keep_parts, progress=tick, **kw)
        finally:
            stop()
    for w in caught:
        print(f"scatterkit: warning: {w.message}", file=sys.stderr)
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
