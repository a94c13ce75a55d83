"""Spectral films: units, colour, and the HDR / PNG / netCDF files a render writes.

Radiometric units
-----------------
The renderer works in *relative* radiance: each source's ``radiance`` in the scene is the
luminance-like value :math:`Y` of its emitted radiance, and its spectral shape sets how that is
spread over the wavelength bins (:func:`source_bins`). A pixel's value is the spectral radiance
reaching the camera averaged over the pixel, in the same units, so a white diffuser of albedo
:math:`a` facing a large source of ``radiance`` 1 has :math:`Y \\approx a` times the fraction
of its hemisphere the source fills, exactly as in an RGB renderer whose emitter has value 1.
XYZ are formed with the CIE 1931 2-degree functions integrated over each bin; linear sRGB
(D65 white, no adaptation) goes into the EXR.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScatterkitValueError
from ..spectra import SpectralSampling, bin_integrate, cmfs, spectral_values

__all__ = [
    "cmf_bins",
    "source_bins",
    "spectral_to_xyz",
    "tonemap_srgb8",
    "write_exr",
    "write_png",
]


def cmf_bins(sampling: SpectralSampling) -> np.ndarray:
    """CIE 1931 functions integrated over each bin, (n, 3), in metres (of wavelength)."""
    return bin_integrate(sampling, cmfs())


def source_bins(sampling: SpectralSampling, spectrum: Any, radiance: float) -> np.ndarray:
    """Relative spectral radiance per bin whose :math:`Y` equals ``radiance``.

    Parameters
    ----------
    sampling : SpectralSampling
        The render's bins (metres).
    spectrum : str, float, Path or Spectrum
        Shape of the emission (:func:`scatterkit.spectra.resolve_spectrum`).
    radiance : float
        Target :math:`Y = \\sum_k L_k \\bar y_k` (relative units, > 0).

    Returns
    -------
    (n,) ndarray
        :math:`L_k` in relative units per metre of wavelength.
    """
    shape = spectral_values(sampling, spectrum) / sampling.widths_m
    y = float(shape @ cmf_bins(sampling)[:, 1])
    if not y > 0:
        raise ScatterkitValueError(
            "the source spectrum has no luminance inside the render's wavelength bins; "
            "widen [render] wavelengths")
    return shape * (float(radiance) / y)


def spectral_to_xyz(image: np.ndarray, sampling: SpectralSampling) -> np.ndarray:
    """XYZ (..., 3) of a spectral image (..., n) in relative units."""
    return np.asarray(image, dtype=np.float64) @ cmf_bins(sampling)


def tonemap_srgb8(xyz: np.ndarray, *, exposure: float | None = None) -> np.ndarray:
    """Tone-map XYZ to 8-bit sRGB: exposure, the Reinhard curve on luminance, sRGB encoding.

    Parameters
    ----------
    xyz : (h, w, 3) ndarray
        Linear XYZ (relative units).
    exposure : float, optional
        Multiplier applied first. Default: 0.18 over the log-average luminance of the pixels
        with light (the photographic "key" of Reinhard et al. 2002), so that a mostly dark
        frame with a few bright highlights stays readable.

    Returns
    -------
    (h, w, 3) ndarray of uint8
    """
    from ..measurement import xyz_to_srgb

    xyz = np.nan_to_num(np.asarray(xyz, dtype=np.float64), nan=0.0, posinf=0.0)
    y = np.clip(xyz[..., 1], 0.0, None)
    if exposure is None:
        lit = y[y > 0]
        exposure = 0.18 / float(np.exp(np.mean(np.log(lit)))) if lit.size else 1.0
    y_e = y * exposure
    scale = np.where(y > 0, exposure / (1.0 + y_e), 0.0)
    rgb = xyz_to_srgb(xyz * scale[..., None], encode=True, clip=True)
    return np.round(rgb * 255.0).astype(np.uint8)


def write_exr(path: str | Path, rgb_linear: np.ndarray, *, attributes: dict | None = None) -> Path:
    """Write linear sRGB (h, w, 3) float32 to an OpenEXR file (ZIP compression).

    ``attributes`` (str values) are stored in the header.
    """
    import OpenEXR

    path = Path(path)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in (attributes or {}).items():
        header[str(k)] = str(v)
    channels = {"RGB": np.ascontiguousarray(rgb_linear, dtype=np.float32)}
    with OpenEXR.File(header, channels) as f:
        f.write(str(path))
    return path


def write_png(path: str | Path, srgb8: np.ndarray) -> Path:
    """Write 8-bit sRGB (h, w, 3) to a PNG file."""
    from PIL import Image

    path = Path(path)
    Image.fromarray(np.ascontiguousarray(srgb8, dtype=np.uint8), mode="RGB").save(path)
    return path
