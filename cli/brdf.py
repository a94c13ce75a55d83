"""``scatterkit brdf SURFACE``: the coherence-dependent BRDF lobe of a measured patch.

A thin wrapper of :func:`scatterkit.brdf`; writes a netCDF-4 file (xarray, h5netcdf engine).
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings

from . import _output, _types
from ._args import add_preprocess_options, add_read_options, preprocess, read_surface


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "brdf", help="coherence-dependent BRDF of a surface patch under a natural source",
        description="Compute the BRDF (1/sr) of a measured height map lit by a spherical natural "
                    "source of given radius, distance and spectrum (Steinberg & Yan 2021, Eqs. "
                    "42-44), over a grid of outgoing directions, and write it to netCDF.")
    p.add_argument("surface", help="height-map file")
    add_read_options(p)
    add_preprocess_options(p)
    src = p.add_argument_group("source and geometry")
    src.add_argument("--source-radius", type=_types.length("source"), required=True,
                     metavar="LENGTH", help="source radius, e.g. 8mm")
    src.add_argument("--source-distance", type=_types.length("distance"), required=True,
                     metavar="LENGTH", help="distance to the source centre, e.g. 30cm")
    src.add_argument("--theta-i", type=_types.angle(0, 90), default=0.0, metavar="DEG",
                     help="polar angle of the source direction, degrees in [0, 90) (default 0)")
    src.add_argument("--phi-i", type=_types.angle(), default=0.0, metavar="DEG",
                     help="azimuth of the source direction from the map's x axis, degrees "
                          "(default 0)")
    src.add_argument("--kernel", choices=_types.KERNEL_CHOICES, default="ball",
                     help="source model: optically thin ball (default) or Lambertian disk")
    spec = src.add_mutually_exclusive_group()
    spec.add_argument("--illuminant", default=None, metavar="NAME",
                      help="source spectrum: CIE illuminant (D65, A, F1..F12, LED-B1..), "
                           "'blackbody:5000K' or a CSV file (default D65, over "
                           f"{_types.DEFAULT_WAVELENGTHS_TEXT})")
    spec.add_argument("--wavelength", type=_types.wavelength, metavar="LENGTH",
                      help="a single wavelength, e.g. 550nm (default: "
                           f"{_types.DEFAULT_WAVELENGTHS_TEXT})")
    spec.add_argument("--wavelengths", type=_types.wavelengths, metavar="START:STOP:N|L1,L2,..",
                      help="N bins spanning START-STOP (400nm:700nm:16) or a list "
                           f"(450nm,550nm,650nm) (default: {_types.DEFAULT_WAVELENGTHS_TEXT})")
    mat = p.add_argument_group("material")
    mex = mat.add_mutually_exclusive_group()
    mex.add_argument("--material", default=None, metavar="NAME|CSV",
                     help="named material (aluminium, gold, silver, ...) or a CSV "
                          "wavelength_nm,n,k; default aluminium")
    mex.add_argument("--ior", type=_types.complex_index, metavar="N[+Kj]",
                     help="constant complex refractive index n + i kappa, e.g. 0.96+6.69j "
                          "(default: the --material's)")
    num = p.add_argument_group("output and numerics")
    num.add_argument("--resolution", type=_types.count(2), default=256,
                     help="direction-cosine samples per axis (default 256; memory grows as "
                          "its square, see --force)")
    num.add_argument("--model", choices=_types.MODEL_CHOICES, default="rr",
                     help="normalised form (rr, default) or the paper-literal H.Q form")
    num.add_argument("--polarization", choices=_types.TREATMENT_CHOICES, default=None,
                     help="polarisation and obliquity treatment: auto (default: Church's "
                          "first-order factor on the first-order part, the tangent-plane "
                          "Kirchhoff factor with shadowing on the rest, shared by the Rayleigh "
                          "parameter), church (the paper's C Qbar) or kirchhoff")
    num.add_argument("--window", choices=_types.WINDOW_CHOICES,
                     default="hann", help="window of the reflected field (default hann)")
    num.add_argument("--rtol", type=_types.number(0, 1, lo_open=True, hi_open=True),
                     default=0.01,
                     help="target relative L1 error of the fast route (default 0.01)")
    num.add_argument("--method", choices=_types.BRDF_METHOD_CHOICES, default="levels",
                     help="wave optics: fast route (default) or brute force (small maps only); "
                          "or geometric optics (facets, for a pitch far above the wavelength; "
                          "taken automatically when the wave route cannot run)")
    num.add_argument("--curvature", choices=_types.CURVATURE_CHOICES, default="auto",
                     help="wavefront curvature of the near source: auto (default: applied where "
                          "its phase at the patch edge exceeds 0.1 rad), on, off (the "
                          "far-field model)")
    num.add_argument("--refine", type=int, choices=(1, 2), default=None,
                     help="smoothing grid of the fast route: 2 = twice finer (4x the FFTs, "
                          "more accurate in steep parts of the lobe); default automatic")
    pol = p.add_argument_group("polarimetric output")
    pol.add_argument("--polarimetric", action="store_true",
                     help="also write the 4x4 Mueller-matrix BRDF 'mueller' (wavelength, v, u, "
                          "row, col) in 1/sr, SCATMECH's Stokes convention in the s/p frames "
                          "of docs/polarimetric.md; m00 is 'brdf'; 16x the memory and file "
                          "size of 'brdf' (default: off)")
    pol.add_argument("--stokes", type=_stokes_vector, default=None, metavar="S0,S1,S2,S3",
                     help="an incident Stokes vector, e.g. 1,1,0,0 (s-polarised): also write "
                          "'brdf_stokes' (wavelength, v, u, stokes), the scattered Stokes BRDF "
                          "per unit incident irradiance, 1/sr (default: none)")
    p.add_argument("-o", "--output", required=True, help="output netCDF file (lobe.nc)")
    p.add_argument("--plot", metavar="PNG",
                   help="also draw the hemispherical map (.png, .pdf, .svg; default: none)")
    _output.add_force_option(p)
    p.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing but errors (no summary, progress or warnings)")
    p.set_defaults(func=run)


def _stokes_vector(text: str) -> list[float]:
    """``S0,S1,S2,S3`` -> the incident Stokes vector (checked: S0 > 0, polarisation <= 1)."""
    from scatterkit.errors import ScatterkitValueError
    from scatterkit.mueller import check_stokes

    try:
        values = [float(x) for x in str(text).split(",")]
        check_stokes(values)
    except ValueError as exc:  # ScatterkitValueError included
        msg = str(exc) if isinstance(exc, ScatterkitValueError) else (
            f"a Stokes vector is four numbers S0,S1,S2,S3, got {text!r}")
        raise argparse.ArgumentTypeError(msg) from None
    return values


def _spectral_options(args: argparse.Namespace) -> tuple[object, object]:
    """(wavelengths, spectrum) for scatterkit.brdf from the command-line options."""
    return _sampling(args), args.illuminant


def _sampling(args: argparse.Namespace):
    """The spectral sampling the run will use (the library's default when none is given)."""
    from scatterkit.spectra import SpectralSampling

    if args.wavelength is not None:
        return SpectralSampling.single(args.wavelength)
    return args.wavelengths if args.wavelengths is not None else SpectralSampling.uniform()


def check_source(radius_m: float, distance_m: float) -> None:
    """The source must not enclose the surface: one line in the options' words."""
    from scatterkit.errors import ScatterkitValueError

    if not radius_m < distance_m:
        raise ScatterkitValueError(
            f"--source-radius {_types.typed(radius_m)} must be smaller than --source-distance "
            f"{_types.typed(distance_m)}: the source would enclose the surface")


def _resolution_remedy(args: argparse.Namespace, estimate, n_wl: int) -> str:
    from scatterkit.workload import available_memory_bytes, largest_resolution

    fits = largest_resolution(estimate, n_wl, available_memory_bytes())
    extra = (", leave out --polarimetric" if "the Mueller matrices" in estimate.parts else "")
    return (f"lower --resolution {args.resolution} (about {fits} fits) or use fewer "
            f"wavelengths{extra}, or pass --force to try anyway")


def run(args: argparse.Namespace) -> int:
    # light imports first: a job too large for the machine is refused before the engine loads
    from scatterkit.output import FIGURE_SUFFIXES, NETCDF_SUFFIXES, OutputSpec
    from scatterkit.workload import brdf_estimate, directions_estimate

    check_source(args.source_radius, args.source_distance)
    sampling = _sampling(args)
    n_wl, n_dir = sampling.size, float(args.resolution) ** 2
    quick = directions_estimate(n_dir, n_wl, mueller=args.polarimetric,
                                stokes=args.stokes is not None)
    _output.announce(args, quick, remedy=_resolution_remedy(args, quick, n_wl),
                     long_after_s=float("inf"), large_bytes=float("inf"))
    _output.check(args, OutputSpec(args.output, NETCDF_SUFFIXES, "-o", quick.disk_bytes, "lobe"),
                  OutputSpec(args.plot, FIGURE_SUFFIXES, "--plot", 0, "figure"))
    import scatterkit
    from scatterkit.lobe import lobe_summary
    from scatterkit.source import NaturalSource

    hm = preprocess(args, read_surface(args, args.surface))
    wavelengths, spectrum = _spectral_options(args)
    source = NaturalSource(args.source_radius, args.source_distance,
                           theta_i_rad=math.radians(args.theta_i),
                           phi_i_rad=math.radians(args.phi_i), spectrum=spectrum,
                           kernel=args.kernel)
    material = args.ior if args.ior is not None else (args.material or "aluminium")
    est = brdf_estimate(hm, wavelengths_m=sampling.wavelengths_m, theta_i_rad=source.theta_i_rad,
                        n_directions=n_dir, rtol=args.rtol,
                        source_ratio=args.source_radius / args.source_distance,
                        method=args.method, refine=args.refine, mueller=args.polarimetric,
                        stokes=args.stokes is not None, polarization=args.polarization)
    if est.dominant() in ("the outgoing directions", "the Mueller matrices"):
        remedy = _resolution_remedy(args, est, n_wl)
    else:
        remedy = ("crop or resample the map (--crop, --resample), or pass --force to try "
                  "anyway")
    _output.announce(args, est, remedy=remedy)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = scatterkit.brdf(hm, source, material=material, wavelengths=wavelengths,
                             resolution=args.resolution, model=args.model, window=args.window,
                             rtol=args.rtol, method=args.method, refine=args.refine,
                             curvature=args.curvature,
                             progress=not args.quiet and sys.stderr.isatty(),
                             polarimetric=args.polarimetric, stokes=args.stokes,
                             **({} if args.polarization is None
                                else {"polarization": args.polarization}))
    ds.attrs["command_line"] = getattr(args, "command_line", "")
    _output.save(args.output, lambda p: ds.to_netcdf(p, engine="h5netcdf"), what="lobe")
    if args.plot:
        from scatterkit.viz.lobe_figure import hemisphere_figure

        fig = hemisphere_figure(ds)
        _output.save(args.plot, lambda p: fig.savefig(p, dpi=150), option="--plot",
                     what="figure")
    _output.print_warnings(caught, args)
    if not args.quiet:
        from scatterkit.geometric import route_summary

        print(lobe_summary(ds))
        print(route_summary(ds))
    return 0
