"""Spectral measurement: sensor readings, radiance, CIE XYZ and sRGB of a BRDF.

Implements the measurement operator of Steinberg & Yan 2021, "A Generic Framework for Physical
Light Transport", ACM TOG 40(4), Def. 7.1, in radiometric units: a sensor with spectral
responsivity :math:`\\chi(\\lambda)` reads :math:`\\int\\chi\\,\\mathrm{tr}\\mathcal L\\,d\\lambda`
(the Gaussian-units prefactor of the paper is dropped). For BRDF pictures the source spectrum is
divided out so that a white Lambertian surface maps to the illuminant's white point (physics
reference Sec. 7). The XYZ→sRGB matrix and the sRGB transfer function come from colour-science,
imported only inside the functions that need it.

Conventions
-----------
Spectral arrays carry wavelength on their **last** axis, matching a
:class:`~scatterkit.spectra.SpectralSampling`; bin weights are bin integrals
(:func:`scatterkit.spectra.colour_weights`), so a BRDF sampled at a bin's wavelength is treated
as constant across that bin.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import ScatterkitValueError
from .spectra import SpectralSampling, Spectrum, colour_weights, spectral_values

__all__ = [
    "LUMINOUS_EFFICACY_LM_W",
    "brdf_luminance",
    "brdf_to_srgb",
    "brdf_to_xyz",
    "radiance_from_brdf",
    "responsivity_weights",
    "sensor_reading",
    "xyz_to_srgb",
]

#: Maximum luminous efficacy of photopic vision, lm/W.
LUMINOUS_EFFICACY_LM_W = 683.0


def _spectral(name: str, values: Any, sampling: SpectralSampling) -> np.ndarray:
    a = np.asarray(values)
    if a.ndim == 0 or a.shape[-1] != sampling.size:
        raise ScatterkitValueError(
            f"{name} must have the {sampling.size} wavelengths of the sampling on its last axis; "
            f"got shape {a.shape}"
        )
    return a


def sensor_reading(rcsd: Any, responsivity_weights: Any) -> np.ndarray:
    """Reading of a polarisation-blind sensor, :math:`\\sum_b w_b\\,\\mathrm{tr}\\,\\mathcal L_b`.

    Parameters
    ----------
    rcsd : (..., n, 2, 2) array_like of complex
        Spectral RCSD (radiance matrix) per wavelength bin, e.g. W m⁻² sr⁻¹ m⁻¹.
    responsivity_weights : (n,) array_like of float
        Bin integrals of the responsivity, :math:`w_b=\\int_{\\rm bin}\\chi\\,d\\lambda`
        (e.g. :func:`scatterkit.spectra.spectral_values` of the responsivity curve), in the
        sensor's units times metres.

    Returns
    -------
    (...) ndarray of float
        The discretised :math:`\\int\\chi(\\lambda)\\,\\mathrm{tr}\\,\\mathcal L\\,d\\lambda`
        (Def. 7.1); NaN in any bin propagates.

    Examples
    --------
    >>> from scatterkit.polarization import natural_light
    >>> float(sensor_reading(natural_light(np.array([2.0, 4.0])), [0.5, 0.25]))
    2.0
    """
    m = np.asarray(rcsd)
    w = np.asarray(responsivity_weights, dtype=np.float64)
    if m.ndim < 3 or m.shape[-2:] != (2, 2):
        raise ScatterkitValueError(f"rcsd must have shape (..., n, 2, 2), got {m.shape}")
    if w.shape != m.shape[-3:-2]:
        raise ScatterkitValueError(
            f"responsivity_weights must have shape ({m.shape[-3]},), got {w.shape}"
        )
    trace = np.real(np.trace(m, axis1=-2, axis2=-1))
    return trace @ w


def radiance_from_brdf(
    brdf_sr: Any, source_radiance: Any, solid_angle_sr: Any, theta_i_rad: Any
) -> np.ndarray:
    """Reflected radiance :math:`L_o = f\\,\\bar L\\,\\Theta\\cos\\theta_i` (physics ref. Sec. 0).

    Parameters
    ----------
    brdf_sr : array_like of float
        BRDF in sr⁻¹.
    source_radiance : array_like of float
        Source radiance averaged over its disk (any radiance unit, e.g. W m⁻² sr⁻¹ m⁻¹).
    solid_angle_sr : array_like of float
        Source solid angle :math:`\\Theta` in sr.
    theta_i_rad : array_like of float
        Incidence angle in rad. All inputs broadcast.

    Returns
    -------
    ndarray of float
        Radiance in the unit of ``source_radiance``.
    """
    theta = np.asarray(theta_i_rad, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        if np.any((theta < 0) | (theta > np.pi / 2)):
            raise ScatterkitValueError("theta_i_rad must lie in [0, pi/2] rad")
    return (
        np.asarray(brdf_sr, dtype=np.float64)
        * np.asarray(source_radiance, dtype=np.float64)
        * np.asarray(solid_angle_sr, dtype=np.float64)
        * np.cos(theta)
    )


def brdf_to_xyz(
    brdf_sr: Any,
    sampling: SpectralSampling,
    illuminant: Spectrum | str | float | None = "D65",
) -> np.ndarray:
    """Relative CIE 1931 XYZ of a spectral BRDF under an illuminant.

    Parameters
    ----------
    brdf_sr : (..., n) array_like of float
        BRDF in sr⁻¹ at the sampling's wavelengths (last axis). NaN propagates.
    sampling : SpectralSampling
        The spectral bins.
    illuminant : Spectrum, str, float or None
        Source spectrum (see :func:`scatterkit.spectra.resolve_spectrum`); default D65.

    Returns
    -------
    (..., 3) ndarray of float
        :math:`X_{\\rm rel} = \\pi\\int f S\\bar x\\,d\\lambda/\\int S\\bar y\\,d\\lambda`
        (likewise Y, Z); dimensionless, :math:`Y=1` for a white Lambertian surface.

    Examples
    --------
    >>> s = SpectralSampling.uniform()
    >>> xyz = brdf_to_xyz(np.full(s.size, 1 / np.pi), s)
    >>> np.round(xyz, 3).tolist()
    [0.95, 1.0, 1.089]
    """
    f = _spectral("brdf_sr", brdf_sr, sampling).astype(np.float64)
    w = colour_weights(sampling, illuminant)
    return np.pi * (f @ w) / np.sum(w[:, 1])


def brdf_luminance(
    brdf_sr: Any,
    sampling: SpectralSampling,
    illuminant: Spectrum | str | float | None = "D65",
) -> np.ndarray:
    """Luminance-weighted BRDF :math:`\\int f S\\bar y\\,d\\lambda/\\int S\\bar y\\,d\\lambda`.

    Parameters
    ----------
    brdf_sr : (..., n) array_like of float
        BRDF in sr⁻¹ (wavelength last).
    sampling : SpectralSampling
        The spectral bins.
    illuminant : Spectrum, str, float or None
        Source spectrum (default D65).

    Returns
    -------
    (...) ndarray of float
        In sr⁻¹; equals ``f`` for a spectrally flat BRDF.
    """
    return brdf_to_xyz(brdf_sr, sampling, illuminant)[..., 1] / np.pi


def xyz_to_srgb(xyz: Any, *, encode: bool = True, clip: bool = False) -> np.ndarray:
    """sRGB from XYZ whose white point is D65 (no chromatic adaptation).

    Parameters
    ----------
    xyz : (..., 3) array_like of float
        CIE XYZ with Y = 1 for the white.
    encode : bool
        Apply the sRGB transfer function (IEC 61966-2-1) after the linear matrix.
    clip : bool
        Clip linear values to [0, 1] first (out-of-gamut colours and specular highlights).

    Returns
    -------
    (..., 3) ndarray of float
        Linear or encoded sRGB; D65 white maps to (1, 1, 1).
    """
    from colour.models import RGB_COLOURSPACE_sRGB

    x = np.asarray(xyz, dtype=np.float64)
    if x.shape[-1:] != (3,):
        raise ScatterkitValueError(f"xyz needs a last axis of length 3, got shape {x.shape}")
    rgb = x @ np.asarray(RGB_COLOURSPACE_sRGB.matrix_XYZ_to_RGB).T
    if clip:
        rgb = np.clip(rgb, 0.0, 1.0)
    if encode:
        rgb = np.asarray(RGB_COLOURSPACE_sRGB.cctf_encoding(rgb), dtype=np.float64)
    return rgb


def brdf_to_srgb(
    brdf_sr: Any,
    sampling: SpectralSampling,
    illuminant: Spectrum | str | float | None = "D65",
    *,
    exposure: float = 1.0,
    encode: bool = True,
    clip: bool = True,
) -> np.ndarray:
    """sRGB picture of a spectral BRDF: :func:`brdf_to_xyz`, times ``exposure``, to sRGB.

    Parameters
    ----------
    brdf_sr : (..., n) array_like of float
        BRDF in sr⁻¹ (wavelength last).
    sampling : SpectralSampling
        The spectral bins.
    illuminant : Spectrum, str, float or None
        Source spectrum (default D65).
    exposure : float
        Scale applied to XYZ before encoding (specular peaks ≫ 1/π need < 1).
    encode, clip : bool
        See :func:`xyz_to_srgb`.

    Returns
    -------
    (..., 3) ndarray of float
        sRGB; a white Lambertian BRDF (1/π) under D65 gives (1, 1, 1).
    """
    return xyz_to_srgb(
        exposure * brdf_to_xyz(brdf_sr, sampling, illuminant), encode=encode, clip=clip
    )


def responsivity_weights(sampling: SpectralSampling, responsivity: Spectrum | str) -> np.ndarray:
    """Bin integrals of a responsivity curve (a :class:`Spectrum` or CSV path), shape (n,)."""
    return spectral_values(sampling, responsivity)

