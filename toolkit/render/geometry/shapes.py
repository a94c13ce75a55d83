"""Analytic shapes as triangle soups: rectangles and boxes (metres)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from scatterkit.errors import ScatterkitValueError


def _vec3(value: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ScatterkitValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return v


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not n > 0.0:
        raise ScatterkitValueError(f"{name} must be a non-zero vector, got {v.tolist()}")
    return v / n


def _flat_normals(verts: np.ndarray) -> np.ndarray:
    """Per-vertex normals equal to each triangle's geometric normal, shape ``(n, 3, 3)``."""
    ng = np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0])
    ln = np.linalg.norm(ng, axis=1, keepdims=True)
    ng = np.divide(ng, ln, out=np.zeros_like(ng), where=ln > 0)
    return np.ascontiguousarray(np.repeat(ng[:, None, :], 3, axis=1))


def rect_triangles(
    center: Sequence[float] | np.ndarray,
    size: Sequence[float] | np.ndarray,
    normal: Sequence[float] | np.ndarray = (0.0, 0.0, 1.0),
    tangent: Sequence[float] | np.ndarray = (1.0, 0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Two triangles of a rectangle facing ``normal``.

    Parameters
    ----------
    center : array_like, shape (3,)
        Centre of the rectangle (m).
    size : array_like, shape (2,)
        Side lengths ``(a, b)`` (m), both > 0: ``a`` along ``tangent``, ``b`` along
        ``normal x tangent``.
    normal : array_like, shape (3,)
        Normal of the rectangle (any length); the triangles' geometric normal is ``+normal``.
    tangent : array_like, shape (3,)
        Direction of the side ``a``; its component along ``normal`` is removed.

    Returns
    -------
    verts : numpy.ndarray
        ``(2, 3, 3)`` float64 vertices (m), wound counter-clockwise seen from ``+normal``.
    vnormals : numpy.ndarray
        ``(2, 3, 3)`` float64 vertex normals, all equal to the unit normal.

    Raises
    ------
    ScatterkitValueError
        If a size is not > 0, a vector is zero or non-finite, or ``tangent`` is parallel to
        ``normal``.
    """
    c = _vec3(center, "center")
    sz = np.asarray(size, dtype=np.float64)
    if sz.shape != (2,) or not np.all(np.isfinite(sz)) or not np.all(sz > 0):
        raise ScatterkitValueError(f"rect size must be 2 numbers > 0 (m), got {size!r}")
    n = _unit(_vec3(normal, "normal"), "normal")
    t = _vec3(tangent, "tangent")
    t = t - np.dot(t, n) * n
    if not np.linalg.norm(t) > 1e-9 * max(1.0, float(np.linalg.norm(tangent))):
        raise ScatterkitValueError(
            f"rect tangent {np.asarray(tangent).tolist()} is parallel to the normal {n.tolist()}"
        )
    t = _unit(t, "tangent")
    b = np.cross(n, t)
    ha = 0.5 * sz[0] * t
    hb = 0.5 * sz[1] * b
    p00, p10, p11, p01 = c - ha - hb, c + ha - hb, c + ha + hb, c - ha + hb
    verts = np.array([[p00, p10, p11], [p00, p11, p01]], dtype=np.float64)
    vnormals = np.ascontiguousarray(np.broadcast_to(n, (2, 3, 3)), dtype=np.float64)
    return verts, vnormals


#: Faces of the unit cube as corner indices (corner bits: x = 1, y = 2, z = 4), wound
#: counter-clockwise seen from outside.
_BOX_FACES = np.array(
    [
        [0, 2, 3], [0, 3, 1],  # -z
        [4, 5, 7], [4, 7, 6],  # +z
        [0, 1, 5], [0, 5, 4],  # -y
        [2, 6, 7], [2, 7, 3],  # +y
        [0, 4, 6], [0, 6, 2],  # -x
        [1, 3, 7], [1, 7, 5],  # +x
    ],
    dtype=np.int64,
)  # fmt: skip


def _rot_z(angle_rad: float) -> np.ndarray:
    ca, sa = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])


def box_triangles(
    center: Sequence[float] | np.ndarray,
    size: Sequence[float] | np.ndarray,
    rotate_z_rad: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Twelve triangles of a closed box with outward normals.

    Parameters
    ----------
    center : array_like, shape (3,)
        Centre of the box (m).
    size : array_like, shape (3,)
        Side lengths along x, y, z before the rotation (m), all > 0.
    rotate_z_rad : float
        Rotation about the z axis through the centre (rad, counter-clockwise seen from +z).

    Returns
    -------
    verts : numpy.ndarray
        ``(12, 3, 3)`` float64 vertices (m). The 8 corners are computed once, so the triangles
        share their vertices exactly (:func:`is_closed` is true).
    vnormals : numpy.ndarray
        ``(12, 3, 3)`` float64 vertex normals, the outward face normals.

    Raises
    ------
    ScatterkitValueError
        If a size is not > 0 or a value is non-finite.
    """
    c = _vec3(center, "center")
    sz = np.asarray(size, dtype=np.float64)
    if sz.shape != (3,) or not np.all(np.isfinite(sz)) or not np.all(sz > 0):
        raise ScatterkitValueError(f"box size must be 3 numbers > 0 (m), got {size!r}")
    if not math.isfinite(rotate_z_rad):
        raise ScatterkitValueError(f"rotate_z_rad must be finite, got {rotate_z_rad!r}")
    bits = np.arange(8)
    local = (np.stack([bits & 1, (bits >> 1) & 1, (bits >> 2) & 1], axis=1) - 0.5) * sz
    corners = c + local @ _rot_z(rotate_z_rad).T
    verts = np.ascontiguousarray(corners[_BOX_FACES])
    return verts, _flat_normals(verts)
