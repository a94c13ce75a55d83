"""Inputs of the flatland routes: angle grids, wavelengths, profiles, permittivities, windows."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import ScatterkitValueError
from ..heightmap import HeightMap, window_2d
from ..spectra import SpectralSampling
from ..treatment import (
    POLARIZATION_STATES,
    TREATMENTS,
)
from ..units import parse_length

#: Mappings of the source disk onto tangential frequencies.
SOURCE_MAPPINGS = ("paraxial", "exact")
#: Polarisation and obliquity treatments (:mod:`scatterkit.treatment`); ``"auto"`` is the
#: default, ``"church"`` the paper's first-order factor.
POLARIZATIONS = TREATMENTS

_TWO_PI = 2.0 * math.pi


def angle_grid(n: int = 1024) -> np.ndarray:
    """Outgoing angles: the centres of ``n`` equal pixels spanning -90..90 degrees, in radians.

    Examples
    --------
    >>> np.degrees(angle_grid(4)).tolist()
    [-67.5, -22.5, 22.5, 67.5]
    """
    n = int(n)
    if n < 2:
        raise ScatterkitValueError(f"the angle grid needs at least 2 pixels, got {n}")
    return (np.arange(n) + 0.5) * (math.pi / n) - math.pi / 2


def parse_wavelengths(text: str) -> SpectralSampling:
    """Spectral sampling from ``START:STOP:N`` (bin centres) or a comma-separated list.

    Parameters
    ----------
    text : str
        ``"380nm:780nm:32"``: the centres of 32 equal bins spanning 380–780 nm; or
        ``"450nm,550nm,650nm"``: those wavelengths, each bin reaching half-way to its
        neighbours (the outer bins are symmetric); or one wavelength. Bare numbers are nm.

    Examples
    --------
    >>> (parse_wavelengths("400:700:3").wavelengths_m * 1e9).round(6).tolist()
    [450.0, 550.0, 650.0]
    >>> (parse_wavelengths("450nm,550nm").edges_m * 1e9).round(6).tolist()
    [400.0, 500.0, 600.0]
    """
    text = str(text).strip()
    if "," not in text:
        return SpectralSampling.from_string(text)
    try:
        wl = np.array([parse_length(p.strip(), default_unit="nm") for p in text.split(",")])
    except ValueError as exc:
        raise ScatterkitValueError(f"cannot read wavelength list {text!r}: {exc}") from None
    if wl.size < 2 or not np.all(np.diff(wl) > 0) or not np.all(wl > 0):
        raise ScatterkitValueError(
            f"a wavelength list needs at least two positive, increasing values; got {text!r}"
        )
    mid = 0.5 * (wl[1:] + wl[:-1])
    edges = np.concatenate([[2 * wl[0] - mid[0]], mid, [2 * wl[-1] - mid[-1]]])
    if edges[0] <= 0:
        raise ScatterkitValueError(f"wavelength list {text!r} gives a non-positive bin edge")
    return SpectralSampling(edges, wl)


def profile_arrays(profile: HeightMap | np.ndarray, pitch_m: float | None
                    ) -> tuple[np.ndarray, float]:
    if isinstance(profile, HeightMap):
        if profile.shape[0] != 1:
            raise ScatterkitValueError(
                f"flatland needs a profile (one row); got a map of shape {profile.shape}"
            )
        h = np.asarray(profile.heights_m[0], dtype=np.float64)
        dx = float(profile.pitch_x_m)
    else:
        h = np.asarray(profile, dtype=np.float64)
        if h.ndim != 1:
            raise ScatterkitValueError(f"heights_m must be 1-D, got shape {h.shape}")
        if pitch_m is None:
            raise ScatterkitValueError("pitch_m is required with a bare height array")
        dx = float(pitch_m)
    if h.size < 8:
        raise ScatterkitValueError(f"a profile needs at least 8 samples, got {h.size}")
    if not np.all(np.isfinite(h)):
        raise ScatterkitValueError("the profile contains NaN or infinite heights; fill them first")
    if not (math.isfinite(dx) and dx > 0):
        raise ScatterkitValueError(f"the pitch must be positive and finite (m), got {dx!r}")
    return h - 0.5 * (h.max() + h.min()), dx


def _check_geometry(theta_i_rad: float, radius_m: float, distance_m: float) -> None:
    if not (0.0 <= theta_i_rad < math.pi / 2):
        raise ScatterkitValueError(f"theta_i must lie in [0, 90) degrees, got {theta_i_rad!r} rad")
    if not (math.isfinite(radius_m) and radius_m >= 0):
        raise ScatterkitValueError(f"the source radius must be >= 0 (m), got {radius_m!r}")
    if not (math.isfinite(distance_m) and distance_m > radius_m):
        raise ScatterkitValueError(
            f"the source distance must exceed its radius ({radius_m!r} m), got {distance_m!r} m"
        )


def as_angles(theta_o_rad: Any) -> np.ndarray:
    t = np.asarray(theta_o_rad, dtype=np.float64)
    if t.ndim != 1 or t.size < 1 or np.any(np.abs(t) >= math.pi / 2):
        raise ScatterkitValueError("theta_o_rad must be a 1-D array inside (-pi/2, pi/2) rad")
    return t


def as_wavelengths(wavelengths_m: Any) -> np.ndarray:
    wl = np.atleast_1d(np.asarray(wavelengths_m, dtype=np.float64))
    if wl.ndim != 1 or not np.all(np.isfinite(wl) & (wl > 0)):
        raise ScatterkitValueError("wavelengths_m must be positive and finite (metres)")
    return wl


def _permittivity(eps: Any, n_wl: int) -> np.ndarray:
    e = np.broadcast_to(np.asarray(eps, dtype=np.complex128), (n_wl,)).copy()
    finite = np.isfinite(e.real) & np.isfinite(e.imag)
    if np.any(np.isnan(e.real) | np.isnan(e.imag)) or np.any(finite & (e.imag < 0)):
        raise ScatterkitValueError(
            "the permittivity must have Im >= 0 (absorbing), or be inf (perfect conductor)")
    return e


def _check_treatment(polarization: str, state: str) -> None:
    if polarization not in POLARIZATIONS:
        raise ScatterkitValueError(
            f"unknown polarization {polarization!r}; expected one of {POLARIZATIONS}")
    if state not in POLARIZATION_STATES:
        raise ScatterkitValueError(
            f"unknown polarization_state {state!r}; expected one of {POLARIZATION_STATES}")



def field_window(n: int, kind: str) -> np.ndarray:
    return window_2d((1, n), kind)[0]
