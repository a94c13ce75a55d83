"""Mesh files (read through trimesh) and closed-mesh tests: inside/outside by ray parity."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from scatterkit.errors import ScatterkitValueError

from .common import MESH_SUFFIXES, MeshError
from .shapes import _flat_normals, _rot_z, _vec3


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if len(text) > 200:
        text = text[:197] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def load_mesh(
    path: str | os.PathLike[str],
    *,
    scale: float = 1.0,
    translate: Sequence[float] = (0.0, 0.0, 0.0),
    rotate_z_rad: float = 0.0,
    smooth: bool = False,
    max_triangles: int = 5_000_000,
) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh (OBJ, STL, PLY, OFF, GLB/glTF) with trimesh and place it.

    The file's coordinates are taken as metres, scaled by ``scale``, rotated about the z axis by
    ``rotate_z_rad`` and translated by ``translate``, in that order. Duplicate vertices are
    merged and triangles of zero area dropped. A closed mesh whose winding is inconsistent is
    rewound, and one wound inward is turned outward, so that its geometric normals point out.

    Parameters
    ----------
    path : str or os.PathLike
        Mesh file; the format follows the suffix (see :data:`MESH_SUFFIXES`).
    scale : float
        Factor from file units to metres, > 0.
    translate : array_like, shape (3,)
        Translation applied last (m).
    rotate_z_rad : float
        Rotation about the z axis through the origin (rad).
    smooth : bool
        ``True``: vertex normals from the merged mesh (angle-weighted, trimesh), for shading
        normals interpolated across triangles; ``False``: flat (vertex normals equal to the
        geometric normal).
    max_triangles : int
        Largest accepted number of triangles.

    Returns
    -------
    verts : numpy.ndarray
        ``(n, 3, 3)`` float64 vertices (m).
    vnormals : numpy.ndarray
        ``(n, 3, 3)`` float64 unit vertex normals.

    Raises
    ------
    MeshError
        If the file is missing, empty, unreadable or of an unsupported format, holds no
        triangles, has non-finite or out-of-range vertex data, or more than ``max_triangles``
        triangles. The message is one line naming the file. Errors from inside trimesh are
        wrapped, never passed on.
    ScatterkitValueError
        If ``scale``, ``translate`` or ``rotate_z_rad`` are invalid.
    """
    p = Path(path)
    if not (math.isfinite(scale) and scale > 0):
        raise ScatterkitValueError(f"mesh scale must be a finite number > 0, got {scale!r}")
    if not math.isfinite(rotate_z_rad):
        raise ScatterkitValueError(f"rotate_z_rad must be finite, got {rotate_z_rad!r}")
    shift = _vec3(translate, "translate")
    suffix = p.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshError(
            f"{p}: unsupported mesh format {suffix or '(no suffix)'!r}"
            f" (expected one of {', '.join(MESH_SUFFIXES)})"
        )
    if not p.exists():
        raise MeshError(f"{p}: mesh file not found")
    if not p.is_file():
        raise MeshError(f"{p}: not a regular file")
    try:
        if p.stat().st_size == 0:
            raise MeshError(f"{p}: mesh file is empty")
    except OSError as exc:
        raise MeshError(f"{p}: cannot read mesh file ({_one_line(exc)})") from None

    try:
        import trimesh

        loaded = trimesh.load(str(p), force="mesh", process=False)
    except MeshError:
        raise
    except Exception as exc:  # trimesh raises anything on a bad file: wrap it
        raise MeshError(f"{p}: cannot read mesh ({_one_line(exc)})") from None

    vertices = getattr(loaded, "vertices", None)
    faces = getattr(loaded, "faces", None)
    if vertices is None or faces is None:
        raise MeshError(f"{p}: file holds no triangle mesh (got {type(loaded).__name__})")
    try:
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
    except Exception as exc:
        raise MeshError(f"{p}: cannot read mesh arrays ({_one_line(exc)})") from None
    if faces.size == 0:
        raise MeshError(f"{p}: mesh holds no triangles")
    if faces.ndim != 2 or faces.shape[1] != 3 or vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshError(
            f"{p}: unexpected mesh layout (faces {faces.shape}, vertices {vertices.shape})"
        )
    if len(faces) > max_triangles:
        raise MeshError(
            f"{p}: mesh has {len(faces)} triangles, more than max_triangles={max_triangles}"
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f"{p}: face indices outside the {len(vertices)} vertices")
    used = np.unique(faces)
    bad = ~np.all(np.isfinite(vertices[used]), axis=1)
    if np.any(bad):
        raise MeshError(
            f"{p}: {int(bad.sum())} of the {len(used)} vertices used by triangles are not finite"
        )

    try:
        mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
        mesh.merge_vertices()
        mesh.update_faces(mesh.nondegenerate_faces())
        mesh.remove_unreferenced_vertices()
        if len(mesh.faces) == 0:
            raise MeshError(f"{p}: every triangle ({len(faces)}) has zero area")
        if mesh.is_watertight:
            if not mesh.is_winding_consistent:
                trimesh.repair.fix_winding(mesh)
            if mesh.is_winding_consistent and mesh.volume < 0:
                mesh.invert()
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64)
        vn = np.asarray(mesh.vertex_normals, dtype=np.float64) if smooth else None
    except MeshError:
        raise
    except Exception as exc:
        raise MeshError(f"{p}: cannot process mesh ({_one_line(exc)})") from None

    rot = _rot_z(rotate_z_rad)
    v = (v * scale) @ rot.T + shift
    if not np.all(np.isfinite(v)):
        raise MeshError(f"{p}: vertices overflow after scale {scale!r}")
    verts = np.ascontiguousarray(v[f])
    flat = _flat_normals(verts)
    if vn is None:
        return verts, flat
    vnormals = (vn @ rot.T)[f]
    ln = np.linalg.norm(vnormals, axis=2, keepdims=True)
    good = np.isfinite(ln) & (ln > 0)
    vnormals = np.where(good, vnormals / np.where(good, ln, 1.0), flat)
    return verts, np.ascontiguousarray(vnormals)


def _as_verts(verts: np.ndarray, name: str = "verts") -> np.ndarray:
    v = np.asarray(verts, dtype=np.float64)
    if v.ndim != 3 or v.shape[1:] != (3, 3):
        raise ScatterkitValueError(f"{name} must have shape (n, 3, 3), got {v.shape}")
    return v


def is_closed(verts: np.ndarray) -> bool:
    """Whether a triangle soup is a closed, consistently oriented surface.

    Vertices closer than ``1e-9`` of the bounding-box diagonal count as the same. The surface is
    closed when every edge belongs to exactly two triangles that run through it in opposite
    directions (a watertight, orientable surface: what a medium container needs, so that the
    geometric normals tell inside from outside). Triangles of zero area are ignored.

    Parameters
    ----------
    verts : numpy.ndarray
        ``(n, 3, 3)`` vertices (m).

    Returns
    -------
    bool
        ``True`` for a closed surface; ``False`` for an empty soup.
    """
    v = _as_verts(verts)
    if len(v) == 0 or not np.all(np.isfinite(v)):
        return False
    pts = v.reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    if not diag > 0:
        return False
    key = np.round((pts - pts.min(axis=0)) / (1e-9 * diag)).astype(np.int64)
    _, ids = np.unique(key, axis=0, return_inverse=True)
    ids = ids.reshape(-1, 3)
    ok = (ids[:, 0] != ids[:, 1]) & (ids[:, 1] != ids[:, 2]) & (ids[:, 2] != ids[:, 0])
    ids = ids[ok]
    if len(ids) == 0:
        return False
    a = ids.reshape(-1)
    b = np.roll(ids, -1, axis=1).reshape(-1)
    nv = int(a.max()) + 1
    directed = a * nv + b
    if np.unique(directed).size != directed.size:  # an edge run twice the same way
        return False
    reverse = b * nv + a
    return bool(np.all(np.isin(reverse, directed, assume_unique=True)))


#: Ray directions of the parity test (unrelated to any axis or diagonal).
_PARITY_DIRS = np.array(
    [
        [0.2852, 0.5123, 0.8100],
        [-0.6316, 0.2197, -0.7441],
        [0.4027, -0.8683, 0.2914],
        [-0.3517, -0.4461, 0.8231],
        [0.7711, 0.3342, -0.5419],
    ]
)


def point_inside(verts: np.ndarray, point: Sequence[float] | np.ndarray) -> bool:
    """Whether a point lies inside a closed triangle mesh (ray parity, majority of 5 rays).

    Parameters
    ----------
    verts : numpy.ndarray
        ``(n, 3, 3)`` vertices (m) of a closed mesh (see :func:`is_closed`); for an open
        surface the answer means nothing.
    point : array_like, shape (3,)
        The point (m).

    Returns
    -------
    bool
        ``True`` when most of five rays from the point cross the surface an odd number of
        times. A point on the surface may go either way.
    """
    v = _as_verts(verts)
    o = _vec3(point, "point")
    if len(v) == 0:
        return False
    v0 = v[:, 0]
    e1 = v[:, 1] - v0
    e2 = v[:, 2] - v0
    s = o - v0
    q = np.cross(s, e1)
    votes = 0
    with np.errstate(divide="ignore", invalid="ignore"):
        for d in _PARITY_DIRS:
            pv = np.cross(d, e2)
            det = np.einsum("ij,ij->i", e1, pv)
            inv = 1.0 / det
            u = np.einsum("ij,ij->i", s, pv) * inv
            w = (q @ d) * inv
            t = np.einsum("ij,ij->i", e2, q) * inv
            hit = (det != 0) & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
            votes += int(np.count_nonzero(hit)) & 1
    return votes >= 3
