"""``scatterkit plot LOBE.nc -o fig.png``: matplotlib figures of a lobe file.

A thin wrapper of :mod:`scatterkit.viz.lobe_figure`: the hemispherical map (Steinberg & Yan
2021, Figs. 4-6), in-plane / cross-plane cuts, or the spectrum at one direction.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ._args import length

_FORMATS = (".png", ".pdf", ".svg")


def _direction(text: str) -> tuple[float, float]:
    try:
        theta, phi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--direction must be THETA,PHI in degrees, e.g. 30,180, got {text!r}") from None
    if not 0.0 <= theta < 90.0:
        raise argparse.ArgumentTypeError(f"--direction theta must be in [0, 90) deg, got {theta}")
    return theta, phi


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot", help="figures of a lobe file: hemispherical map, cuts, spectrum (png/pdf/svg)",
        description="Draw a lobe file from `scatterkit brdf` with matplotlib.")
    p.add_argument("lobe", metavar="LOBE.nc", help="lobe file")
    p.add_argument("-o", "--output", required=True, help="figure file: .png, .pdf or .svg")
    p.add_argument("--kind", choices=("hemisphere", "cuts", "spectrum"), default="hemisphere",
                   help="hemispherical map (default), in-plane / cross-plane cuts, or the "
                        "spectrum at one direction")
    p.add_argument("--linear", action="store_true",
                   help="hemisphere: linear normalised scale instead of log")
    p.add_argument("--decades", type=float, default=4.0,
                   help="hemisphere: decades shown on the log scale (default 4)")
    p.add_argument("--wavelength", type=length, metavar="LENGTH",
                   help="hemisphere / cuts: the BRDF at this wavelength instead of luminance")
    p.add_argument("--direction", type=_direction, metavar="THETA,PHI",
                   help="spectrum: outgoing direction in degrees (default the mirror direction)")
    p.add_argument("--reference", metavar="CSV",
                   help="cuts: reference curve, CSV of angle_deg,brdf_per_sr (in-plane)")
    p.add_argument("--dpi", type=int, default=150, help="resolution of PNG output (default 150)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def _reference(path: str):
    import numpy as np

    from scatterkit.errors import ScatterkitValueError

    try:
        data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise ScatterkitValueError(f"{path}: cannot read a reference curve: {exc}") from None
    if data.shape[1] < 2:
        raise ScatterkitValueError(f"{path}: expected two columns angle_deg,brdf_per_sr")
    return data[:, 0], data[:, 1]


def run(args: argparse.Namespace) -> int:
    from scatterkit.errors import ScatterkitValueError
    from scatterkit.viz import lobe_figure
    from scatterkit.viz._lobe_data import open_lobe

    suffix = Path(args.output).suffix.lower()
    if suffix not in _FORMATS:
        raise ScatterkitValueError(
            f"-o {args.output}: the figure format must be one of {', '.join(_FORMATS)}")
    ds = open_lobe(args.lobe)
    if args.kind == "hemisphere":
        fig = lobe_figure.hemisphere_figure(ds, log=not args.linear,
                                            dynamic_range=10.0 ** args.decades,
                                            wavelength_m=args.wavelength)
    elif args.kind == "cuts":
        ref = _reference(args.reference) if args.reference else None
        fig = lobe_figure.cuts_figure(ds, wavelength_m=args.wavelength, reference=ref)
    else:
        theta, phi = args.direction if args.direction else (None, None)
        fig = lobe_figure.spectrum_figure(ds, theta_deg=theta, phi_deg=phi)
    fig.savefig(args.output, dpi=args.dpi)
    if not args.quiet:
        print(f"wrote {args.output}")
    return 0
