"""Packing triangle soups and spheres into a :class:`Geometry` with a binned-SAH BVH."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from scatterkit.errors import ScatterkitValueError

from .common import _BOX_PAD, _MEDIAN_DEPTH, _N_BINS, LEAF_SIZE, Geometry
from .mesh import _as_verts
from .shapes import _vec3


@njit(cache=True, fastmath=False, error_model="numpy")
def _half_area(lx, ly, lz, hx, hy, hz):
    dx = hx - lx
    dy = hy - ly
    dz = hz - lz
    return dx * dy + dy * dz + dz * dx


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _bin_of(c, lo, scale, nb):
    b = int((c - lo) * scale)
    if b >= nb:
        return nb - 1
    if b < 0:
        return 0
    return b


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _swap_rows(w, idx, i, j):
    for a in range(9):
        x = w[i, a]
        w[i, a] = w[j, a]
        w[j, a] = x
    p = idx[i]
    idx[i] = idx[j]
    idx[j] = p


@njit(cache=True, fastmath=False, error_model="numpy")
def _build_bvh(blo, bhi, cen):  # pragma: no cover - compiled
    """Binned-SAH BVH over boxes ``blo``/``bhi`` with centroids ``cen``, all ``(n, 3)``.

    The boxes and centroids are copied into one working array whose rows are partitioned with
    the triangle indices, so that every pass over a node reads contiguous memory.
    """
    n = blo.shape[0]
    idx = np.arange(n).astype(np.int32)
    max_nodes = max(2 * n - 1, 1)
    node_lo = np.zeros((max_nodes, 3))
    node_hi = np.zeros((max_nodes, 3))
    left = np.full(max_nodes, -1, np.int32)
    right = np.full(max_nodes, -1, np.int32)
    first = np.zeros(max_nodes, np.int32)
    count = np.zeros(max_nodes, np.int32)
    if n == 0:
        return node_lo[:1], node_hi[:1], left[:1], right[:1], first[:1], count[:1], idx

    # w[k] = (box lo xyz, box hi xyz, centroid xyz) of the triangle idx[k]
    w = np.empty((n, 9))
    for k in range(n):
        for a in range(3):
            w[k, a] = blo[k, a]
            w[k, 3 + a] = bhi[k, a]
            w[k, 6 + a] = cen[k, a]

    nb = _N_BINS
    st_node = np.empty(256, np.int64)
    st_s = np.empty(256, np.int64)
    st_e = np.empty(256, np.int64)
    st_d = np.empty(256, np.int64)
    bin_n = np.empty((3, nb), np.int64)
    bin_b = np.empty((3, nb, 6))
    r_area = np.empty(nb)
    r_n = np.empty(nb, np.int64)
    bnd = np.empty(12)  # box lo, box hi, centroid lo, centroid hi
    scale = np.empty(3)
    acc = np.empty(6)
    inf = np.inf

    st_node[0] = 0
    st_s[0] = 0
    st_e[0] = n
    st_d[0] = 0
    sp = 1
    n_nodes = 1
    while sp > 0:
        sp -= 1
        ni = st_node[sp]
        s = st_s[sp]
        e = st_e[sp]
        depth = st_d[sp]
        for a in range(3):
            bnd[a] = inf
            bnd[3 + a] = -inf
            bnd[6 + a] = inf
            bnd[9 + a] = -inf
        for k in range(s, e):
            for a in range(3):
                bnd[a] = min(bnd[a], w[k, a])
                bnd[3 + a] = max(bnd[3 + a], w[k, 3 + a])
                bnd[6 + a] = min(bnd[6 + a], w[k, 6 + a])
                bnd[9 + a] = max(bnd[9 + a], w[k, 6 + a])
        for a in range(3):
            node_lo[ni, a] = bnd[a]
            node_hi[ni, a] = bnd[3 + a]
        cnt = e - s
        if cnt <= LEAF_SIZE:
            first[ni] = s
            count[ni] = cnt
            continue

        big = 0
        for a in range(1, 3):
            if bnd[9 + a] - bnd[6 + a] > bnd[9 + big] - bnd[6 + big]:
                big = a
        mid = -1
        if not bnd[9 + big] - bnd[6 + big] > 0.0:
            mid = s + cnt // 2  # all centroids equal: any split is as good
        elif depth >= _MEDIAN_DEPTH:
            mid = s + cnt // 2  # depth guard: halve (the SAH never gets here in practice)
        else:
            for a in range(3):
                ext = bnd[9 + a] - bnd[6 + a]
                scale[a] = nb / ext if ext > 0.0 else 0.0
                for b in range(nb):
                    bin_n[a, b] = 0
                    for j in range(3):
                        bin_b[a, b, j] = inf
                        bin_b[a, b, 3 + j] = -inf
            for k in range(s, e):
                for a in range(3):
                    if scale[a] == 0.0:
                        continue
                    b = _bin_of(w[k, 6 + a], bnd[6 + a], scale[a], nb)
                    bin_n[a, b] += 1
                    for j in range(3):
                        bin_b[a, b, j] = min(bin_b[a, b, j], w[k, j])
                        bin_b[a, b, 3 + j] = max(bin_b[a, b, 3 + j], w[k, 3 + j])
            best_cost = inf
            best_axis = -1
            best_bin = -1
            for a in range(3):
                if scale[a] == 0.0:
                    continue
                # sweep from the right: box area and count of bins b .. nb-1
                for j in range(3):
                    acc[j] = inf
                    acc[3 + j] = -inf
                m = 0
                for b in range(nb - 1, 0, -1):
                    if bin_n[a, b] > 0:
                        m += bin_n[a, b]
                        for j in range(3):
                            acc[j] = min(acc[j], bin_b[a, b, j])
                            acc[3 + j] = max(acc[3 + j], bin_b[a, b, 3 + j])
                    r_n[b] = m
                    r_area[b] = (
                        _half_area(acc[0], acc[1], acc[2], acc[3], acc[4], acc[5]) if m else 0.0
                    )
                for j in range(3):
                    acc[j] = inf
                    acc[3 + j] = -inf
                m = 0
                for b in range(nb - 1):
                    if bin_n[a, b] > 0:
                        m += bin_n[a, b]
                        for j in range(3):
                            acc[j] = min(acc[j], bin_b[a, b, j])
                            acc[3 + j] = max(acc[3 + j], bin_b[a, b, 3 + j])
                    if m == 0 or r_n[b + 1] == 0:
                        continue
                    cost = (
                        m * _half_area(acc[0], acc[1], acc[2], acc[3], acc[4], acc[5])
                        + r_n[b + 1] * r_area[b + 1]
                    )
                    if cost < best_cost:
                        best_cost = cost
                        best_axis = a
                        best_bin = b
            if best_axis >= 0:
                a = best_axis
                i = s
                j = e - 1
                while i <= j:
                    if _bin_of(w[i, 6 + a], bnd[6 + a], scale[a], nb) <= best_bin:
                        i += 1
                    else:
                        _swap_rows(w, idx, i, j)
                        j -= 1
                mid = i
            if mid <= s or mid >= e:
                mid = s + cnt // 2
        lc = n_nodes
        rc = n_nodes + 1
        n_nodes += 2
        left[ni] = lc
        right[ni] = rc
        st_node[sp] = rc
        st_s[sp] = mid
        st_e[sp] = e
        st_d[sp] = depth + 1
        sp += 1
        st_node[sp] = lc
        st_s[sp] = s
        st_e[sp] = mid
        st_d[sp] = depth + 1
        sp += 1
    return (
        node_lo[:n_nodes].copy(),
        node_hi[:n_nodes].copy(),
        left[:n_nodes].copy(),
        right[:n_nodes].copy(),
        first[:n_nodes].copy(),
        count[:n_nodes].copy(),
        idx,
    )


@njit(cache=True, fastmath=False, error_model="numpy")
def _prepare(V, VN):  # pragma: no cover - compiled
    """Edges, unit normals and padded boxes of the triangles ``V`` ``(n, 3, 3)``.

    ``VN`` holds the vertex normals, NaN (or zero) where the geometric normal is to be used.
    """
    n = V.shape[0]
    v0 = np.empty((n, 3))
    e1 = np.empty((n, 3))
    e2 = np.empty((n, 3))
    ng = np.zeros((n, 3))
    vn = np.empty((n, 3, 3))
    blo = np.empty((n, 3))
    bhi = np.empty((n, 3))
    cen = np.empty((n, 3))
    for i in range(n):
        for a in range(3):
            v0[i, a] = V[i, 0, a]
            e1[i, a] = V[i, 1, a] - V[i, 0, a]
            e2[i, a] = V[i, 2, a] - V[i, 0, a]
        cx = e1[i, 1] * e2[i, 2] - e1[i, 2] * e2[i, 1]
        cy = e1[i, 2] * e2[i, 0] - e1[i, 0] * e2[i, 2]
        cz = e1[i, 0] * e2[i, 1] - e1[i, 1] * e2[i, 0]
        ln = math.sqrt(cx * cx + cy * cy + cz * cz)
        l1 = math.sqrt(e1[i, 0] ** 2 + e1[i, 1] ** 2 + e1[i, 2] ** 2)
        l2 = math.sqrt(e2[i, 0] ** 2 + e2[i, 1] ** 2 + e2[i, 2] ** 2)
        if ln > 1e-12 * l1 * l2:
            ng[i, 0] = cx / ln
            ng[i, 1] = cy / ln
            ng[i, 2] = cz / ln
        for k in range(3):
            x = VN[i, k, 0]
            y = VN[i, k, 1]
            z = VN[i, k, 2]
            lk = math.sqrt(x * x + y * y + z * z)
            if lk > 0.0 and lk < np.inf:
                vn[i, k, 0] = x / lk
                vn[i, k, 1] = y / lk
                vn[i, k, 2] = z / lk
            else:
                vn[i, k, 0] = ng[i, 0]
                vn[i, k, 1] = ng[i, 1]
                vn[i, k, 2] = ng[i, 2]
        ext = 0.0
        for a in range(3):
            lo = min(V[i, 0, a], min(V[i, 1, a], V[i, 2, a]))
            hi = max(V[i, 0, a], max(V[i, 1, a], V[i, 2, a]))
            blo[i, a] = lo
            bhi[i, a] = hi
            ext = max(ext, hi - lo)
        pad = _BOX_PAD * ext
        for a in range(3):
            blo[i, a] -= pad
            bhi[i, a] += pad
            cen[i, a] = 0.5 * (blo[i, a] + bhi[i, a])
    return v0, e1, e2, ng, vn, blo, bhi, cen


def build_geometry(
    tri_groups: Sequence[tuple[np.ndarray, np.ndarray | None, int]],
    spheres: Sequence[tuple[Sequence[float] | np.ndarray, float, int]],
) -> Geometry:
    """Pack triangle soups and spheres into a :class:`Geometry` with a BVH over the triangles.

    Parameters
    ----------
    tri_groups : sequence of (verts, vnormals, obj_id)
        Per object: ``verts`` ``(n, 3, 3)`` (m), ``vnormals`` ``(n, 3, 3)`` vertex normals (or
        ``None`` for flat shading; renormalised, and replaced by the geometric normal where
        zero or non-finite), and the integer object index. Triangles keep their order: triangle
        ``k`` of the result is the ``k``-th of the concatenated groups.
    spheres : sequence of (center, radius, obj_id)
        Per sphere: centre ``(3,)`` (m), radius > 0 (m) and the object index.

    Returns
    -------
    Geometry
        The arrays; zero triangles or zero spheres give ``(0, 3)``-shaped arrays and a BVH of
        one empty leaf.

    Raises
    ------
    ScatterkitValueError
        On wrong shapes, non-finite vertices, or a radius that is not finite and > 0.

    Notes
    -----
    The BVH is built with the binned surface-area heuristic (16 bins per axis over the
    centroids of the triangles' boxes) and leaves of at most four triangles; below depth 36 a
    node's triangles are halved instead, so that the depth stays within the 64-entry traversal
    stack. One million triangles take about a second.
    """
    vs: list[np.ndarray] = []
    ns: list[np.ndarray] = []
    objs: list[np.ndarray] = []
    for k, group in enumerate(tri_groups):
        verts, vnormals, obj_id = group
        v = _as_verts(verts, f"tri_groups[{k}] verts")
        if not np.all(np.isfinite(v)):
            raise ScatterkitValueError(f"tri_groups[{k}] (object {obj_id}): non-finite vertices")
        vs.append(v)
        if vnormals is None:
            ns.append(np.zeros(v.shape))
        else:
            vn = np.asarray(vnormals, dtype=np.float64)
            if vn.shape != v.shape:
                raise ScatterkitValueError(
                    f"tri_groups[{k}] vnormals shape {vn.shape} differs from verts {v.shape}"
                )
            ns.append(vn)
        objs.append(np.full(len(v), int(obj_id), dtype=np.int32))
    if len(vs) == 1:
        V, VN, tri_obj = vs[0], ns[0], objs[0]
    elif vs:
        V = np.concatenate(vs)
        VN = np.concatenate(ns)
        tri_obj = np.concatenate(objs)
    else:
        V = np.zeros((0, 3, 3))
        VN = np.zeros((0, 3, 3))
        tri_obj = np.zeros(0, np.int32)
    n_tri = len(V)
    if n_tri > np.iinfo(np.int32).max // 2:
        raise ScatterkitValueError(f"too many triangles ({n_tri}) for int32 BVH indices")

    v0, e1, e2, ng, tri_vn, blo, bhi, cen = _prepare(
        np.ascontiguousarray(V), np.ascontiguousarray(VN)
    )
    node_lo, node_hi, left, right, first, count, prim = _build_bvh(blo, bhi, cen)

    cs: list[np.ndarray] = []
    rs: list[float] = []
    so: list[int] = []
    for k, (center, radius, obj_id) in enumerate(spheres):
        cs.append(_vec3(center, f"spheres[{k}] center"))
        r = float(radius)
        if not (math.isfinite(r) and r > 0):
            raise ScatterkitValueError(f"spheres[{k}] radius must be finite and > 0 (m), got {r}")
        rs.append(r)
        so.append(int(obj_id))
    sph_c = np.array(cs, dtype=np.float64).reshape(-1, 3)
    sph_r = np.array(rs, dtype=np.float64).reshape(-1)
    sph_obj = np.array(so, dtype=np.int32).reshape(-1)

    c = np.ascontiguousarray
    return Geometry(
        tri_v0=c(v0),
        tri_e1=c(e1),
        tri_e2=c(e2),
        tri_ng=c(ng),
        tri_vn=tri_vn,
        tri_obj=c(tri_obj, dtype=np.int32),
        sph_c=c(sph_c),
        sph_r=c(sph_r),
        sph_obj=c(sph_obj),
        node_lo=c(node_lo),
        node_hi=c(node_hi),
        node_left=c(left),
        node_right=c(right),
        node_first=c(first),
        node_count=c(count),
        prim_idx=c(prim),
    )
