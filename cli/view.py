"""``scatterkit view LOBE.nc [LOBE2.nc ...]``: 3D lobes (pyvista), interactive or off-screen.

A thin wrapper of :mod:`scatterkit.viz.lobe3d`: an interactive window with key bindings, a PNG
rendered off-screen (``--screenshot``) or a self-contained vtk.js page (``--html``).
"""

from __future__ import annotations

import argparse
import re

from ._args import length


def _size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or min(int(m.group(1)), int(m.group(2))) < 16:
        raise argparse.ArgumentTypeError(f"--size must be WIDTHxHEIGHT in pixels, e.g. 1200x900, "
                                         f"got {text!r}")
    return int(m.group(1)), int(m.group(2))


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view", help="show BRDF lobes in 3D (interactive, --screenshot PNG or --html page)",
        description="Draw lobe files from `scatterkit brdf` as closed surfaces whose radius is "
                    "the BRDF in each outgoing direction, with the incident arrow, the mirror "
                    "direction, the mean plane and the height map. Several files are shown side "
                    "by side with linked cameras. Keys: m scale, c colour, n/b wavelength.")
    p.add_argument("lobes", nargs="+", metavar="LOBE.nc", help="lobe file(s)")
    p.add_argument("--scale", choices=("linear", "log", "normalized"), default="log",
                   help="radius: BRDF in 1/sr, decades above peak/10^DECADES (default), or "
                        "BRDF / peak")
    p.add_argument("--decades", type=float, default=4.0,
                   help="dynamic range of the log scale (default 4)")
    p.add_argument("--color", choices=("srgb", "luminance"), default="srgb",
                   help="reflected sRGB colour (default) or a colour map of log luminance")
    p.add_argument("--wavelength", type=length, metavar="LENGTH",
                   help="show the BRDF at this wavelength of the file (e.g. 550nm) instead of "
                        "the luminance-weighted BRDF")
    surf = p.add_mutually_exclusive_group()
    surf.add_argument("--surface", metavar="SURFACE",
                      help="height map drawn as a patch (default: the lobe's surface_file when "
                           "it exists)")
    surf.add_argument("--no-surface", action="store_true", help="draw no height-map patch")
    p.add_argument("--screenshot", metavar="PNG", help="render off-screen to this PNG")
    p.add_argument("--size", type=_size, default=(1200, 900), metavar="WxH",
                   help="image or window size in pixels (default 1200x900)")
    p.add_argument("--html", metavar="HTML", help="write a self-contained interactive page")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from scatterkit.viz import lobe3d
    from scatterkit.viz._lobe_data import brdf_quantity, open_lobe

    datasets = [open_lobe(path) for path in args.lobes]
    for path, ds in zip(args.lobes, datasets, strict=True):
        try:
            brdf_quantity(ds, args.wavelength)
        except ValueError as exc:
            raise type(exc)(f"{path}: {exc}") from None
    interactive = not (args.screenshot or args.html)
    if interactive and not lobe3d.has_display():
        from scatterkit.errors import ScatterkitValueError

        raise ScatterkitValueError(
            "no display for an interactive window; use --screenshot out.png or --html out.html")
    surface = False if args.no_surface else args.surface
    options = dict(scale=args.scale, color=args.color, wavelength_m=args.wavelength,
                   surface=surface, decades=args.decades)
    if args.screenshot:
        img = lobe3d.screenshot(datasets, args.screenshot, size=args.size, **options)
        if not args.quiet:
            print(f"wrote {args.screenshot}: {img.shape[1]} x {img.shape[0]} px")
    if args.html:
        lobe3d.export_html(datasets, args.html, size=args.size, **options)
        if not args.quiet:
            print(f"wrote {args.html}")
    if interactive:
        lobe3d.show(datasets, size=args.size, **options)
    return 0
