"""Compiled ray queries against a :class:`Geometry`: closest hit, occlusion, normals."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .common import _BIG, _EDGE_EPS, _PARALLEL_EPS, _STACK, _TFAR_SCALE


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _inv(d):
    if d == 0.0 or abs(d) < 1.0 / _BIG:
        return _BIG if d >= 0.0 else -_BIG
    return 1.0 / d


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _box(lo, hi, ni, ox, oy, oz, ix, iy, iz, tmin, tmax):
    """Slab test of node ``ni``; returns (hit, t_near)."""
    t0 = (lo[ni, 0] - ox) * ix
    t1 = (hi[ni, 0] - ox) * ix
    if t0 > t1:
        t0, t1 = t1, t0
    ty0 = (lo[ni, 1] - oy) * iy
    ty1 = (hi[ni, 1] - oy) * iy
    if ty0 > ty1:
        ty0, ty1 = ty1, ty0
    tz0 = (lo[ni, 2] - oz) * iz
    tz1 = (hi[ni, 2] - oz) * iz
    if tz0 > tz1:
        tz0, tz1 = tz1, tz0
    tn = max(max(t0, ty0), max(tz0, tmin))
    tf = min(min(t1, ty1), tz1) * _TFAR_SCALE
    if tf > tmax:
        tf = tmax
    return tn <= tf, tn


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _tri(tv0, te1, te2, i, ox, oy, oz, dx, dy, dz, dlen, tmin, tmax):
    """Möller-Trumbore, two-sided; returns (t, b1, b2) with t = inf on a miss."""
    e1x = te1[i, 0]
    e1y = te1[i, 1]
    e1z = te1[i, 2]
    e2x = te2[i, 0]
    e2y = te2[i, 1]
    e2z = te2[i, 2]
    px = dy * e2z - dz * e2y
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    scale = (e1x * e1x + e1y * e1y + e1z * e1z) + (e2x * e2x + e2y * e2y + e2z * e2z)
    if not abs(det) > (0.5 * _PARALLEL_EPS) * dlen * scale:
        return np.inf, 0.0, 0.0
    inv = 1.0 / det
    sx = ox - tv0[i, 0]
    sy = oy - tv0[i, 1]
    sz = oz - tv0[i, 2]
    u = (sx * px + sy * py + sz * pz) * inv
    if u < -_EDGE_EPS or u > 1.0 + _EDGE_EPS:
        return np.inf, 0.0, 0.0
    qx = sy * e1z - sz * e1y
    qy = sz * e1x - sx * e1z
    qz = sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    if v < -_EDGE_EPS or u + v > 1.0 + _EDGE_EPS:
        return np.inf, 0.0, 0.0
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    if t <= tmin or t >= tmax:
        return np.inf, 0.0, 0.0
    return t, u, v


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _sphere(sc, sr, k, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """Nearest root of sphere ``k`` in (tmin, tmax), inf if none."""
    r = sr[k]
    fx = ox - sc[k, 0]
    fy = oy - sc[k, 1]
    fz = oz - sc[k, 2]
    a = dx * dx + dy * dy + dz * dz
    bp = fx * dx + fy * dy + fz * dz
    kk = bp / a
    lx = fx - kk * dx
    ly = fy - kk * dy
    lz = fz - kk * dz
    disc = r * r - (lx * lx + ly * ly + lz * lz)  # = (b'^2 - a c) / a, without cancellation
    if disc < 0.0:
        return np.inf
    c = fx * fx + fy * fy + fz * fz - r * r
    q = -(bp + math.copysign(math.sqrt(a * disc), bp))
    if q == 0.0:
        t0 = 0.0
        t1 = 0.0
    else:
        t0 = c / q
        t1 = q / a
        if t0 > t1:
            t0, t1 = t1, t0
    if t0 > tmin and t0 < tmax:
        return t0
    if t1 > tmin and t1 < tmax:
        return t1
    return np.inf


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _intersect_impl(g, ox, oy, oz, dx, dy, dz, tmin, tmax):  # pragma: no cover - compiled
    sc = g.sph_c
    sr = g.sph_r
    best = tmax
    kind = -1
    prim = -1
    b1 = 0.0
    b2 = 0.0
    for k in range(sr.shape[0]):
        t = _sphere(sc, sr, k, ox, oy, oz, dx, dy, dz, tmin, best)
        if t < best:
            best = t
            kind = 1
            prim = k
    if g.prim_idx.shape[0] > 0:
        lo = g.node_lo
        hi = g.node_hi
        left = g.node_left
        right = g.node_right
        first = g.node_first
        count = g.node_count
        pidx = g.prim_idx
        tv0 = g.tri_v0
        te1 = g.tri_e1
        te2 = g.tri_e2
        ix = _inv(dx)
        iy = _inv(dy)
        iz = _inv(dz)
        dlen = math.sqrt(dx * dx + dy * dy + dz * dz)
        hit, tn = _box(lo, hi, 0, ox, oy, oz, ix, iy, iz, tmin, best)
        if hit:
            stack = np.empty(_STACK, np.int32)
            stack_t = np.empty(_STACK, np.float64)
            stack[0] = 0
            stack_t[0] = tn
            sp = 1
            while sp > 0:
                sp -= 1
                if stack_t[sp] > best:
                    continue
                ni = stack[sp]
                while True:
                    lc = left[ni]
                    if lc < 0:
                        f = first[ni]
                        for j in range(f, f + count[ni]):
                            i = pidx[j]
                            t, u, v = _tri(
                                tv0, te1, te2, i, ox, oy, oz, dx, dy, dz, dlen, tmin, best
                            )
                            if t < best:
                                best = t
                                kind = 0
                                prim = i
                                b1 = u
                                b2 = v
                        break
                    rc = right[ni]
                    hl, tl = _box(lo, hi, lc, ox, oy, oz, ix, iy, iz, tmin, best)
                    hr, tr = _box(lo, hi, rc, ox, oy, oz, ix, iy, iz, tmin, best)
                    if hl and hr:
                        if tl <= tr:
                            ni = lc
                            far = rc
                            tfar = tr
                        else:
                            ni = rc
                            far = lc
                            tfar = tl
                        if sp < _STACK:
                            stack[sp] = far
                            stack_t[sp] = tfar
                            sp += 1
                    elif hl:
                        ni = lc
                    elif hr:
                        ni = rc
                    else:
                        break
    if kind < 0:
        return np.inf, -1, -1, 0.0, 0.0
    return best, kind, prim, b1, b2


@njit(cache=True, fastmath=False, error_model="numpy")
def intersect(g, ox, oy, oz, dx, dy, dz, tmin, tmax):  # pragma: no cover - compiled
    """Nearest hit of the ray ``o + t d``, ``tmin < t < tmax``.

    Parameters
    ----------
    g : Geometry
        The scene.
    ox, oy, oz : float
        Ray origin (m).
    dx, dy, dz : float
        Ray direction (not necessarily unit; ``t`` is in units of its length).
    tmin, tmax : float
        Open interval of accepted ``t``.

    Returns
    -------
    t : float
        Ray parameter of the hit, ``inf`` on a miss.
    kind : int
        0 triangle, 1 sphere, -1 miss.
    prim : int
        Triangle or sphere index (-1 on a miss).
    b1, b2 : float
        Barycentric weights of ``v1`` and ``v2`` on a triangle (0 for a sphere or a miss).

    Notes
    -----
    The spheres are tested first (shortening the ray), then the BVH is walked nearer child
    first with a 64-entry stack, skipping the nodes that start beyond the nearest hit so far.
    """
    return _intersect_impl(g, ox, oy, oz, dx, dy, dz, tmin, tmax)


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _occluded_impl(g, ox, oy, oz, dx, dy, dz, tmin, tmax):  # pragma: no cover - compiled
    sc = g.sph_c
    sr = g.sph_r
    for k in range(sr.shape[0]):
        if _sphere(sc, sr, k, ox, oy, oz, dx, dy, dz, tmin, tmax) < tmax:
            return True
    if g.prim_idx.shape[0] == 0:
        return False
    lo = g.node_lo
    hi = g.node_hi
    left = g.node_left
    right = g.node_right
    first = g.node_first
    count = g.node_count
    pidx = g.prim_idx
    tv0 = g.tri_v0
    te1 = g.tri_e1
    te2 = g.tri_e2
    ix = _inv(dx)
    iy = _inv(dy)
    iz = _inv(dz)
    dlen = math.sqrt(dx * dx + dy * dy + dz * dz)
    hit, _tn = _box(lo, hi, 0, ox, oy, oz, ix, iy, iz, tmin, tmax)
    if not hit:
        return False
    stack = np.empty(_STACK, np.int32)
    stack[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        ni = stack[sp]
        while True:
            lc = left[ni]
            if lc < 0:
                f = first[ni]
                for j in range(f, f + count[ni]):
                    t, _u, _v = _tri(
                        tv0, te1, te2, pidx[j], ox, oy, oz, dx, dy, dz, dlen, tmin, tmax
                    )
                    if t < tmax:
                        return True
                break
            rc = right[ni]
            hl, tl = _box(lo, hi, lc, ox, oy, oz, ix, iy, iz, tmin, tmax)
            hr, tr = _box(lo, hi, rc, ox, oy, oz, ix, iy, iz, tmin, tmax)
            if hl and hr:
                if tl <= tr:
                    ni = lc
                    far = rc
                else:
                    ni = rc
                    far = lc
                if sp < _STACK:
                    stack[sp] = far
                    sp += 1
            elif hl:
                ni = lc
            elif hr:
                ni = rc
            else:
                break
    return False


@njit(cache=True, fastmath=False, error_model="numpy")
def occluded(g, ox, oy, oz, dx, dy, dz, tmin, tmax):  # pragma: no cover - compiled
    """Whether anything lies on the ray ``o + t d`` for ``tmin < t < tmax`` (any hit).

    Parameters are those of :func:`intersect`. Returns ``True`` at the first hit found
    (spheres first, then the BVH).
    """
    return _occluded_impl(g, ox, oy, oz, dx, dy, dz, tmin, tmax)


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _hit_normals_impl(g, kind, prim, b1, b2, px, py, pz):  # pragma: no cover - compiled
    if kind == 1:
        nx = px - g.sph_c[prim, 0]
        ny = py - g.sph_c[prim, 1]
        nz = pz - g.sph_c[prim, 2]
        ln = math.sqrt(nx * nx + ny * ny + nz * nz)
        if ln > 0.0:
            nx /= ln
            ny /= ln
            nz /= ln
        else:
            nx = 0.0
            ny = 0.0
            nz = 1.0
        return nx, ny, nz, nx, ny, nz
    if kind == 0:
        ngx = g.tri_ng[prim, 0]
        ngy = g.tri_ng[prim, 1]
        ngz = g.tri_ng[prim, 2]
        w0 = 1.0 - b1 - b2
        sx = w0 * g.tri_vn[prim, 0, 0] + b1 * g.tri_vn[prim, 1, 0] + b2 * g.tri_vn[prim, 2, 0]
        sy = w0 * g.tri_vn[prim, 0, 1] + b1 * g.tri_vn[prim, 1, 1] + b2 * g.tri_vn[prim, 2, 1]
        sz = w0 * g.tri_vn[prim, 0, 2] + b1 * g.tri_vn[prim, 1, 2] + b2 * g.tri_vn[prim, 2, 2]
        ln = math.sqrt(sx * sx + sy * sy + sz * sz)
        if ln > 1e-12:
            return sx / ln, sy / ln, sz / ln, ngx, ngy, ngz
        return ngx, ngy, ngz, ngx, ngy, ngz
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True, fastmath=False, error_model="numpy")
def hit_normals(g, kind, prim, b1, b2, px, py, pz):  # pragma: no cover - compiled
    """Shading and geometric unit normals at a hit found by :func:`intersect`.

    Parameters
    ----------
    g : Geometry
        The scene.
    kind, prim, b1, b2 :
        As returned by :func:`intersect`.
    px, py, pz : float
        Hit point (m), used for spheres.

    Returns
    -------
    nsx, nsy, nsz, ngx, ngy, ngz : float
        Shading normal (triangles: barycentric blend of the vertex normals, renormalised; the
        geometric normal where the blend vanishes) and geometric normal (right-hand rule).
        Spheres: both the outward normal ``(p - c) / |p - c|``. Not flipped toward the ray.
        All zero for a miss.
    """
    return _hit_normals_impl(g, kind, prim, b1, b2, px, py, pz)


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _object_index_impl(g, kind, prim):  # pragma: no cover - compiled
    if kind == 0:
        return np.int64(g.tri_obj[prim])
    if kind == 1:
        return np.int64(g.sph_obj[prim])
    return np.int64(-1)


@njit(cache=True, fastmath=False, error_model="numpy")
def object_index(g, kind, prim):  # pragma: no cover - compiled
    """Object index of a hit (``kind``, ``prim`` from :func:`intersect`); -1 for a miss."""
    return _object_index_impl(g, kind, prim)


@njit(cache=True, fastmath=False, error_model="numpy")
def intersect_batch(g, origins, directions, tmin, tmax):  # pragma: no cover - compiled
    """:func:`intersect` for many rays (a compiled loop; handy from Python and in tests).

    Parameters
    ----------
    g : Geometry
        The scene.
    origins, directions : numpy.ndarray
        ``(m, 3)`` float64 ray origins (m) and directions.
    tmin, tmax : float
        Open interval of accepted ``t``, the same for every ray.

    Returns
    -------
    t, kind, prim, b1, b2 : numpy.ndarray
        ``(m,)`` arrays (float64, int32, int32, float64, float64) as :func:`intersect` returns.
    """
    m = origins.shape[0]
    t_out = np.empty(m)
    k_out = np.empty(m, np.int32)
    p_out = np.empty(m, np.int32)
    b1_out = np.empty(m)
    b2_out = np.empty(m)
    for r in range(m):
        t, kind, prim, b1, b2 = intersect(
            g,
            origins[r, 0],
            origins[r, 1],
            origins[r, 2],
            directions[r, 0],
            directions[r, 1],
            directions[r, 2],
            tmin,
            tmax,
        )
        t_out[r] = t
        k_out[r] = kind
        p_out[r] = prim
        b1_out[r] = b1
        b2_out[r] = b2
    return t_out, k_out, p_out, b1_out, b2_out
