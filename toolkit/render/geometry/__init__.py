"""Scene geometry of the path tracer: triangles, spheres, a BVH and compiled ray queries.

Everything is in metres. Shapes become triangle soups, given as ``verts`` of shape
``(n, 3, 3)`` (triangle, vertex, xyz) with matching per-vertex unit normals ``vnormals``;
:func:`build_geometry` packs the soups of all objects, with the spheres, into a
:class:`Geometry`: a named tuple of C-contiguous NumPy arrays that numba functions take as
they are. The triangles are indexed by a bounding-volume hierarchy built with the binned
surface-area heuristic (leaves of at most four triangles); the spheres, few (the light sources
and a few objects), are tested one after the other before the hierarchy.

The ray queries (:func:`intersect`, :func:`occluded`, :func:`hit_normals`,
:func:`object_index`) are numba functions meant to be called from the integrator's compiled
loops (they also work from Python, slowly). A ray is ``o + t d`` for ``tmin < t < tmax``; ``d``
need not be a unit vector (``t`` is then in units of ``|d|``), and the caller offsets the
origins of secondary rays (through ``tmin`` or the origin itself): nothing here guesses an
offset.

Robustness
----------
* Triangles: Möller-Trumbore, two-sided. A ray that (nearly) lies in the plane of a triangle
  misses it: the determinant must exceed ``1e-12 |d| (|e1|^2 + |e2|^2) / 2``, i.e. the cosine
  between ray and plane must exceed about ``1e-12`` (more for slivers). The barycentric tests
  accept ``1e-12`` past the edges, so that a ray through a shared edge hits at least one of
  the two triangles. Triangles of zero area (``|e1 x e2| <= 1e-12 |e1| |e2|``) get a zero
  geometric normal and are never hit.
* Bounding boxes are padded by ``1e-11`` of their triangle's extent, and the far slab distance
  is enlarged by three ulps (``1 + 2 gamma_3``), so the hierarchy never drops a hit that the
  triangle test accepts.
* Spheres: the quadratic in the form ``a t^2 + 2 b' t + c`` with the discriminant computed as
  ``a (r^2 - |f - (b'/a) d|^2)`` (no cancellation for far or grazing rays) and the root pair
  ``q = -(b' + sign(b') sqrt(D))``, ``t = c / q`` and ``q / a`` (no cancellation in either root).
  Both roots count, so a ray from inside a sphere hits its far side.

Performance
-----------
The compiled functions use ``error_model="numpy"`` (no Python exception paths: a division by
zero gives inf, and every such case is handled explicitly); callers' own hot kernels gain
from it too. Only numba's public API is used: the traversal stack is a small array per query
and the :class:`Geometry` tuple is passed as it is. (An earlier version allocated the stack on
the machine stack and stripped the arrays' reference-counted owners with two LLVM intrinsics;
measured interleaved on ``examples/render/classic.toml``, 0.31 against 0.32 Mpaths/s on 2
shared cores at load 5, no measurable difference with numba 0.68.)
``benchmarks/bench_render_geometry.py`` times the BVH build and the queries.
"""


from __future__ import annotations

from .bvh import build_geometry
from .common import LEAF_SIZE, MESH_SUFFIXES, Geometry, MeshError
from .mesh import is_closed, load_mesh, point_inside
from .queries import hit_normals, intersect, intersect_batch, object_index, occluded
from .shapes import box_triangles, rect_triangles

__all__ = [
    "LEAF_SIZE",
    "MESH_SUFFIXES",
    "Geometry",
    "MeshError",
    "box_triangles",
    "build_geometry",
    "hit_normals",
    "intersect",
    "intersect_batch",
    "is_closed",
    "load_mesh",
    "object_index",
    "occluded",
    "point_inside",
    "rect_triangles",
]

