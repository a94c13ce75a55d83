"""A summary of a height map: provenance of its units, height statistics, ISO 25178 parameters.

This is the report that ``scatterkit info`` prints; its dict form is the ``--json`` schema.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ScatterkitValueError
from .heightmap import HeightMap, level
from .roughness import ISO25178_PARAMETERS, height_parameters, sdq, spatial_parameters

__all__ = ["describe"]


def _num(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def describe(hm: HeightMap, *, level_plane: bool = True) -> dict:
    """Summarise a height map as a JSON-ready dict.

    Parameters
    ----------
    hm : HeightMap
        The map.
    level_plane : bool
        Remove the least-squares mean plane before the ISO 25178 parameters (default True).

    Returns
    -------
    dict
        Keys ``shape`` ([rows, cols]), ``pitch_m`` ([dx, dy], metres), ``size_m``,
        ``z_unit_source``, ``pitch_source``, ``missing_points``, ``height_m`` (``mean``,
        ``std``, ``min``, ``max`` in metres, ignoring NaN), ``iso25178`` (``Sa``, ``Sq``,
        ``Ssk``, ``Sku``, ``Sp``, ``Sv``, ``Sz``, ``Sal``, ``Str``, ``Sdq``; metres where they
        have a unit), and provenance (``file``, ``format``, ``instrument``, ``channel``).
        Values that cannot be computed are None.
    """
    h = hm.heights_m
    valid = np.isfinite(h)
    stats = {"mean": None, "std": None, "min": None, "max": None}
    if valid.any():
        v = h[valid]
        stats = {"mean": _num(v.mean()), "std": _num(v.std()), "min": _num(v.min()),
                 "max": _num(v.max())}
    # every key is always present; a parameter that cannot be computed (all points missing,
    # a map too small for the ACF or the central differences of Sdq) is None
    iso: dict[str, float | None] = dict.fromkeys(ISO25178_PARAMETERS)
    leveled = False
    if valid.any():
        leveled = level_plane and valid.sum() >= 3
        work = level(hm, degree=1) if leveled else hm
        values: dict[str, float] = height_parameters(work)
        for part in (spatial_parameters, lambda m: {"Sdq": sdq(m)}):
            try:
                values.update(part(work))
            except ScatterkitValueError:
                pass
        iso.update({k: _num(values[k]) for k in ISO25178_PARAMETERS if k in values})
    return {
        "file": hm.source,
        "format": hm.format,
        "instrument": hm.instrument,
        "channel": hm.channel,
        "shape": list(hm.shape),
        "pitch_m": [hm.pitch_x_m, hm.pitch_y_m],
        "size_m": list(hm.size_m),
        "z_unit_source": hm.z_unit_source,
        "pitch_source": hm.pitch_source,
        "missing_points": hm.missing_points,
        "height_m": stats,
        "leveled": bool(leveled),
        "iso25178": iso,
    }
