"""Numerics backend: the one place that chooses the FFT library, its threads and precision.

Every FFT of scatterkit goes through these functions (prysm's ``mathops`` idea), so the library
(``scipy.fft`` by default) and the number of worker threads can be switched in one place:
set ``scatterkit._fft.WORKERS`` or the environment variable ``SCATTERKIT_FFT_WORKERS``.
"""

from __future__ import annotations

import os

import numpy as np
import scipy.fft as _sfft

__all__ = ["WORKERS", "fft", "fft2", "fft2_padded", "fftfreq", "fftshift", "hfft2", "hfft2_rows",
           "ifft", "ifft2", "ihfft2", "irfft2", "next_fast_len", "rfft2"]

#: Worker threads for scipy.fft (-1: all cores).
WORKERS: int = int(os.environ.get("SCATTERKIT_FFT_WORKERS", "-1"))

fftfreq = _sfft.fftfreq
fftshift = _sfft.fftshift
next_fast_len = _sfft.next_fast_len


def fft(x: np.ndarray, n: int | None = None, axis: int = -1) -> np.ndarray:
    """Forward 1-D FFT along ``axis`` (sign ``exp(-i k x)``), zero-padded or cut to ``n``."""
    return _sfft.fft(x, n=n, axis=axis, workers=WORKERS)


def ifft(x: np.ndarray, n: int | None = None, axis: int = -1) -> np.ndarray:
    """Inverse 1-D FFT along ``axis`` (with the 1/n normalisation)."""
    return _sfft.ifft(x, n=n, axis=axis, workers=WORKERS)


def rfft2(x: np.ndarray, s: tuple[int, int] | None = None) -> np.ndarray:
    """Forward 2-D FFT of a real array over its last two axes: the half plane of the result."""
    return _sfft.rfft2(x, s=s, workers=WORKERS)


def irfft2(x: np.ndarray, s: tuple[int, int] | None = None) -> np.ndarray:
    """Inverse of :func:`rfft2`: a real array of shape ``s``."""
    return _sfft.irfft2(x, s=s, workers=WORKERS)


def fft2(x: np.ndarray, s: tuple[int, int] | None = None) -> np.ndarray:
    """Forward 2-D FFT over the last two axes (sign ``exp(-i G r)``), zero-padded to ``s``."""
    return _sfft.fft2(x, s=s, workers=WORKERS, overwrite_x=False)


def fft2_padded(x: np.ndarray, s: tuple[int, int]) -> np.ndarray:
    """``fft2(x, s)`` for a zero-padded ``x``: the last-axis transforms of the padding rows
    (all zero) are skipped, a quarter of the work at a padding of 2 (same values)."""
    stage = _sfft.fft(x, n=s[1], axis=-1, workers=WORKERS)
    return _sfft.fft(stage, n=s[0], axis=-2, workers=WORKERS, overwrite_x=True)


def ifft2(x: np.ndarray, s: tuple[int, int] | None = None) -> np.ndarray:
    """Inverse 2-D FFT (with the 1/n normalisation)."""
    return _sfft.ifft2(x, s=s, workers=WORKERS)


def ihfft2(x: np.ndarray) -> np.ndarray:
    """Inverse FFT of a real array, returning the half plane of its Hermitian result."""
    return _sfft.ihfft2(x, workers=WORKERS)


def hfft2(x: np.ndarray, s: tuple[int, int]) -> np.ndarray:
    """Forward FFT of a Hermitian signal given by its half plane ``x``; real output."""
    return _sfft.hfft2(x, s=s, workers=WORKERS)


def hfft2_rows(x: np.ndarray, s: tuple[int, int], rows: np.ndarray, *,
               overwrite_x: bool = False) -> np.ndarray:
    """Rows ``rows`` of ``hfft2(x, s)``, computed without the other rows' last-axis transforms.

    ``hfft2`` is a complex FFT along the first axis followed by a Hermitian-to-real FFT along
    the last; only the second stage is pruned to the requested rows. ``x`` may have fewer
    columns than ``s[1] // 2 + 1`` (the others zero: they are not transformed). With
    ``overwrite_x`` (``x`` a complex128 scratch buffer of ``s[0]`` rows that the caller no
    longer needs) the first stage runs in place: the same values, without allocating and
    faulting in a new array of ``x``'s size (about a sixth of the time at 2048^2).
    """
    stage = _sfft.fft(x, n=s[0], axis=0, workers=WORKERS, overwrite_x=overwrite_x)
    return _sfft.hfft(stage[rows], n=s[1], axis=1, workers=WORKERS, overwrite_x=True)
