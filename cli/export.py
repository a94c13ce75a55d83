"""``scatterkit export LOBE_OR_TABLE.nc``: write a lobe or a table as Zemax BSDF or CSV.

A thin wrapper of :mod:`scatterkit.exchange` (which documents the angles, the polarisation and
the spectral content written).
"""

from __future__ import annotations

import argparse

from ._args import length


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export", help="export a lobe or table to Zemax tabular BSDF or CSV",
        description="Export a lobe (scatterkit brdf) or a table (scatterkit table) to the Zemax "
                    "OpticStudio tabular BSDF format (ASCII, Monochrome, angles relative to the "
                    "specular direction, TIS per incidence) or to plain CSV. The BRDF is for "
                    "natural incident light and polarisation-blind detection.")
    p.add_argument("input", help="lobe or table netCDF file")
    p.add_argument("--format", choices=("zemax", "csv"), required=True)
    p.add_argument("--wavelength", type=length, metavar="LENGTH",
                   help="zemax: write the BRDF at this wavelength (e.g. 550nm); default the "
                        "luminance-weighted BRDF")
    p.add_argument("--source-index", type=int, default=None, metavar="I",
                   help="zemax: which source size of a table (index along source_ratio)")
    p.add_argument("-o", "--output", required=True, help="output file (.bsdf or .csv)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import xarray as xr

    from scatterkit import exchange
    from scatterkit.errors import ScatterkitValueError

    try:
        ds = xr.load_dataset(args.input, engine="h5netcdf")
    except (OSError, ValueError) as exc:
        raise ScatterkitValueError(f"cannot read {args.input} as a lobe or table: {exc}") from None
    if "brdf" not in ds:
        raise ScatterkitValueError(f"{args.input} holds no 'brdf' variable: not a lobe or table")
    if args.format == "zemax":
        info = exchange.write_zemax(ds, args.output, wavelength_m=args.wavelength,
                                    source_index=args.source_index)
        summary = (f"wrote Zemax BSDF {args.output}: {info['aoi_deg'].size} incidence(s) x "
                   f"{info['azimuth_deg'].size} azimuths x {info['radial_deg'].size} radial "
                   f"angles, TIS {', '.join(f'{t:.4g}' for t in info['tis'][:6])}")
    else:
        n = exchange.write_csv(ds, args.output)
        summary = f"wrote CSV {args.output}: {n} rows"
    if not args.quiet:
        print(summary)
    return 0
