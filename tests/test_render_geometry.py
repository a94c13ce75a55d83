"""Tests of scatterkit.render.geometry: shapes, mesh files, the BVH and the compiled ray queries.

The BVH must give exactly the hits of a brute-force test of every triangle; spheres are hit from
outside and inside; the shapes are closed and oriented as documented; bad mesh files raise a
one-line :class:`MeshError`, never an exception from inside trimesh.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from numba import njit

from scatterkit.errors import ScatterkitValueError
from scatterkit.render.geometry import (
    LEAF_SIZE,
    Geometry,
    MeshError,
    box_triangles,
    build_geometry,
    hit_normals,
    intersect,
    intersect_batch,
    is_closed,
    load_mesh,
    object_index,
    occluded,
    point_inside,
    rect_triangles,
)

PARALLEL_EPS = 1e-12
EDGE_EPS = 1e-12


def _soup(n, size, seed):
    rng = np.random.default_rng(seed)
    return rng.random((n, 1, 3)) + size * (rng.random((n, 3, 3)) - 0.5)


def _rays(m, seed):
    """Rays from a box around the unit cube toward points inside it, plus random directions."""
    rng = np.random.default_rng(seed)
    o = rng.random((m, 3)) * 1.6 - 0.3
    target = rng.random((m, 3))
    d = target - o
    d[m // 2 :] = rng.normal(size=(m - m // 2, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[::7] *= 3.0  # non-unit directions: t is in units of |d|
    return np.ascontiguousarray(o), np.ascontiguousarray(d)


def _brute_force(verts, o, d, tmin, tmax):
    """Nearest Möller-Trumbore hit of every ray on every triangle, in NumPy (same tolerances)."""
    v0 = verts[:, 0]
    e1 = verts[:, 1] - v0
    e2 = verts[:, 2] - v0
    scale = np.sum(e1 * e1, axis=1) + np.sum(e2 * e2, axis=1)
    t_out = np.full(len(o), np.inf)
    p_out = np.full(len(o), -1)
    b_out = np.zeros((len(o), 2))
    for a in range(0, len(o), 500):
        oo = o[a : a + 500, None, :]
        dd = d[a : a + 500, None, :]
        pv = np.cross(dd, e2[None])
        det = np.sum(e1[None] * pv, axis=2)
        dlen = np.linalg.norm(dd, axis=2)
        ok = np.abs(det) > 0.5 * PARALLEL_EPS * dlen * scale[None]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = oo - v0[None]
            u = np.sum(s * pv, axis=2) * inv
            q = np.cross(s, e1[None])
            v = np.sum(dd * q, axis=2) * inv
            t = np.sum(e2[None] * q, axis=2) * inv
            ok &= (u >= -EDGE_EPS) & (u <= 1 + EDGE_EPS) & (v >= -EDGE_EPS)
            ok &= (u + v <= 1 + EDGE_EPS) & (t > tmin) & (t < tmax)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        rows = np.arange(len(k))
        hit = np.isfinite(t[rows, k])
        t_out[a : a + 500] = np.where(hit, t[rows, k], np.inf)
        p_out[a : a + 500] = np.where(hit, k, -1)
        b_out[a : a + 500, 0] = np.where(hit, u[rows, k], 0.0)
        b_out[a : a + 500, 1] = np.where(hit, v[rows, k], 0.0)
    return t_out, p_out, b_out


@pytest.fixture(scope="module")
def soup_scene():
    verts = _soup(1000, 0.15, seed=11)
    verts[5] = [[0.2, 0.2, 0.2], [0.4, 0.4, 0.4], [0.8, 0.8, 0.8]]  # zero area: never hit
    geom = build_geometry([(verts[:600], None, 0), (verts[600:], None, 1)], [])
    return verts, geom


# --------------------------------------------------------------------------------------------
# BVH
# --------------------------------------------------------------------------------------------


def test_bvh_structure(soup_scene):
    verts, g = soup_scene
    assert isinstance(g, Geometry)
    for arr in g:
        assert arr.flags.c_contiguous
    assert g.tri_obj.dtype == np.int32 and g.prim_idx.dtype == np.int32
    leaves = g.node_left < 0
    assert np.all(g.node_count[leaves] <= LEAF_SIZE)
    assert np.all(g.node_count[~leaves] == 0)
    assert np.all(g.node_right[~leaves] >= 0) and np.all(g.node_right[leaves] == -1)
    # every triangle in exactly one leaf, inside the leaf's box
    seen = np.concatenate(
        [
            g.prim_idx[f : f + c]
            for f, c in zip(g.node_first[leaves], g.node_count[leaves], strict=True)
        ]
    )
    assert np.array_equal(np.sort(seen), np.arange(len(verts)))
    for node in np.flatnonzero(leaves):
        tri = g.prim_idx[g.node_first[node] : g.node_first[node] + g.node_count[node]]
        assert np.all(verts[tri].min(axis=1) >= g.node_lo[node])
        assert np.all(verts[tri].max(axis=1) <= g.node_hi[node])
    inner = np.flatnonzero(~leaves)
    for child in (g.node_left[inner], g.node_right[inner]):
        assert np.all(g.node_lo[child] >= g.node_lo[inner])
        assert np.all(g.node_hi[child] <= g.node_hi[inner])
    assert np.array_equal(g.tri_obj, np.repeat([0, 1], [600, 400]))
    np.testing.assert_allclose(np.linalg.norm(g.tri_ng[np.arange(1000) != 5], axis=1), 1.0)
    assert np.all(g.tri_ng[5] == 0.0)


def test_bvh_matches_brute_force(soup_scene):
    verts, g = soup_scene
    o, d = _rays(10_000, seed=5)
    t, kind, prim, b1, b2 = intersect_batch(g, o, d, 0.0, np.inf)
    t_ref, p_ref, b_ref = _brute_force(verts, o, d, 0.0, np.inf)
    hit = p_ref >= 0
    assert 0.3 < hit.mean() < 0.95  # the test means something
    assert np.array_equal(kind, np.where(hit, 0, -1))
    assert np.array_equal(prim, p_ref)
    np.testing.assert_allclose(t[hit], t_ref[hit], rtol=1e-9, atol=1e-12)
    assert np.all(np.isinf(t[~hit]))
    np.testing.assert_allclose(b1[hit], b_ref[hit, 0], atol=1e-9)
    np.testing.assert_allclose(b2[hit], b_ref[hit, 1], atol=1e-9)
    assert not np.any(prim == 5)


def test_bvh_respects_tmin_tmax(soup_scene):
    verts, g = soup_scene
    o, d = _rays(2000, seed=6)
    t_ref, _, _ = _brute_force(verts, o, d, 0.0, np.inf)
    t_first = np.where(np.isfinite(t_ref), t_ref, 1.0)
    # from just past the first hit: the second hit, as brute force finds it
    tmin = t_first * (1 + 1e-9)
    for r in range(0, 2000, 10):
        got = intersect(g, *o[r], *d[r], tmin[r], np.inf)
        ref_t, ref_p, _ = _brute_force(verts, o[r : r + 1], d[r : r + 1], tmin[r], np.inf)
        assert got[2] == ref_p[0]
        if ref_p[0] >= 0:
            assert got[0] == pytest.approx(ref_t[0], rel=1e-9)
    # tmax just before the first hit: nothing
    for r in np.flatnonzero(np.isfinite(t_ref))[:200]:
        assert intersect(g, *o[r], *d[r], 0.0, t_ref[r] * (1 - 1e-9))[1] == -1


def test_occluded_agrees_with_intersect(soup_scene):
    verts, _ = soup_scene
    g2 = build_geometry([(verts, None, 0)], [((0.5, 0.5, 0.5), 0.1, 2), ((0.2, 0.8, 0.3), 0.05, 3)])
    o, d = _rays(3000, seed=7)
    rng = np.random.default_rng(8)
    tmax = rng.random(3000) * 1.5
    t, kind, _, _, _ = intersect_batch(g2, o, d, 0.0, np.inf)
    assert np.any(kind == 1) and np.any(kind == 0)
    for r in range(3000):
        assert occluded(g2, *o[r], *d[r], 0.0, tmax[r]) == bool(t[r] < tmax[r])


def test_intersect_from_user_njit(soup_scene):
    """The queries work inside a user's compiled loop (as the integrator calls them)."""
    _, g = soup_scene

    @njit
    def first_objects(g, o, d):
        out = np.empty(o.shape[0], np.int64)
        for r in range(o.shape[0]):
            hit = intersect(g, o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2], 1e-9, np.inf)
            out[r] = object_index(g, hit[1], hit[2])
        return out

    o, d = _rays(500, seed=9)
    obj = first_objects(g, o, d)
    _, kind, prim, _, _ = intersect_batch(g, o, d, 1e-9, np.inf)
    assert np.array_equal(obj, np.where(kind == 0, g.tri_obj[prim], -1))


def test_empty_geometry():
    g = build_geometry([], [])
    assert g.tri_v0.shape == (0, 3) and g.sph_c.shape == (0, 3) and g.node_lo.shape == (1, 3)
    assert intersect(g, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, np.inf) == (math.inf, -1, -1, 0.0, 0.0)
    assert not occluded(g, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, np.inf)
    assert object_index(g, -1, -1) == -1
    assert hit_normals(g, -1, -1, 0.0, 0.0, 0.0, 0.0, 0.0) == (0.0,) * 6


def test_axis_aligned_rays_and_flat_boxes():
    """Rays along an axis (1/d infinite) and triangles in a coordinate plane (flat boxes)."""
    verts, vn = rect_triangles((0.0, 0.0, 0.0), (1.0, 1.0))
    g = build_geometry([(verts, vn, 0)], [])
    t, kind, _, _, _ = intersect(g, 0.1, 0.2, 1.0, 0.0, 0.0, -1.0, 0.0, np.inf)
    assert kind == 0 and t == pytest.approx(1.0, abs=1e-15)
    assert intersect(g, 0.1, 0.2, 1.0, 0.0, 0.0, 1.0, 0.0, np.inf)[1] == -1
    # in the plane: parallel, no hit
    assert intersect(g, -2.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0, np.inf)[1] == -1
    # on the shared diagonal edge: hit (one of the two triangles)
    assert intersect(g, 0.25, 0.25, 1.0, 0.0, 0.0, -1.0, 0.0, np.inf)[1] == 0
    # the corners count (edge tolerance) and the outside does not
    assert intersect(g, 0.5, 0.5, 1.0, 0.0, 0.0, -1.0, 0.0, np.inf)[1] == 0
    assert intersect(g, 0.5 + 1e-9, 0.0, 1.0, 0.0, 0.0, -1.0, 0.0, np.inf)[1] == -1


def test_build_geometry_validates():
    verts, _ = box_triangles((0, 0, 0), (1, 1, 1))
    bad = verts.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ScatterkitValueError, match="non-finite"):
        build_geometry([(bad, None, 0)], [])
    with pytest.raises(ScatterkitValueError, match="radius"):
        build_geometry([], [((0, 0, 0), 0.0, 1)])
    with pytest.raises(ScatterkitValueError, match="shape"):
        build_geometry([(verts[:, :2], None, 0)], [])


# --------------------------------------------------------------------------------------------
# Spheres
# --------------------------------------------------------------------------------------------


def test_sphere_hits_outside_and_inside():
    c = np.array([0.3, -0.2, 0.5])
    r = 0.25
    g = build_geometry([], [(c, r, 4), ((5.0, 5.0, 5.0), 0.1, 5)])
    o = c + np.array([0.0, 0.0, 2.0])
    t, kind, prim, b1, b2 = intersect(g, *o, 0.0, 0.0, -1.0, 0.0, np.inf)
    assert (kind, prim, b1, b2) == (1, 0, 0.0, 0.0)
    assert t == pytest.approx(2.0 - r, rel=1e-14)
    p = o + t * np.array([0.0, 0.0, -1.0])
    ns = hit_normals(g, kind, prim, b1, b2, *p)
    np.testing.assert_allclose(ns, [0, 0, 1, 0, 0, 1], atol=1e-12)
    assert object_index(g, kind, prim) == 4
    # from inside: the far side, normal still outward (not flipped toward the ray)
    t, kind, prim, _, _ = intersect(g, *c, 1.0, 0.0, 0.0, 0.0, np.inf)
    assert (kind, prim) == (1, 0) and t == pytest.approx(r, rel=1e-14)
    np.testing.assert_allclose(
        hit_normals(g, 1, 0, 0.0, 0.0, *(c + np.array([r, 0.0, 0.0])))[:3], [1, 0, 0]
    )
    # tmin past the near root gives the far root; a sphere behind the ray is missed
    t, kind, _, _, _ = intersect(g, *o, 0.0, 0.0, -1.0, 2.0 - r + 1e-6, np.inf)
    assert kind == 1 and t == pytest.approx(2.0 + r, rel=1e-14)
    assert intersect(g, *o, 0.0, 0.0, 1.0, 0.0, np.inf)[1] == -1
    # grazing past: miss; non-unit direction: t in units of |d|
    assert (
        intersect(g, *(c + np.array([r * 1.0001, 0.0, 2.0])), 0.0, 0.0, -1.0, 0.0, np.inf)[1] == -1
    )
    t, kind, _, _, _ = intersect(g, *o, 0.0, 0.0, -4.0, 0.0, np.inf)
    assert kind == 1 and t == pytest.approx((2.0 - r) / 4.0, rel=1e-14)
    assert occluded(g, *o, 0.0, 0.0, -1.0, 0.0, 2.0) and not occluded(
        g, *o, 0.0, 0.0, -1.0, 0.0, 1.7
    )


def test_sphere_numerically_stable():
    """A small far sphere (source-like): both roots to full precision."""
    r = 5e-5
    dist = 1e3
    g = build_geometry([], [((dist, 0.0, 0.0), r, 0)])
    t, kind, _, _, _ = intersect(g, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, np.inf)
    assert kind == 1 and abs(t - (dist - r)) < 1e-12 * dist
    t, kind, _, _, _ = intersect(g, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, dist, np.inf)
    assert kind == 1 and abs(t - (dist + r)) < 1e-12 * dist
    # off-axis chord: h = r/2 from the centre line
    d = np.array([dist, 0.5 * r, 0.0])
    d /= np.linalg.norm(d)
    t, kind, _, _, _ = intersect(g, 0.0, 0.0, 0.0, *d, 0.0, np.inf)
    b = dist * d[0]  # along the ray to the closest approach
    h = dist * d[1]  # distance of the centre from the ray, |c x d|
    exact = b - math.sqrt(r * r - h * h)
    assert kind == 1 and t == pytest.approx(exact, rel=1e-11)
    # from just above the surface, going out: no spurious hit near t = 0
    eps = 1e-9
    assert intersect(g, dist + r + eps, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, np.inf)[1] == -1


def test_spheres_and_triangles_nearest_wins():
    verts, vn = rect_triangles((0.0, 0.0, 0.0), (2.0, 2.0))
    g = build_geometry([(verts, vn, 0)], [((0.0, 0.0, 0.5), 0.2, 1)])
    t, kind, _, _, _ = intersect(g, 0.0, 0.0, 2.0, 0.0, 0.0, -1.0, 0.0, np.inf)
    assert kind == 1 and t == pytest.approx(1.3)
    t, kind, _, _, _ = intersect(g, 0.0, 0.0, -2.0, 0.0, 0.0, 1.0, 0.0, np.inf)
    assert kind == 0 and t == pytest.approx(2.0)
    assert object_index(g, 0, 1) == 0 and object_index(g, 1, 0) == 1


# --------------------------------------------------------------------------------------------
# Shapes
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 0.7])
def test_box_closed_and_outward(angle):
    center = np.array([0.1, -0.3, 0.2])
    size = np.array([0.4, 0.2, 0.1])
    verts, vn = box_triangles(center, size, rotate_z_rad=angle)
    assert verts.shape == (12, 3, 3) and vn.shape == (12, 3, 3)
    assert is_closed(verts)
    ng = np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0])
    area = 0.5 * np.linalg.norm(ng, axis=1)
    assert area.sum() == pytest.approx(2 * (0.4 * 0.2 + 0.2 * 0.1 + 0.1 * 0.4))
    ng /= 2 * area[:, None]
    outward = np.einsum("ij,ij->i", ng, verts.mean(axis=1) - center)
    assert np.all(outward > 0)
    np.testing.assert_allclose(vn, np.repeat(ng[:, None], 3, axis=1), atol=1e-15)
    # rotation about z: the +x face normal turns by the angle
    expected = [math.cos(angle), math.sin(angle), 0.0]
    assert np.any(np.all(np.abs(ng - expected) < 1e-12, axis=1))
    # a hole or a flipped triangle: not closed
    assert not is_closed(verts[1:])
    flipped = verts.copy()
    flipped[3] = flipped[3, ::-1]
    assert not is_closed(flipped)
    # a ray from inside leaves through the face with an outward normal
    g = build_geometry([(verts, vn, 0)], [])
    t, kind, prim, b1, b2 = intersect(g, *center, 0.0, 0.0, 1.0, 0.0, np.inf)
    assert kind == 0 and t == pytest.approx(0.05)
    assert hit_normals(g, kind, prim, b1, b2, 0.0, 0.0, 0.0)[5] == pytest.approx(1.0)


def test_rect_orientation():
    n = np.array([0.0, 1.0, 1.0]) / math.sqrt(2)
    verts, vn = rect_triangles((1.0, 2.0, 3.0), (0.6, 0.2), normal=n * 5, tangent=(1.0, 0.3, 0.3))
    assert verts.shape == (2, 3, 3)
    ng = np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    np.testing.assert_allclose(ng, [n, n], atol=1e-15)
    np.testing.assert_allclose(vn, np.broadcast_to(n, (2, 3, 3)), atol=1e-15)
    corners = np.unique(np.round(verts.reshape(-1, 3), 12), axis=0)
    assert len(corners) == 4
    np.testing.assert_allclose(corners.mean(axis=0), [1.0, 2.0, 3.0], atol=1e-14)
    # side a along the tangent (projected on the plane, here x), b along n x t
    t = np.array([1.0, 0.0, 0.0])
    b = np.cross(n, t)
    rel = corners - [1.0, 2.0, 3.0]
    np.testing.assert_allclose(np.sort(np.abs(rel @ t)), [0.3] * 4, atol=1e-14)
    np.testing.assert_allclose(np.sort(np.abs(rel @ b)), [0.1] * 4, atol=1e-14)
    np.testing.assert_allclose(verts[0, 1] - verts[0, 0], 0.6 * t, atol=1e-14)
    assert not is_closed(verts)
    with pytest.raises(ScatterkitValueError, match="parallel"):
        rect_triangles((0, 0, 0), (1, 1), normal=(0, 0, 1), tangent=(0, 0, 2))
    with pytest.raises(ScatterkitValueError, match="size"):
        rect_triangles((0, 0, 0), (1, 0))
    with pytest.raises(ScatterkitValueError, match="size"):
        box_triangles((0, 0, 0), (1, 1, -1))


def test_smooth_normals_blend():
    verts = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    vn = np.array([[[0.0, 0, 1], [1, 0, 0], [0, 1, 0]]])
    g = build_geometry([(verts, vn * 3.0, 9)], [])
    _, kind, prim, b1, b2 = intersect(g, 0.25, 0.25, 1.0, 0.0, 0.0, -1.0, 0.0, np.inf)
    assert kind == 0 and (b1, b2) == pytest.approx((0.25, 0.25))
    ns = np.array(hit_normals(g, kind, prim, b1, b2, 0.25, 0.25, 0.0))
    expected = np.array([0.25, 0.25, 0.5]) / np.linalg.norm([0.25, 0.25, 0.5])
    np.testing.assert_allclose(ns[:3], expected, atol=1e-12)
    np.testing.assert_allclose(ns[3:], [0, 0, 1], atol=1e-15)
    assert object_index(g, kind, prim) == 9


# --------------------------------------------------------------------------------------------
# Mesh files
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".obj", ".stl"])
def test_mesh_round_trip(tmp_path, suffix):
    mesh = trimesh.creation.box(extents=(2.0, 1.0, 0.5))
    path = tmp_path / f"box{suffix}"
    mesh.export(path)
    verts, vn = load_mesh(path)
    assert verts.shape == (12, 3, 3) and vn.shape == (12, 3, 3)
    assert is_closed(verts)
    np.testing.assert_allclose(verts.reshape(-1, 3).min(axis=0), [-1.0, -0.5, -0.25], atol=1e-6)
    np.testing.assert_allclose(verts.reshape(-1, 3).max(axis=0), [1.0, 0.5, 0.25], atol=1e-6)
    ng = np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0])
    assert np.all(np.einsum("ij,ij->i", ng, verts.mean(axis=1)) > 0)  # outward
    assert point_inside(verts, (0.9, 0.4, 0.2)) and not point_inside(verts, (1.1, 0.0, 0.0))

    # placed: scale, then rotation about z, then translation
    verts2, _ = load_mesh(path, scale=0.01, rotate_z_rad=math.pi / 2, translate=(0.0, 0.0, 1.0))
    lo = verts2.reshape(-1, 3).min(axis=0)
    hi = verts2.reshape(-1, 3).max(axis=0)
    np.testing.assert_allclose(lo, [-0.005, -0.01, 1.0 - 0.0025], atol=1e-8)
    np.testing.assert_allclose(hi, [0.005, 0.01, 1.0 + 0.0025], atol=1e-8)


def test_mesh_smooth_normals(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.5)
    path = tmp_path / "ball.obj"
    mesh.export(path)
    verts, vn = load_mesh(path, smooth=True)
    assert len(verts) == len(mesh.faces) and is_closed(verts)
    np.testing.assert_allclose(np.linalg.norm(vn, axis=2), 1.0, atol=1e-12)
    radial = verts / np.linalg.norm(verts, axis=2, keepdims=True)
    assert np.all(np.einsum("ijk,ijk->ij", vn, radial) > 0.999)
    _, flat = load_mesh(path)
    ng = np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    np.testing.assert_allclose(flat, np.repeat(ng[:, None], 3, axis=1), atol=1e-12)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.6, 0.6, size=(40, 3))
    rad = np.linalg.norm(pts, axis=1)
    keep = np.abs(rad - 0.48) > 0.03  # away from the faceted surface
    for p, r in zip(pts[keep], rad[keep], strict=True):
        assert point_inside(verts, p) == (r < 0.48)


def test_mesh_inconsistent_winding_is_fixed(tmp_path):
    mesh = trimesh.creation.box()
    faces = mesh.faces.copy()
    faces[[0, 5]] = faces[[0, 5], ::-1]
    path = tmp_path / "bad_winding.ply"
    trimesh.Trimesh(mesh.vertices, faces, process=False).export(path)
    verts, _ = load_mesh(path)
    assert is_closed(verts)
    ng = np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0])
    assert np.all(np.einsum("ij,ij->i", ng, verts.mean(axis=1)) > 0)


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("garbage.stl", bytes(range(256)) * 3, "no triangles|cannot read"),
        ("garbage.ply", b"\x00\xffgarbage\x13" * 40, "cannot read"),
        ("garbage.glb", b"\x00\x01\x02\x03" * 50, "cannot read"),
        ("words.obj", b"hello world\nthis is not a mesh\n", "no triangles"),
        ("empty.obj", b"", "empty"),
        ("nan.obj", b"v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n", "not finite"),
        ("inf.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 inf 0\n3 0 1 2\n", "not finite"),
        ("flat.obj", b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "zero area"),
        ("mesh.xyz", b"1 2 3\n", "unsupported mesh format"),
    ],
)
def test_bad_mesh_files(tmp_path, name, content, match):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(MeshError, match=match) as info:
        load_mesh(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg
    assert isinstance(info.value, ScatterkitValueError) and isinstance(info.value, ValueError)


def test_missing_and_oversized_mesh(tmp_path):
    with pytest.raises(MeshError, match="not found") as info:
        load_mesh(tmp_path / "nothing.stl")
    assert "nothing.stl" in str(info.value)
    path = tmp_path / "box.stl"
    trimesh.creation.box().export(path)
    with pytest.raises(MeshError, match="more than max_triangles=4"):
        load_mesh(path, max_triangles=4)
    (tmp_path / "folder.obj").mkdir()
    with pytest.raises(MeshError, match="not a regular file"):
        load_mesh(tmp_path / "folder.obj")
    with pytest.raises(ScatterkitValueError, match="scale"):
        load_mesh(path, scale=-1.0)


def test_point_inside_box():
    verts, _ = box_triangles((0.5, 0.5, 0.5), (1.0, 2.0, 0.5), rotate_z_rad=0.3)
    assert point_inside(verts, (0.5, 0.5, 0.5))
    assert point_inside(verts, (0.5, 0.5, 0.7))
    assert not point_inside(verts, (0.5, 0.5, 0.8))
    assert not point_inside(verts, (5.0, 0.5, 0.5))
    # a point in line with edges and vertices along the axes still gets the right answer
    unit, _ = box_triangles((0.0, 0.0, 0.0), (2.0, 2.0, 2.0))
    assert point_inside(unit, (0.0, 0.0, 0.0))
    assert not point_inside(unit, (0.0, 0.0, 3.0))
    assert not point_inside(np.zeros((0, 3, 3)), (0.0, 0.0, 0.0))
