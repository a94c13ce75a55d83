"""Argument types shared by the sub-commands (lengths with units, angles, ranges)."""

from __future__ import annotations

import argparse

from scatterkit.errors import ScatterkitValueError
from scatterkit.units import parse_length, parse_length_pair


def length(text: str) -> float:
    """argparse type: a length with a unit, returned in metres."""
    try:
        return parse_length(text)
    except ScatterkitValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def length_pair(text: str) -> tuple[float, float]:
    """argparse type: ``DX`` or ``DX,DY`` with units, returned in metres."""
    try:
        return parse_length_pair(text)
    except ScatterkitValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_read_options(parser: argparse.ArgumentParser) -> None:
    """The options every command that reads a surface file accepts."""
    parser.add_argument("--pitch", type=length_pair, metavar="DX[,DY]",
                        help="pixel pitch with unit, e.g. 0.25um or 0.25um,0.5um "
                             "(overrides the file)")
    parser.add_argument("--z-unit", metavar="UNIT",
                        help="unit of the stored heights (nm, um, mm, m); required where the "
                             "file does not state it")
    parser.add_argument("--xy-unit", metavar="UNIT",
                        help="unit of x, y coordinates of point lists that carry none")
    parser.add_argument("--channel", metavar="NAME|INDEX",
                        help="channel of a multi-channel file (default: the height channel)")


def read_surface(args: argparse.Namespace, path: str):  # noqa: ANN201
    """Read ``path`` with the common read options of ``args``."""
    from scatterkit.data_formats import read

    channel = args.channel
    if channel is not None and channel.isdigit():
        channel = int(channel)
    return read(path, pitch=args.pitch, z_unit=args.z_unit, channel=channel,
                xy_unit=args.xy_unit)
