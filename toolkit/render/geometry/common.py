"""Constants and array containers shared by the geometry modules (lengths in metres)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from scatterkit.errors import ScatterkitValueError

#: File suffixes :func:`~scatterkit.render.geometry.load_mesh` accepts (read by trimesh).
MESH_SUFFIXES: tuple[str, ...] = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")

#: Maximum number of triangles in a BVH leaf.
LEAF_SIZE = 4
#: Number of centroid bins per axis of the binned surface-area heuristic.
_N_BINS = 16
#: Depth from which the build halves the triangle range instead of using the SAH (keeps the
#: depth below the 64-entry traversal stack for any input up to ~1e7 triangles).
_MEDIAN_DEPTH = 36
_STACK = 64
#: Rays closer than about this cosine to a triangle's plane miss it.
_PARALLEL_EPS = 1e-12
#: Barycentric tolerance past the edges (dimensionless).
_EDGE_EPS = 1e-12
#: Relative padding of the triangles' bounding boxes.
_BOX_PAD = 1e-11
_EPS_MACH = 2.0**-53
#: Far slab distance scale, 1 + 2 gamma_3 (Pharr, Jakob & Humphreys, PBRT 3rd ed., 3.9.2).
_TFAR_SCALE = 1.0 + 2.0 * (3.0 * _EPS_MACH / (1.0 - 3.0 * _EPS_MACH))
#: Substitute for 1/0 in the slab test (finite, so (lo - o) * inv is never NaN).
_BIG = 1e300


class MeshError(ScatterkitValueError):
    """A mesh file cannot be used: missing, unreadable, empty, non-finite or too large.

    The message is one line naming the file and what is wrong.
    """


class Geometry(NamedTuple):
    """Triangles, spheres and the BVH over the triangles, as numba-ready arrays.

    All arrays are C-contiguous; lengths in metres. Build it with :func:`build_geometry`.

    Attributes
    ----------
    tri_v0 : numpy.ndarray
        ``(n_tri, 3)`` float64, first vertex of each triangle (m).
    tri_e1, tri_e2 : numpy.ndarray
        ``(n_tri, 3)`` float64, edges ``v1 - v0`` and ``v2 - v0`` (m).
    tri_ng : numpy.ndarray
        ``(n_tri, 3)`` float64, unit geometric normal ``e1 x e2 / |e1 x e2|`` (right-hand rule
        on v0, v1, v2); zero for a triangle of zero area (never hit).
    tri_vn : numpy.ndarray
        ``(n_tri, 3, 3)`` float64, unit vertex normals (equal to ``tri_ng`` for flat shading).
    tri_obj : numpy.ndarray
        ``(n_tri,)`` int32, object index of each triangle.
    sph_c : numpy.ndarray
        ``(n_sph, 3)`` float64, sphere centres (m).
    sph_r : numpy.ndarray
        ``(n_sph,)`` float64, sphere radii (m).
    sph_obj : numpy.ndarray
        ``(n_sph,)`` int32, object index of each sphere.
    node_lo, node_hi : numpy.ndarray
        ``(n_nodes, 3)`` float64, bounding box of each BVH node (m). Node 0 is the root.
    node_left, node_right : numpy.ndarray
        ``(n_nodes,)`` int32, child nodes, ``-1`` for a leaf.
    node_first : numpy.ndarray
        ``(n_nodes,)`` int32, first entry of a leaf's triangles in ``prim_idx``.
    node_count : numpy.ndarray
        ``(n_nodes,)`` int32, number of triangles of a leaf (at most 4; 0 for inner nodes).
    prim_idx : numpy.ndarray
        ``(n_tri,)`` int32, triangle indices in leaf order.
    """

    tri_v0: np.ndarray
    tri_e1: np.ndarray
    tri_e2: np.ndarray
    tri_ng: np.ndarray
    tri_vn: np.ndarray
    tri_obj: np.ndarray
    sph_c: np.ndarray
    sph_r: np.ndarray
    sph_obj: np.ndarray
    node_lo: np.ndarray
    node_hi: np.ndarray
    node_left: np.ndarray
    node_right: np.ndarray
    node_first: np.ndarray
    node_count: np.ndarray
    prim_idx: np.ndarray
