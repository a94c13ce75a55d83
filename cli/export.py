"""``scatterkit export RESULT.nc``: write a lobe, table or flatland result as Zemax BSDF or CSV.

A thin wrapper of :mod:`scatterkit.exchange` (which documents the angles, the polarisation and
the spectral content written).
"""

from __future__ import annotations

import argparse

from . import _output, _products, _types

#: Output suffixes by format.
SUFFIXES = {"zemax": (".bsdf",), "csv": (".csv",)}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export", help="export a lobe, table or flatland result to Zemax tabular BSDF or CSV",
        description="Export a lobe (scatterkit brdf) or a table (scatterkit table) to the Zemax "
                    "OpticStudio tabular BSDF format (ASCII, Monochrome, angles relative to the "
                    "specular direction, TIS per incidence) or to plain CSV; a flatland result "
                    "(scatterkit flatland, validate flatland) to CSV. The BRDF is for "
                    "natural incident light and polarisation-blind detection.")
    p.add_argument("input", help="lobe, table or flatland netCDF file")
    p.add_argument("--format", choices=("zemax", "csv"), required=True,
                   help="zemax (.bsdf) or csv (.csv)")
    p.add_argument("--wavelength", type=_types.wavelength, metavar="LENGTH",
                   help="zemax: write the BRDF at this wavelength (e.g. 550nm; default: the "
                        "luminance-weighted BRDF)")
    _products.add_entry_options(
        p, source_help="for a table: which source size (index along source_ratio, from 0); "
                       "zemax needs one where the table has several (default: the only one)")
    p.add_argument("-o", "--output", required=True, help="output file (.bsdf or .csv)")
    _output.add_force_option(p)
    p.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing but errors (no summary, progress or warnings)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from scatterkit import exchange
    from scatterkit.errors import ScatterkitValueError
    from scatterkit.output import OutputSpec
    from scatterkit.progress import ProgressBar, progress_enabled
    from scatterkit.workload import export_estimate

    _output.check(args, OutputSpec(args.output, SUFFIXES[args.format], "-o", 0,
                                   f"{args.format} export"))
    kinds = ("lobe", "table", "flatland")
    ds, kind = _products.open_result(args.input, args, kinds, entry=False)
    if kind == "flatland" and args.format == "zemax":
        raise ScatterkitValueError(
            f"{args.input} is a flatland result (a curve in the plane of incidence, no "
            "azimuths): export it with --format csv")
    if kind == "table" and args.format == "csv" and args.source_index is not None:
        n = ds.sizes["source_ratio"]
        if not 0 <= args.source_index < n:
            raise ScatterkitValueError(f"--source-index {args.source_index} is outside the "
                                       f"table's {n} sources (0..{n - 1})")
        ds = ds.isel(source_ratio=[args.source_index])
    est = export_estimate(ds, kind, args.format)
    _output.check(args, OutputSpec(args.output, SUFFIXES[args.format], "-o", est.disk_bytes,
                                   f"{args.format} export"))
    _output.announce(args, est, remedy="export one entry of the table (--theta-i, "
                                       "--source-index), or pass --force to try anyway")
    if args.format == "zemax":
        info = {}

        def write(path) -> None:
            info.update(exchange.write_zemax(
                ds, path, wavelength_m=args.wavelength,
                source_index=args.source_index if kind == "table" else None))

        _output.save(args.output, write, what="Zemax BSDF")
        summary = (f"wrote Zemax BSDF {args.output}: {info['aoi_deg'].size} incidence(s) x "
                   f"{info['azimuth_deg'].size} azimuths x {info['radial_deg'].size} radial "
                   f"angles, TIS {', '.join(f'{t:.4g}' for t in info['tis'][:6])}")
    else:
        rows = []
        with ProgressBar("export", enabled=progress_enabled(args.quiet), unit="blocks") as bar:
            _output.save(args.output, lambda p: rows.append(exchange.write_csv(ds, p,
                                                                                progress=bar)),
                         what="CSV export")
        summary = f"wrote CSV {args.output}: {rows[-1]} rows"
    if not args.quiet:
        print(summary)
        skipped = [v for v in ("mueller", "brdf_stokes") if v in ds.data_vars]
        if skipped:  # issue 15: polarimetric lobes and tables
            print(f"note: {' and '.join(skipped)} (polarimetric) not exported: the "
                  f"{'Zemax tabular BSDF' if args.format == 'zemax' else 'CSV'} holds the "
                  "natural-light, polarisation-blind BRDF (mueller[..., 0, 0]) only")
    return 0
