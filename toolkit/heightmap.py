"""Height maps of measured surfaces, and their pre-processing.

A :class:`HeightMap` is the one domain object that every reader returns and every analysis
consumes: heights in metres on a regular grid, with the pixel pitch along each axis and a record
of where each unit came from. The pre-processing steps (outlier removal, form removal, filling of
missing points, cropping, resampling, tapering) are plain functions that return a new map.

Conventions
-----------
``heights_m[row, col]``: rows run along y, columns along x. The sample at ``[i, j]`` sits at
``x = j * pitch_x_m``, ``y = i * pitch_y_m``. NaN marks a point that was not measured.
"""

from __future__ import annotations

import dataclasses
import types
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .errors import ScatterkitValueError

__all__ = [
    "DESPIKE_THRESHOLD",
    "FILL_METHODS",
    "FILL_WARN_FRACTION",
    "UNIT_SOURCES",
    "WINDOW_METHODS",
    "HeightMap",
    "SteepSteps",
    "crop",
    "despike",
    "fill_missing",
    "level",
    "resample",
    "source_sha256",
    "steep_steps",
    "taper",
    "window_2d",
]

#: How a unit (height or pitch) was known.
UNIT_SOURCES = ("file", "assumed", "user")
UnitSource = Literal["file", "assumed", "user"]


def _frozen_mapping(value: Mapping[str, Any] | None) -> Mapping[str, Any]:
    return types.MappingProxyType(dict(value or {}))


@dataclass(frozen=True, eq=False)
class HeightMap:
    """A measured (or synthetic) surface height map on a regular grid.

    Parameters
    ----------
    heights_m : (rows, cols) ndarray of float
        Heights in metres; NaN marks points not measured. Rows run along y, columns along x.
        Stored as a read-only float64 array.
    pitch_x_m, pitch_y_m : float
        Sample spacing along x (between columns) and along y (between rows), in metres.
        They may differ.
    source : str, optional
        File the map was read from.
    format : str, optional
        Name of the file format (e.g. ``"x3p"``).
    instrument : str, optional
        Instrument or software that wrote the file, as the file states it.
    channel : str, optional
        Name of the data channel that was read (for multi-channel files).
    z_unit_source, pitch_source : {"file", "assumed", "user"}
        How the height unit and the pitch were known: stated in the file, assumed by a reader
        from the format's specification, or given by the user.
    metadata : mapping, optional
        Further metadata as the file gave it (read-only).

    Examples
    --------
    >>> import numpy as np
    >>> hm = HeightMap(np.zeros((4, 8)), 1e-6, 2e-6)
    >>> hm.shape, hm.size_m
    ((4, 8), (8e-06, 8e-06))
    """

    heights_m: np.ndarray
    pitch_x_m: float
    pitch_y_m: float
    source: str | None = None
    format: str | None = None
    instrument: str | None = None
    channel: str | None = None
    z_unit_source: UnitSource = "user"
    pitch_source: UnitSource = "user"
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        h = np.asarray(self.heights_m)
        if np.iscomplexobj(h):
            raise ScatterkitValueError("heights_m must be real; got a complex array")
        if h.ndim == 1:
            h = h[np.newaxis, :]
        if h.ndim != 2:
            raise ScatterkitValueError(
                f"heights_m must be a 2-D array (rows, cols); got shape {h.shape}"
            )
        if h.size == 0:
            raise ScatterkitValueError(f"heights_m is empty (shape {h.shape})")
        h = np.array(h, dtype=np.float64, copy=True)
        h[~np.isfinite(h)] = np.nan
        h.setflags(write=False)
        object.__setattr__(self, "heights_m", h)
        for name in ("pitch_x_m", "pitch_y_m"):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ScatterkitValueError(f"{name} must be a number, got {value!r}") from None
            if not (np.isfinite(value) and value > 0):
                raise ScatterkitValueError(f"{name} must be positive and finite, got {value!r} m")
            object.__setattr__(self, name, value)
        for name in ("z_unit_source", "pitch_source"):
            if getattr(self, name) not in UNIT_SOURCES:
                raise ScatterkitValueError(
                    f"{name} must be one of {UNIT_SOURCES}, got {getattr(self, name)!r}"
                )
        object.__setattr__(self, "metadata", _frozen_mapping(self.metadata))

    # -- derived quantities -------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.heights_m.shape  # type: ignore[return-value]

    @property
    def pitch_m(self) -> tuple[float, float]:
        """``(pitch_x_m, pitch_y_m)`` in metres."""
        return (self.pitch_x_m, self.pitch_y_m)

    @property
    def size_m(self) -> tuple[float, float]:
        """Physical size ``(cols * pitch_x_m, rows * pitch_y_m)`` in metres."""
        rows, cols = self.shape
        return (cols * self.pitch_x_m, rows * self.pitch_y_m)

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask, True where a height was measured."""
        return np.isfinite(self.heights_m)

    @property
    def missing_points(self) -> int:
        """Number of points not measured (NaN)."""
        return int(self.heights_m.size - np.count_nonzero(self.valid))

    @property
    def is_profile(self) -> bool:
        """True for a single line profile (one row)."""
        return self.shape[0] == 1

    @property
    def x_m(self) -> np.ndarray:
        """Column positions in metres, shape (cols,)."""
        return np.arange(self.shape[1]) * self.pitch_x_m

    @property
    def y_m(self) -> np.ndarray:
        """Row positions in metres, shape (rows,)."""
        return np.arange(self.shape[0]) * self.pitch_y_m

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickle support (for process pools): the read-only metadata view is rebuilt."""
        return (HeightMap, (np.array(self.heights_m), self.pitch_x_m, self.pitch_y_m,
                            self.source, self.format, self.instrument, self.channel,
                            self.z_unit_source, self.pitch_source, dict(self.metadata)))

    def replace(self, **changes: Any) -> HeightMap:
        """Return a copy with some fields replaced (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def with_heights(self, heights_m: np.ndarray, **changes: Any) -> HeightMap:
        """Return a copy with new heights (same pitch and metadata unless changed)."""
        return dataclasses.replace(self, heights_m=heights_m, **changes)

    def __repr__(self) -> str:
        rows, cols = self.shape
        return (
            f"HeightMap({rows}x{cols}, pitch=({self.pitch_x_m:.4g}, {self.pitch_y_m:.4g}) m, "
            f"missing={self.missing_points}, format={self.format!r})"
        )


def _require_valid(hm: HeightMap) -> np.ndarray:
    valid = hm.valid
    if not valid.any():
        raise ScatterkitValueError(
            "the height map has no measured points (all NaN); check the channel or the mask"
        )
    return valid


# -- form removal -----------------------------------------------------------------------------
def _poly_terms(x: np.ndarray, y: np.ndarray, degree: int) -> np.ndarray:
    terms = [x**i * y ** (d - i) for d in range(degree + 1) for i in range(d + 1)]
    return np.stack(terms, axis=-1)


def source_sha256(surface: HeightMap) -> str:
    """SHA-256 digest (hex) of the file a height map was read from, for provenance.

    Parameters
    ----------
    surface : HeightMap
        The map; its ``source`` names the file it came from.

    Returns
    -------
    str
        The digest of the file's bytes, or ``""`` when the map has no source or the file is no
        longer there (a synthetic map, or a file moved since it was read).
    """
    import hashlib
    from pathlib import Path

    path = surface.source
    if not path or not Path(path).is_file():
        return ""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def level(
    hm: HeightMap,
    *,
    degree: int = 1,
    weights: np.ndarray | None = None,
) -> HeightMap:
    """Remove the least-squares polynomial form (a plane by default).

    Parameters
    ----------
    hm : HeightMap
        Map to level; missing points are ignored in the fit and stay missing.
    degree : int, optional
        Total degree of the polynomial in x and y: 0 removes the mean, 1 (default) a plane,
        2 a quadric, and so on up to 6.
    weights : (rows, cols) ndarray, optional
        Non-negative fit weights (e.g. the squared window of the BRDF engine). Default uniform.

    Returns
    -------
    HeightMap
        The map with the fitted form subtracted; the fitted surface has zero weighted mean
        residual and, for ``degree >= 1``, zero weighted mean slope.

    Notes
    -----
    Minimises :math:`\\sum_{mn} w_{mn}\\,(h_{mn} - p(x_n, y_m))^2`. Coordinates are centred and
    scaled to [-1, 1] before the fit so that high degrees stay well conditioned.
    """
    if not (0 <= int(degree) <= 6):
        raise ScatterkitValueError(f"degree must be an integer in 0..6, got {degree!r}")
    degree = int(degree)
    valid = _require_valid(hm)
    rows, cols = hm.shape
    x = np.linspace(-1.0, 1.0, cols) if cols > 1 else np.zeros(1)
    y = np.linspace(-1.0, 1.0, rows) if rows > 1 else np.zeros(1)
    xx, yy = np.meshgrid(x, y)
    if rows == 1:  # a profile: a polynomial in x only
        basis = np.stack([xx**d for d in range(degree + 1)], axis=-1)
    else:
        basis = _poly_terms(xx, yy, degree)
    w = np.ones(hm.shape) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != hm.shape:
        raise ScatterkitValueError(f"weights must have shape {hm.shape}, got {w.shape}")
    if np.any(w < 0) or not np.all(np.isfinite(w)):
        raise ScatterkitValueError("weights must be finite and non-negative")
    use = valid & (w > 0)
    n_terms = basis.shape[-1]
    if np.count_nonzero(use) < n_terms:
        raise ScatterkitValueError(
            f"a degree-{degree} fit needs at least {n_terms} weighted valid points, "
            f"the map has {np.count_nonzero(use)}"
        )
    sw = np.sqrt(w[use])
    a = basis[use] * sw[:, None]
    b = hm.heights_m[use] * sw
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    form = basis @ coef
    return hm.with_heights(hm.heights_m - form)


#: fill_missing warns when it fills more than this fraction of the map.
FILL_WARN_FRACTION = 0.10


# -- missing points ---------------------------------------------------------------------------
def _fill_mean(h: np.ndarray, missing: np.ndarray) -> np.ndarray:
    h[missing] = np.mean(h[~missing])
    return h


def _fill_nearest(h: np.ndarray, missing: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    _, (ii, jj) = ndimage.distance_transform_edt(missing, return_indices=True)
    return h[ii, jj]


def _fill_biharmonic(h: np.ndarray, missing: np.ndarray) -> np.ndarray:
    from skimage.restoration import inpaint_biharmonic

    valid = ~missing
    offset = float(np.mean(h[valid]))
    scale = float(np.std(h[valid])) or 1.0
    work = np.where(valid, (h - offset) / scale, 0.0)
    return inpaint_biharmonic(work, missing) * scale + offset


#: Ways of filling unmeasured points by name (colour-science's ``*_METHODS`` pattern):
#: name -> ``f(heights_m, missing) -> heights_m``, heights in metres, ``missing`` a boolean
#: mask of the same shape (the first entry is :func:`fill_missing`'s default).
FILL_METHODS: dict[str, Any] = {
    "biharmonic": _fill_biharmonic,
    "nearest": _fill_nearest,
    "mean": _fill_mean,
}


def fill_missing(hm: HeightMap, *, method: Literal["biharmonic", "nearest", "mean"] = "biharmonic"
                 ) -> HeightMap:
    """Fill points that were not measured.

    Parameters
    ----------
    hm : HeightMap
        Map with NaN at missing points.
    method : {"biharmonic", "nearest", "mean"}
        ``"biharmonic"`` (default) solves the biharmonic equation over the holes
        (scikit-image's ``inpaint_biharmonic``): smooth, continuous in value and slope.
        ``"nearest"`` copies the nearest measured height; ``"mean"`` uses the mean height.

    Returns
    -------
    HeightMap
        A map without NaN. ``metadata["filled_points"]`` records how many points were filled.

    Warns
    -----
    ScatterkitWarning
        When more than ``FILL_WARN_FRACTION`` (10 %) of the map is filled: the result is then
        largely interpolated, not measured.
    """
    from .errors import ScatterkitWarning

    valid = _require_valid(hm)
    missing = ~valid
    n_missing = int(missing.sum())
    if n_missing == 0:
        return hm
    if n_missing > FILL_WARN_FRACTION * missing.size:
        warnings.warn(
            f"filling {n_missing} of {missing.size} points ({100 * n_missing / missing.size:.1f} "
            f"%) by {method} interpolation: most of the result is not measured; crop to the "
            "measured region instead (--crop) where the holes are not small",
            ScatterkitWarning, stacklevel=2)
    try:
        fill = FILL_METHODS[method]
    except KeyError:
        raise ScatterkitValueError(
            f"unknown fill method {method!r}; expected one of {', '.join(FILL_METHODS)}"
        ) from None
    h = fill(hm.heights_m.copy(), missing)
    meta = dict(hm.metadata)
    meta["filled_points"] = meta.get("filled_points", 0) + n_missing
    return hm.with_heights(h, metadata=meta)


# -- outliers ---------------------------------------------------------------------------------
#: Default threshold of :func:`despike`, in robust standard deviations of the residual.
DESPIKE_THRESHOLD = 6.0
#: Largest blob (side, pixels) that the second pass of :func:`despike` removes.
DESPIKE_MAX_BLOB = 3
#: Points whose neighbourhoods are sorted at once (bounds the (24, block) work array, 100 MB).
_DESPIKE_BLOCK_POINTS = 1 << 19


def _order_stats(h: np.ndarray, radius: int, ranks: tuple[tuple[int, int], ...]
                 ) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Order statistics of the measured neighbours in the (2 radius + 1)^2 window (centre
    excluded) of every point.

    ``ranks`` are ``(from_low, from_high)`` pairs: ``(1, 0)`` is the second-lowest measured
    neighbour, ``(0, 1)`` the second-highest (0-based from either end). Returns the median of
    the measured neighbours, one array per rank (NaN where fewer neighbours than the rank
    needs) and the number of measured neighbours. Computed in row blocks.
    """
    rows, cols = h.shape
    offsets = [(di, dj) for di in range(-radius, radius + 1)
               for dj in range(-radius, radius + 1) if (di, dj) != (0, 0)]
    size = len(offsets)
    padded = np.pad(h, radius, constant_values=np.nan)
    med = np.full(h.shape, np.nan)
    picks = [np.full(h.shape, np.nan) for _ in ranks]
    count = np.zeros(h.shape, dtype=np.int16)
    step = max(1, _DESPIKE_BLOCK_POINTS // max(cols, 1))
    for r0 in range(0, rows, step):
        r1 = min(rows, r0 + step)
        stack = np.stack([padded[radius + r0 + di:radius + r1 + di,
                                 radius + dj:radius + cols + dj] for di, dj in offsets])
        n = np.isfinite(stack).sum(axis=0)
        count[r0:r1] = n
        stack.sort(axis=0)  # NaN sort last: the n measured values come first

        def pick(k: np.ndarray, stack: np.ndarray = stack) -> np.ndarray:
            return np.take_along_axis(stack, np.clip(k, 0, size - 1)[None], axis=0)[0]

        med[r0:r1] = np.where(n > 0, 0.5 * (pick((n - 1) // 2) + pick(n // 2)), np.nan)
        for out, (lo, hi) in zip(picks, ranks, strict=True):
            k = lo + np.zeros_like(n) if hi == 0 else n - 1 - hi
            out[r0:r1] = np.where(n > lo + hi, pick(k), np.nan)
    return med, picks, count


def _robust_scale(r: np.ndarray) -> float:
    """1.4826 MAD of ``r`` (the standard deviation for Gaussian data); the mean absolute
    deviation times sqrt(pi/2) where more than half of the values are equal (quantised data)."""
    if r.size == 0:
        return 0.0
    centre = float(np.median(r))
    dev = np.abs(r - centre)
    mad = float(np.median(dev))
    if mad > 0:
        return 1.4826 * mad
    return 1.2533 * float(dev.mean())


def _second_differences(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Second differences :math:`h - (h_a + h_b)/2` across the 4 opposite-neighbour pairs
    (along x, y and both diagonals), shape (4, rows, cols), NaN where a partner is missing;
    and the range (max - min) of the measured 8-neighbours."""
    padded = np.pad(h, 1, constant_values=np.nan)
    rows, cols = h.shape

    def at(di: int, dj: int) -> np.ndarray:
        return padded[1 + di:1 + rows + di, 1 + dj:1 + cols + dj]

    d2 = np.stack([h - 0.5 * (at(-di, -dj) + at(di, dj))
                   for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1))])
    ring = np.stack([at(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN neighbourhoods
        spread = np.nanmax(ring, axis=0) - np.nanmin(ring, axis=0)
    return d2, spread


def despike(hm: HeightMap, *, threshold: float = DESPIKE_THRESHOLD,
            max_blob: int = DESPIKE_MAX_BLOB) -> HeightMap:
    """Mark isolated outliers (spikes, dropouts, small blobs) as not measured.

    Two median-based neighbour tests, each run once; :math:`\\hat\\sigma` is a robust
    standard deviation (1.4826 times the median absolute deviation over the whole map).

    1. *Single points.* For each of the four opposite-neighbour pairs (along x, y and the two
       diagonals) with both partners measured, the second difference
       :math:`d = h - (h_a + h_b)/2` (zero on any plane, so slopes do not matter). A point with
       at least two such pairs is an outlier when all its :math:`d` have one sign and the
       smallest :math:`|d|` exceeds :math:`k\\hat\\sigma_d` (the scale of all second
       differences) and 1.5 times the range of its measured 8-neighbours.
    2. *Blobs* up to ``max_blob`` x ``max_blob`` pixels. In the 5 x 5 window (at least 20 of the
       24 neighbours measured), :math:`r = h - \\mathrm{med}_{24}`; a point is *strong* when
       :math:`|r| > k\\hat\\sigma_r` and :math:`|r|` exceeds 8 times the spread between the
       9th-lowest and 9th-highest neighbour (robust to 8 outliers on one side; 5.1 sigma for
       Gaussian roughness), *weak* when :math:`|r| > k\\hat\\sigma_r/2`. An 8-connected group
       of weak points of one sign that holds a strong one and spans at most ``max_blob``
       pixels along both axes is an outlier; larger groups (lines, scratches, the rim of a
       large pit) stay.

    Parameters
    ----------
    hm : HeightMap
        The map (heights in metres, NaN where not measured).
    threshold : float
        :math:`k`, in robust standard deviations; default 6, where Gaussian roughness has a
        false-alarm rate below 1e-8 per point.
    max_blob : int
        Largest blob side (pixels) of the second test, 0..5; 0 turns that test off.

    Returns
    -------
    HeightMap
        The map with the outliers set to NaN. ``metadata["despiked_points"]`` counts them
        (added to any earlier count) and ``metadata["despike_threshold_m"]`` is the height
        threshold :math:`k\\hat\\sigma_d` of the first test, in metres.

    Notes
    -----
    What stays: planes and steep smooth slopes (second differences vanish), walls and
    terraces (the pair along the edge has a small second difference), features one pixel wide
    that run in a line, their ends included (the pair along the line; and the group is long),
    pits and peaks larger than ``max_blob`` (their rim is one long group), points at the map's
    border or at the edge of missing data (fewer than two pairs or 20 neighbours; a spike there
    stays too). What goes: a single point or a compact group up to ``max_blob`` pixels across
    that stands out of its whole neighbourhood -- spikes, dropouts, bad fringe orders, and
    also real isolated peaks or pits of that size (a dust grain, an etch pit, the tip of an
    asperity at a coarse pitch). Do not despike maps whose content is such features; compare
    the count with a higher ``threshold`` or ``max_blob=0`` when unsure. The removed points
    are not filled: fill them (:func:`fill_missing`) or leave them to the window (the BRDF
    weights them zero). Comparable to Gwyddion's "remove spots" and MountainsMap's outlier
    removal; the robust Gaussian filters of ISO 16610-71 separate form from roughness instead
    and do not remove isolated points.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> h = 1e-9 * rng.standard_normal((32, 32)); h[10, 20] = 1e-6; h[3:5, 3:5] = -1e-6
    >>> despike(HeightMap(h, 1e-6, 1e-6)).metadata["despiked_points"]
    5
    """
    from scipy import ndimage

    if not threshold > 0:
        raise ScatterkitValueError(f"despike threshold must be positive, got {threshold!r}")
    if not 0 <= int(max_blob) <= 5:
        raise ScatterkitValueError(f"max_blob must lie in 0..5 pixels, got {max_blob!r}")
    _require_valid(hm)
    h = np.array(hm.heights_m)
    removed = np.zeros(h.shape, dtype=bool)
    # 1. single points
    d2, spread = _second_differences(h)
    have = np.isfinite(d2)
    n_pairs = have.sum(axis=0)
    scale_d = _robust_scale(d2[have])
    limit = threshold * scale_d
    if scale_d > 0:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            pos = np.all(np.where(have, d2 > 0, True), axis=0)
            neg = np.all(np.where(have, d2 < 0, True), axis=0)
            smallest = np.nanmin(np.abs(d2), axis=0)
            out = (np.isfinite(h) & (n_pairs >= 2) & (pos | neg) & (smallest > limit)
                   & (smallest > 1.5 * spread))
        removed |= out
        h[out] = np.nan
    # 2. blobs
    if max_blob > 0 and min(h.shape) >= 5:
        med, (q_lo, q_hi), count = _order_stats(h, 2, ((8, 0), (0, 8)))
        tested = np.isfinite(h) & (count >= 20)
        r = h - med
        scale_r = _robust_scale(r[tested])
        if scale_r > 0:
            with np.errstate(invalid="ignore"):
                strong = tested & (np.abs(r) > threshold * scale_r) & (
                    np.abs(r) > 8.0 * (q_hi - q_lo))
                weak = tested & (np.abs(r) > 0.5 * threshold * scale_r)
            for sign in (r > 0, r < 0):
                labels = ndimage.label(weak & sign, structure=np.ones((3, 3), bool))[0]
                for k, sl in enumerate(ndimage.find_objects(labels), start=1):
                    if (sl[0].stop - sl[0].start > max_blob
                            or sl[1].stop - sl[1].start > max_blob):
                        continue
                    group = labels[sl] == k
                    if not np.any(strong[sl] & group):
                        continue
                    h[sl][group] = np.nan
                    removed[sl] |= group
    meta = dict(hm.metadata)
    meta["despiked_points"] = int(meta.get("despiked_points", 0)) + int(removed.sum())
    meta["despike_threshold_m"] = float(limit)
    return hm.with_heights(h, metadata=meta)


@dataclass(frozen=True)
class SteepSteps:
    """Where the height steps between neighbouring measured points exceed a limit.

    Attributes
    ----------
    count : int
        Steps (along x or y) above the limit.
    total : int
        Steps between measured neighbours.
    rows, cols : (int, int)
        Smallest and largest row and column where such a step starts ((-1, -1) if none).
    worst : tuple of (row, col, axis, step_m)
        The largest steps, largest first: start pixel, axis ``"x"`` (along a row) or ``"y"``,
        and the height difference in metres.
    """

    count: int
    total: int
    rows: tuple[int, int]
    cols: tuple[int, int]
    worst: tuple[tuple[int, int, str, float], ...]


def steep_steps(heights_m: np.ndarray, limit_m: float, *, n_worst: int = 3) -> SteepSteps:
    """Locate the neighbour steps :math:`|h_{i,j+1}-h_{i,j}|`, :math:`|h_{i+1,j}-h_{i,j}|`
    (metres) above ``limit_m``; NaN marks points not measured (no step to or from them)."""
    h = np.asarray(heights_m, dtype=float)
    found: list[tuple[np.ndarray, np.ndarray, np.ndarray, str]] = []
    total = 0
    for axis, name in ((1, "x"), (0, "y")):
        if h.shape[axis] < 2:
            continue
        d = np.abs(np.diff(h, axis=axis))
        ok = np.isfinite(d)
        total += int(ok.sum())
        ii, jj = np.nonzero(ok & (d > limit_m))
        found.append((ii, jj, d[ii, jj], name))
    count = sum(f[0].size for f in found)
    if count == 0:
        return SteepSteps(0, total, (-1, -1), (-1, -1), ())
    ii = np.concatenate([f[0] for f in found])
    jj = np.concatenate([f[1] for f in found])
    dd = np.concatenate([f[2] for f in found])
    names = np.concatenate([np.full(f[0].size, f[3]) for f in found])
    top = np.argsort(dd)[::-1][:n_worst]
    worst = tuple((int(ii[k]), int(jj[k]), str(names[k]), float(dd[k])) for k in top)
    return SteepSteps(count, total, (int(ii.min()), int(ii.max())),
                      (int(jj.min()), int(jj.max())), worst)


# -- crop, resample ---------------------------------------------------------------------------
def crop(
    hm: HeightMap,
    *,
    rows: tuple[int, int] | None = None,
    cols: tuple[int, int] | None = None,
    drop_missing_border: bool = False,
) -> HeightMap:
    """Crop to a window of rows and columns (half-open pixel ranges, like slicing).

    Parameters
    ----------
    hm : HeightMap
        Map to crop.
    rows, cols : (start, stop), optional
        Pixel ranges to keep; ``None`` keeps the full range.
    drop_missing_border : bool
        If True, first trim rows and columns at the borders that contain no measured point.

    Returns
    -------
    HeightMap
        The cropped map (same pitch).
    """
    h = hm.heights_m
    r0, r1 = (0, h.shape[0])
    c0, c1 = (0, h.shape[1])
    if drop_missing_border:
        valid = _require_valid(hm)
        rr = np.flatnonzero(valid.any(axis=1))
        cc = np.flatnonzero(valid.any(axis=0))
        r0, r1, c0, c1 = rr[0], rr[-1] + 1, cc[0], cc[-1] + 1
    if rows is not None:
        r0, r1 = r0 + int(rows[0]), min(r1, r0 + int(rows[1]))
    if cols is not None:
        c0, c1 = c0 + int(cols[0]), min(c1, c0 + int(cols[1]))
    if not (0 <= r0 < r1 <= h.shape[0] and 0 <= c0 < c1 <= h.shape[1]):
        raise ScatterkitValueError(
            f"crop window rows {rows}, cols {cols} is empty or outside the map of shape {h.shape}"
        )
    return hm.with_heights(h[r0:r1, c0:c1])


def resample(
    hm: HeightMap,
    *,
    pitch_x_m: float,
    pitch_y_m: float | None = None,
    order: int = 3,
) -> HeightMap:
    """Resample to a new pitch, anti-aliased when coarsening.

    Parameters
    ----------
    hm : HeightMap
        Map without missing points (fill them first).
    pitch_x_m, pitch_y_m : float
        New pitch in metres (``pitch_y_m`` defaults to ``pitch_x_m``).
    order : int
        Spline order of the interpolation (0-5, default cubic).

    Returns
    -------
    HeightMap
        The map on the new grid, covering the same extent. When the pitch grows, the heights
        are first low-pass filtered (Gaussian, sigma = (factor - 1) / 2 pixels, as
        scikit-image's ``resize``) so that detail finer than the new Nyquist limit does not alias.
    """
    from skimage.transform import resize

    if hm.missing_points:
        raise ScatterkitValueError(
            f"resample needs a map without missing points ({hm.missing_points} missing); "
            "fill them first (fill_missing) or crop them away"
        )
    pitch_y_m = pitch_x_m if pitch_y_m is None else pitch_y_m
    if not (pitch_x_m > 0 and pitch_y_m > 0):
        raise ScatterkitValueError("the new pitch must be positive")
    rows, cols = hm.shape
    new_cols = max(1, round(cols * hm.pitch_x_m / pitch_x_m))
    new_rows = max(1, round(rows * hm.pitch_y_m / pitch_y_m)) if rows > 1 else 1
    if new_rows * new_cols > 2**28:
        raise ScatterkitValueError(
            f"resampling to {new_rows}x{new_cols} points exceeds the 2**28-point limit"
        )
    coarsening = (hm.pitch_x_m < pitch_x_m) or (hm.pitch_y_m < pitch_y_m)
    out = resize(
        hm.heights_m,
        (new_rows, new_cols),
        order=order,
        mode="reflect",
        anti_aliasing=coarsening,
        preserve_range=True,
    )
    return hm.replace(
        heights_m=out,
        pitch_x_m=cols * hm.pitch_x_m / new_cols,
        pitch_y_m=(rows * hm.pitch_y_m / new_rows) if rows > 1 else pitch_y_m,
    )


# -- windows ----------------------------------------------------------------------------------
def _rectangular(n: int, alpha: float) -> np.ndarray:
    return np.ones(n)


def _hann(n: int, alpha: float) -> np.ndarray:
    from scipy.signal import windows

    return windows.hann(n, sym=True)


def _tukey(n: int, alpha: float) -> np.ndarray:
    from scipy.signal import windows

    return windows.tukey(n, alpha=alpha, sym=True)


def _blackman_harris(n: int, alpha: float) -> np.ndarray:
    from scipy.signal import windows

    return windows.blackmanharris(n, sym=True)


#: 1-D taper windows by name (colour-science's ``*_METHODS`` pattern): name -> ``f(n, alpha)``.
#: Separable products of these window the reflected field (:func:`window_2d`).
WINDOW_METHODS: dict[str, Any] = {
    "hann": _hann,
    "blackman-harris": _blackman_harris,
    "tukey": _tukey,
    "rectangular": _rectangular,
}

#: Other spellings accepted for the windows.
_WINDOW_ALIASES = {"rect": "rectangular", "boxcar": "rectangular", "none": "rectangular",
                   "blackmanharris": "blackman-harris"}


def _window_1d(n: int, kind: str, alpha: float) -> np.ndarray:
    if n == 1:
        return np.ones(1)
    key = str(kind).lower().replace("_", "-")
    key = _WINDOW_ALIASES.get(key, key)
    try:
        return WINDOW_METHODS[key](n, alpha)
    except KeyError:
        raise ScatterkitValueError(
            f"unknown window {kind!r}; expected one of {', '.join(WINDOW_METHODS)}"
        ) from None


def window_2d(shape: tuple[int, int], kind: str = "hann", *, alpha: float = 0.25) -> np.ndarray:
    """Separable 2-D taper window.

    Parameters
    ----------
    shape : (rows, cols)
        Window shape.
    kind : {"hann", "tukey", "blackman-harris", "rectangular"}
        Window family; ``alpha`` is the Tukey taper fraction (0 = rectangular, 1 = Hann).

    Returns
    -------
    (rows, cols) ndarray of float
        Outer product of the 1-D windows, values in [0, 1].
    """
    if not 0.0 <= alpha <= 1.0:
        raise ScatterkitValueError(f"Tukey alpha must lie in [0, 1], got {alpha}")
    rows, cols = shape
    if rows < 1 or cols < 1:
        raise ScatterkitValueError(f"window shape must be positive, got {shape}")
    return np.outer(_window_1d(rows, kind, alpha), _window_1d(cols, kind, alpha))


def taper(hm: HeightMap, kind: str = "tukey", *, alpha: float = 0.25) -> HeightMap:
    """Multiply the (levelled) heights by a taper window, e.g. before a PSD.

    Missing points stay missing. The BRDF engine does not taper heights: it windows the
    reflected field instead (:func:`window_2d`).
    """
    return hm.with_heights(hm.heights_m * window_2d(hm.shape, kind, alpha=alpha))
