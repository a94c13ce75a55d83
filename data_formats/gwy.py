"""Reader of Gwyddion native ``.gwy`` files, through the ``gwyfile`` package (MIT).

A ``.gwy`` file is a serialised ``GwyContainer`` whose channels are ``GwyDataField`` objects
under the keys ``/N/data`` (N = 0, 1, ...), with the title at ``/N/data/title`` and an optional
mask at ``/N/mask`` (a field of the same size, non-zero where a point is masked). A data field
stores ``xres`` x ``yres`` doubles row by row (``yres`` rows along y), the physical size
``xreal``, ``yreal`` and the units ``si_unit_xy``, ``si_unit_z`` (Gwyddion stores values in SI
base units, so the unit strings are usually ``"m"``). The pitch is ``xreal / xres`` (Gwyddion's
pixel-centred convention: a field of ``xres`` pixels spans ``xreal``).

Specification: Gwyddion user guide, "Gwyddion Native File Format"
(http://gwyddion.net/documentation/user-guide-en/gwyfile-format.html).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from scatterkit.heightmap import HeightMap

from ._common import ReadOptions, check_points, finalize, max_points
from .errors import CorruptFileError, FormatError, MissingDependencyError, SizeLimitError

__all__ = ["read"]

_CHANNEL_KEY = re.compile(r"^/(\d+)/data$")


def _unit_string(unit: Any) -> str:
    """The unit string of a ``GwySIUnit`` (or of a plain string); empty if absent."""
    if unit is None:
        return ""
    if isinstance(unit, str):
        return unit.strip()
    try:
        return str(unit.get("unitstr", "") or "").strip()
    except AttributeError:
        return ""


def _unit_factor(unit: str) -> float | None:
    """Metres per ``unit`` for a length unit, else None (``""``, ``"V"``, ``"deg"``, ...)."""
    from scatterkit.units import length_unit_factor

    if not unit:
        return None
    try:
        return length_unit_factor(unit)
    except ValueError:
        return None


def _load(path: Path) -> Any:
    try:
        import gwyfile
    except ImportError:  # a declared dependency, but be explicit if it is missing
        raise MissingDependencyError(path, "reading .gwy needs the gwyfile package: "
                                     "pip install gwyfile") from None
    limit = 16 * max_points() + (1 << 20)
    size = path.stat().st_size
    if size > limit:
        raise SizeLimitError(path, f"the file has {size} bytes, more than a map within the "
                             "point limit can need; raise SCATTERKIT_MAX_POINTS if genuine")
    data = path.read_bytes()
    if not data.startswith(b"GWYP"):
        raise CorruptFileError(path, "bad header: a Gwyddion file starts with 'GWYP'")
    try:
        return gwyfile.objects.GwyObject.frombuffer(data[4:])
    except RecursionError:
        raise CorruptFileError(path, "malformed Gwyddion file: objects nested too deep") from None
    except Exception as exc:  # gwyfile's parser raises whatever the bytes provoke
        raise CorruptFileError(path, f"malformed Gwyddion file ({type(exc).__name__}: {exc})"
                               ) from None


def _field_array(path: Path, field: Any, what: str) -> np.ndarray:
    """The ``(yres, xres)`` array of a ``GwyDataField``, after checking its size."""
    try:
        xres, yres = int(field["xres"]), int(field["yres"])
        values = np.asarray(field["data"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise CorruptFileError(path, f"the {what} is not a valid GwyDataField") from None
    check_points(path, yres, xres, what=what)
    if values.ndim != 1 or values.size != xres * yres:
        raise CorruptFileError(path, f"the {what} claims {xres} x {yres} points but holds "
                               f"{values.size}")
    return values.reshape(yres, xres)


def _channels(container: Any) -> list[tuple[int, str, Any]]:
    """``(id, title, data field)`` of every channel, by increasing id."""
    found = []
    for key in container:
        m = _CHANNEL_KEY.match(str(key))
        field = container[key]
        if m and hasattr(field, "get") and getattr(field, "name", "") == "GwyDataField":
            number = int(m.group(1))
            title = container.get(f"/{number}/data/title", None)
            found.append((number, str(title) if title else f"channel {number}", field))
    return sorted(found, key=lambda item: item[0])


def _choose(path: Path, channels: list[tuple[int, str, Any]],
            channel: str | int | None) -> tuple[int, str, Any]:
    choices = ", ".join(f"{i}: {title!r}" for i, (_, title, _) in enumerate(channels))
    if channel is None:
        for item in channels:
            if _unit_factor(_unit_string(item[2].get("si_unit_z"))) is not None:
                return item
        return channels[0]
    if isinstance(channel, int) and not isinstance(channel, bool):
        if 0 <= channel < len(channels):
            return channels[channel]
    elif isinstance(channel, str):
        for item in channels:
            if item[1].casefold() == channel.strip().casefold():
                return item
    raise FormatError(path, f"no channel {channel!r} in this Gwyddion file; its channels are "
                      f"{choices}")


def read(path: Path, opts: ReadOptions) -> HeightMap:
    """Read one channel of a Gwyddion ``.gwy`` file.

    Parameters
    ----------
    path : Path
        The ``.gwy`` file.
    opts : ReadOptions
        ``opts.channel``: channel title or index (position in the list of channels ordered by
        their Gwyddion number ``/N/data``). Default: the first channel whose z unit is a
        length (a height channel), else the first channel.

    Returns
    -------
    HeightMap
        Heights in metres, ``heights_m[row=y, col=x]``; points under the channel's mask
        (``/N/mask`` non-zero) are NaN; pitch ``xreal / xres``, ``yreal / yres`` in metres.

    Raises
    ------
    CorruptFileError
        Not a parseable Gwyddion file, or a data field inconsistent with its size.
    FormatError
        No channel of that name or index (the message lists the channels).
    MissingUnitError
        The channel's z unit (or xy unit) is not a length and none was given.
    """
    container = _load(path)
    if getattr(container, "name", None) != "GwyContainer":
        raise CorruptFileError(path, "the file does not hold a GwyContainer (not a data file "
                               "saved by Gwyddion)")
    channels = _channels(container)
    if not channels:
        raise CorruptFileError(path, "the Gwyddion file holds no data channel (/N/data)")
    number, title, field = _choose(path, channels, opts.channel)
    heights = _field_array(path, field, f"channel {title!r}").copy()
    mask_field = container.get(f"/{number}/mask")
    n_masked = 0
    if mask_field is not None and getattr(mask_field, "name", "") == "GwyDataField":
        mask = _field_array(path, mask_field, f"mask of channel {title!r}")
        if mask.shape != heights.shape:
            raise CorruptFileError(path, f"the mask of channel {title!r} has shape {mask.shape}, "
                                   f"the channel {heights.shape}")
        masked = mask > 0
        n_masked = int(masked.sum())
        heights[masked] = np.nan

    z_unit = _unit_string(field.get("si_unit_z"))
    xy_unit = _unit_string(field.get("si_unit_xy"))
    z_factor = _unit_factor(z_unit)
    xy_factor = _unit_factor(xy_unit)
    rows, cols = heights.shape
    pitch = None
    try:
        xreal, yreal = float(field.get("xreal", 1.0)), float(field.get("yreal", 1.0))
    except (TypeError, ValueError):
        raise CorruptFileError(path, f"channel {title!r} has a non-numeric xreal/yreal") from None
    if xy_factor is not None:
        pitch = (xreal / cols * xy_factor, yreal / rows * xy_factor)
    metadata = {
        "channel_id": number,
        "channels": [t for _, t, _ in channels],
        "si_unit_z": z_unit,
        "si_unit_xy": xy_unit,
        "xreal": xreal,
        "yreal": yreal,
        "xoff": field.get("xoff", 0.0),
        "yoff": field.get("yoff", 0.0),
        "masked_points": n_masked,
    }
    return finalize(
        path, heights, opts, fmt="gwy", z_factor_file=z_factor, pitch_file_m=pitch,
        instrument=None, channel=title, metadata=metadata,
    )
