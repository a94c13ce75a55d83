"""Interpolation weights (cubic/quintic Lagrange, Keys) and grid interpolation with its error."""

from __future__ import annotations

import numpy as np

from .. import _kernels
from ..errors import ScatterkitValueError


def _lagrange4(t: np.ndarray) -> np.ndarray:
    """Cubic Lagrange weights of nodes -1, 0, 1, 2 at t in [0, 1): shape (4, ...)."""
    return np.stack([
        -t * (t - 1) * (t - 2) / 6.0,
        (t + 1) * (t - 1) * (t - 2) / 2.0,
        -(t + 1) * t * (t - 2) / 2.0,
        (t + 1) * t * (t - 1) / 6.0,
    ])


def _keys_weights(t: np.ndarray) -> np.ndarray:
    """Keys (a = -1/2) cubic-convolution weights of taps -1, 0, 1, 2 at t in [0, 1)."""
    t2 = t * t
    t3 = t2 * t
    return np.stack([
        -0.5 * t3 + t2 - 0.5 * t,
        1.5 * t3 - 2.5 * t2 + 1.0,
        -1.5 * t3 + 2.0 * t2 + 0.5 * t,
        0.5 * t3 - 0.5 * t2,
    ]).astype(np.float32)


def _lagrange6_weights(t: np.ndarray) -> np.ndarray:
    """Quintic Lagrange weights of taps -2 .. 3 at t in [0, 1): shape (6, ...)."""
    nodes = np.arange(-2, 4)
    out = []
    for a in nodes:
        w = np.ones_like(t)
        for b in nodes:
            if b != a:
                w = w * (t - b) / (a - b)
        out.append(w)
    return np.stack(out)


def _interpolate(grid: np.ndarray, pos_y: np.ndarray, pos_x: np.ndarray,
                 kind: str = "cubic") -> np.ndarray:
    """Interpolate a periodic grid (FFT order) at fractional indices (float64).

    ``"cubic"`` is Keys' cubic convolution (16 taps): on the twice-oversampled grid of Eq. 44
    its relative L1 error on fully developed coherent speckle is about 2 %, 0.2 % at 4x
    oversampling; ``"linear"`` is bilinear (about 6 % and 1.6 %); ``"lagrange6"`` is the
    tensor quintic Lagrange interpolant (36 taps), used to estimate the error of the cubic
    one (their difference). Smoothed (partially coherent) lobes are far smoother than
    speckle, and the errors fall accordingly.
    """
    my, mx = grid.shape
    y0f = np.floor(pos_y)
    x0f = np.floor(pos_x)
    ty = pos_y - y0f
    tx = pos_x - x0f
    y0 = y0f.astype(np.intp)
    x0 = x0f.astype(np.intp)
    if kind == "linear":
        wy = np.stack([1 - ty, ty])
        wx = np.stack([1 - tx, tx])
        offsets: tuple[int, ...] = (0, 1)
    elif kind == "cubic":
        wy = _keys_weights(ty)
        wx = _keys_weights(tx)
        offsets = (-1, 0, 1, 2)
    elif kind == "lagrange6":
        wy = _lagrange6_weights(ty)
        wx = _lagrange6_weights(tx)
        offsets = (-2, -1, 0, 1, 2, 3)
    else:
        raise ScatterkitValueError(f"unknown interpolation {kind!r}; expected 'cubic' or 'linear'")
    out = np.zeros(pos_y.shape, dtype=np.float64)
    for a, oy in enumerate(offsets):
        rows = (y0 + oy) % my
        row_acc = np.zeros(pos_y.shape, dtype=np.float64)
        for b, ox in enumerate(offsets):
            row_acc += wx[b] * grid[rows, (x0 + ox) % mx]
        out += wy[a] * row_acc
    return out


def _interpolate_with_error(grid: np.ndarray, pos_y: np.ndarray, pos_x: np.ndarray,
                            kind: str = "cubic", log: bool = False,
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Quintic interpolant and an estimate of its error: its difference from Keys' cubic.

    The value is the tensor quintic Lagrange interpolant (36 taps); the estimate, the
    difference from the lower-order interpolant, bounds the quintic's error wherever the
    quintic is the more accurate of the two (local extrapolation, as in embedded Runge-Kutta
    pairs). With ``log`` the logarithm of a positive grid is interpolated where all taps are
    positive (steep power-law flanks are nearly linear in it); elsewhere the grid itself.
    ``kind="linear"`` takes the bilinear interpolant as the lower-order rule. The estimate is
    an absolute error of the value.
    """
    v6, v4, _ = _kernels.interpolate_pair(grid, pos_y, pos_x, log)
    if kind == "linear":
        v4 = _interpolate(grid, pos_y, pos_x, "linear")
    return v6, np.abs(v6 - v4)


# -- the fast route ----------------------------------------------------------------------------
def _block_sum(grid: np.ndarray, block: int) -> np.ndarray:
    """Sums over ``block`` x ``block`` tiles (the last tiles may be smaller)."""
    if block == 1:
        return grid
    my, mx = grid.shape
    ny, nx = -(-my // block), -(-mx // block)
    if ny * block != my or nx * block != mx:
        padded = np.zeros((ny * block, nx * block), dtype=grid.dtype)
        padded[:my, :mx] = grid
        grid = padded
    return grid.reshape(ny, block, nx, block).sum(axis=(1, 3))


#: Public name of the cubic Lagrange weights (the inference forward model interpolates in gamma
#: with the same stencil).
lagrange4 = _lagrange4
