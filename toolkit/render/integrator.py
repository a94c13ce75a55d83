"""Light tracing that carries the coherence state of each path (the numba kernels).

Paths start on the natural sources, because the coherence of light is only known from the
source side (Steinberg & Yan 2021, Sec. 8.4). Each path carries, per wavelength bin, the
flux it stands for and its **coherence state**: the centre and radius of the (primary or
secondary) source it last came from. A diffractive surface needs only the angular radius
:math:`\\rho/s` of that source and the direction to its centre (physics.md 9.5), which the
state gives at every vertex:

* smooth conductors and dielectrics keep the state; the source centre is carried as a virtual
  image (it is reflected or refracted with the path, at the distance already travelled), so
  that :math:`s` is the unfolded distance;
* a diffuse surface, or a scattering event in a medium, is a new source: the state is reset to
  the object's centre and its characteristic radius (bounding sphere unless the scene says);
* a diffractive surface scatters according to the state that reaches it and passes the state
  on (the scattered beam keeps the source's size and the distance travelled).

Every non-specular surface vertex is connected to the pinhole camera (light tracing with
camera connections, :func:`trace_light`). The camera-side kernel :func:`camera_pass` takes
the paths whose coherence state needs no tracing from the source: the direct lighting of the
first diffuse or diffractive surface a camera ray reaches through smooth surfaces (sampling
the source's cone; a wave-mode table is looked up at the source centre and rho/s), and the
emitters seen directly or through smooth surfaces; :func:`glint_pass` draws the mirror images
of the sources in flat smooth objects inside their cone. Light tracing skips exactly the
connections these cover (the first vertex of a path reached straight from a source), so the
estimators count disjoint sets of paths.

Array conventions: lengths in metres, flux per wavelength bin in relative units (see
:mod:`scatterkit.render.film`), films are ``(slot, row, column, wavelength)`` float32.
"""

# numba has no Generator objects in nopython mode: its per-thread legacy np.random, seeded
# per slot, is what makes the paths reproducible.
# ruff: noqa: NPY002
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .diffractive import dif_eval, dif_sample, dif_specular
from .geometry import hit_normals, intersect, object_index, occluded

__all__ = [
    "CONDUCTOR",
    "DIELECTRIC",
    "DIFFRACTIVE",
    "DIFFUSE",
    "EMITTER",
    "PERFECT_MIRROR",
    "SceneArrays",
    "camera_pass",
    "glint_pass",
    "trace_light",
]

DIFFUSE, CONDUCTOR, DIELECTRIC, DIFFRACTIVE, EMITTER, PERFECT_MIRROR = 0, 1, 2, 3, 4, 5

#: Scattering events in media per path (a safety bound; Russian roulette ends paths long before
#: it for any optical depth a validation scene uses). Surface vertices are bounded by max_depth.
MAX_MEDIUM_EVENTS = 10_000


class SceneArrays(NamedTuple):
    """Everything but the geometry and the diffractive tables, as numba-ready arrays.

    ``n_obj`` objects (scene objects first, then one sphere per source), ``n_mat`` materials,
    ``n_med`` media, ``n_src`` sources, ``nl`` wavelength bins.
    """

    obj_mat: np.ndarray       # (n_obj,) int32 material index
    obj_center: np.ndarray    # (n_obj, 3) float64, m: centre of the secondary source
    obj_radius: np.ndarray    # (n_obj,) float64, m: radius of the secondary source
    obj_tangent: np.ndarray   # (n_obj, 3) float64: map x axis for diffractive materials
    mat_type: np.ndarray      # (n_mat,) int32, one of DIFFUSE ... PERFECT_MIRROR
    mat_albedo: np.ndarray    # (n_mat, nl) float64, diffuse reflectance
    mat_eta: np.ndarray       # (n_mat, nl) float64, conductor n
    mat_kappa: np.ndarray     # (n_mat, nl) float64, conductor kappa
    mat_ior: np.ndarray       # (n_mat,) float64, dielectric index (inside / outside)
    mat_medium: np.ndarray    # (n_mat,) int32, medium inside a dielectric or -1
    mat_dif: np.ndarray       # (n_mat,) int32, index in the diffractive stack or -1
    mat_geometric: np.ndarray  # (n_mat,) int32, 1: classical (ray) incidence for the lookup
    mat_source: np.ndarray    # (n_mat,) int32, source index of an emitter material or -1
    med_sigma_s: np.ndarray   # (n_med, nl) float64, 1/m
    med_sigma_t: np.ndarray   # (n_med, nl) float64, 1/m
    src_pos: np.ndarray       # (n_src, 3) float64, m
    src_radius: np.ndarray    # (n_src,) float64, m
    src_flux: np.ndarray      # (n_src, nl) float64: 4 pi^2 R^2 L per bin (relative units)
    src_radiance: np.ndarray  # (n_src, nl) float64: L per bin (relative units)
    src_cdf: np.ndarray       # (n_src,) float64, cumulative choice probability
    src_medium: np.ndarray    # (n_src,) int32, medium the source sits in, or -1
    src_obj: np.ndarray       # (n_src,) int32, the object index of the source's sphere
    obj_plane: np.ndarray     # (n_obj, 4) float64: unit normal and offset n.x of a rect
    obj_glint: np.ndarray     # (n_obj,) int32, 1: mirror images in it come from glint_pass
    src_medium_obj: np.ndarray  # (n_src,) int32, the object holding that medium, or -1
    cam: np.ndarray           # (14,) float64: position, forward, right, up, tan(w/2), tan(h/2)
    direct_camera: int        # 1: direct lighting of the first surface from the camera side
    eps: float                # ray offset, m


# ---------------------------------------------------------------------------------------------
# small vector helpers (scalars only, so numba keeps them in registers)
@njit(cache=True, error_model="numpy", inline="always")
def _dot(ax, ay, az, bx, by, bz):
    return ax * bx + ay * by + az * bz


@njit(cache=True, error_model="numpy", inline="always")
def _norm(x, y, z):
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        return 0.0, 0.0, 1.0
    return x / n, y / n, z / n


@njit(cache=True, error_model="numpy")
def _frame(nx, ny, nz, tx, ty, tz):
    """Orthonormal (t, b, n) with t the projection of the tangent hint on the plane."""
    d = _dot(tx, ty, tz, nx, ny, nz)
    ux, uy, uz = tx - d * nx, ty - d * ny, tz - d * nz
    if ux * ux + uy * uy + uz * uz < 1e-12:
        if abs(nx) < 0.9:
            ux, uy, uz = 0.0, nz, -ny  # n x (1, 0, 0)
        else:
            ux, uy, uz = -nz, 0.0, nx
    ux, uy, uz = _norm(ux, uy, uz)
    bx = ny * uz - nz * uy
    by = nz * ux - nx * uz
    bz = nx * uy - ny * ux
    return ux, uy, uz, bx, by, bz


@njit(cache=True, error_model="numpy")
def _cosine_dir(nx, ny, nz, r1, r2):
    """Cosine-weighted direction about the unit normal n (pdf cos/pi)."""
    ux, uy, uz, bx, by, bz = _frame(nx, ny, nz, 1.0, 0.0, 0.0)
    r = math.sqrt(r1)
    phi = 2.0 * math.pi * r2
    lx = r * math.cos(phi)
    ly = r * math.sin(phi)
    lz = math.sqrt(max(0.0, 1.0 - r1))
    return (lx * ux + ly * bx + lz * nx, lx * uy + ly * by + lz * ny,
            lx * uz + ly * bz + lz * nz)


@njit(cache=True, error_model="numpy")
def _uniform_sphere(r1, r2):
    z = 1.0 - 2.0 * r1
    r = math.sqrt(max(0.0, 1.0 - z * z))
    phi = 2.0 * math.pi * r2
    return r * math.cos(phi), r * math.sin(phi), z


@njit(cache=True, error_model="numpy")
def _rayleigh_dir(dx, dy, dz, r1, r2):
    """Sample the Rayleigh phase function 3/(16 pi) (1 + cos^2) about the direction d."""
    a = 4.0 * r1 - 2.0
    s = math.sqrt(a * a + 1.0)
    p = a + s
    q = a - s
    mu = math.copysign(abs(p) ** (1.0 / 3.0), p) + math.copysign(abs(q) ** (1.0 / 3.0), q)
    mu = min(1.0, max(-1.0, mu))
    ux, uy, uz, bx, by, bz = _frame(dx, dy, dz, 1.0, 0.0, 0.0)
    st = math.sqrt(max(0.0, 1.0 - mu * mu))
    phi = 2.0 * math.pi * r2
    lx, ly = st * math.cos(phi), st * math.sin(phi)
    return (lx * ux + ly * bx + mu * dx, lx * uy + ly * by + mu * dy,
            lx * uz + ly * bz + mu * dz)


@njit(cache=True, error_model="numpy")
def _reflect(dx, dy, dz, nx, ny, nz):
    c = 2.0 * _dot(dx, dy, dz, nx, ny, nz)
    return dx - c * nx, dy - c * ny, dz - c * nz


@njit(cache=True, error_model="numpy")
def _refract(dx, dy, dz, nx, ny, nz, eta):
    """Refract d through a surface with normal n facing the incoming side (dot(d, n) < 0).

    ``eta`` is n_incident / n_transmitted. Returns ok=False on total internal reflection.
    """
    cos_i = -_dot(dx, dy, dz, nx, ny, nz)
    sin2_t = eta * eta * max(0.0, 1.0 - cos_i * cos_i)
    if sin2_t >= 1.0:
        return False, 0.0, 0.0, 0.0
    cos_t = math.sqrt(1.0 - sin2_t)
    k = eta * cos_i - cos_t
    return True, eta * dx + k * nx, eta * dy + k * ny, eta * dz + k * nz


@njit(cache=True, error_model="numpy")
def _fresnel_dielectric(cos_i, eta):
    """Unpolarised reflectance; eta = n_incident / n_transmitted, cos_i > 0."""
    sin2_t = eta * eta * max(0.0, 1.0 - cos_i * cos_i)
    if sin2_t >= 1.0:
        return 1.0
    cos_t = math.sqrt(1.0 - sin2_t)
    rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    return 0.5 * (rs * rs + rp * rp)


@njit(cache=True, error_model="numpy")
def _fresnel_conductor(cos_i, eta, kappa):
    """Unpolarised reflectance of a conductor of index eta + i kappa seen from vacuum."""
    n = complex(eta, kappa)
    sin2 = 1.0 - cos_i * cos_i
    cos_t = np.sqrt(1.0 - sin2 / (n * n))
    rs = (cos_i - n * cos_t) / (cos_i + n * cos_t)
    rp = (n * cos_i - cos_t) / (n * cos_i + cos_t)
    return 0.5 * (abs(rs) ** 2 + abs(rp) ** 2)


@njit(cache=True, error_model="numpy")
def _move_centre(cvx, cvy, cvz, px, py, pz, ox, oy, oz):
    """Virtual source centre after a vertex at p that sends the centre ray along o.

    The distance already travelled, |p - cv|, is kept.
    """
    s = math.sqrt((px - cvx) ** 2 + (py - cvy) ** 2 + (pz - cvz) ** 2)
    return px - s * ox, py - s * oy, pz - s * oz


@njit(cache=True, error_model="numpy")
def _oriented_normals(g, kind, prim, b1, b2, px, py, pz, dx, dy, dz):
    """(front, shading normal, geometric normal) at a hit, both normals facing the ray's origin.

    ``front`` is whether the ray arrived on the side the stored geometric normal points to.
    """
    nsx, nsy, nsz, ngx, ngy, ngz = hit_normals(g, kind, prim, b1, b2, px, py, pz)
    front = _dot(dx, dy, dz, ngx, ngy, ngz) < 0.0
    if not front:
        ngx, ngy, ngz = -ngx, -ngy, -ngz
    if _dot(dx, dy, dz, nsx, nsy, nsz) > 0.0:
        nsx, nsy, nsz = -nsx, -nsy, -nsz
    return front, nsx, nsy, nsz, ngx, ngy, ngz


@njit(cache=True, error_model="numpy")
def _cone_dir(ax, ay, az, cos_a, r1, r2):
    """Direction uniform in solid angle inside the cone of half-angle acos(cos_a) about a."""
    ux, uy, uz, bx, by, bz = _frame(ax, ay, az, 1.0, 0.0, 0.0)
    ct = 1.0 - r1 * (1.0 - cos_a)
    st = math.sqrt(max(0.0, 1.0 - ct * ct))
    phi = 2.0 * math.pi * r2
    lx, ly = st * math.cos(phi), st * math.sin(phi)
    return (lx * ux + ly * bx + ct * ax, lx * uy + ly * by + ct * ay,
            lx * uz + ly * bz + ct * az)


@njit(cache=True, error_model="numpy")
def _camera_project(cam, width, height, px, py, pz):
    """Pixel (column, row) seen along the camera ray toward p, and the pixel weight.

    Returns (-1, -1, 0, dist) when p is behind the camera or outside the image. The weight is
    1 / (A_pixel cos^3 theta_cam) with A_pixel the pixel's area on the image plane at unit
    distance, so that flux x weight / dist^2 is the radiance averaged over the pixel.
    """
    vx, vy, vz = px - cam[0], py - cam[1], pz - cam[2]
    dist = math.sqrt(vx * vx + vy * vy + vz * vz)
    vx, vy, vz = vx / dist, vy / dist, vz / dist
    cos_c = _dot(vx, vy, vz, cam[3], cam[4], cam[5])
    if cos_c <= 1e-9:
        return -1, -1, 0.0, dist
    xi = _dot(vx, vy, vz, cam[6], cam[7], cam[8]) / cos_c
    yi = _dot(vx, vy, vz, cam[9], cam[10], cam[11]) / cos_c
    fx = (xi / cam[12] + 1.0) * 0.5 * width
    fy = (1.0 - yi / cam[13]) * 0.5 * height
    if fx < 0.0 or fy < 0.0 or fx >= width or fy >= height:
        return -1, -1, 0.0, dist
    a_pix = 4.0 * cam[12] * cam[13] / (width * height)
    return int(fx), int(fy), 1.0 / (a_pix * cos_c * cos_c * cos_c), dist


# ---------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _connect(g, e, film, px, py, pz, ngx, ngy, ngz, beta, f, cos_o, wx, wy, wz, dist, ix, iy,
             w):
    """Add beta f cos_o w / dist^2 to pixel (iy, ix) if the segment to the camera is free.

    ``e`` is the ray offset (m) along the oriented geometric normal ``ng``.
    """
    if occluded(g, px + e * ngx, py + e * ngy, pz + e * ngz, wx, wy, wz, 0.0, dist - 2.0 * e):
        return
    k = cos_o * w / (dist * dist)
    for j in range(beta.shape[0]):
        film[iy, ix, j] += beta[j] * f[j] * k


@njit(cache=True, error_model="numpy")
def _survive(beta, beta0, events):
    """Russian roulette after the second event, on the throughput relative to the emission.

    Returns False when the path ends; otherwise rescales ``beta`` in place (unbiased).
    """
    if events < 2:
        return True
    bmax = 0.0
    for j in range(beta.shape[0]):
        bmax = max(bmax, beta[j])
    q = min(1.0, bmax / beta0)
    if q <= 0.0:
        return False
    if q < 1.0:
        if np.random.random() >= q:
            return False
        for j in range(beta.shape[0]):
            beta[j] /= q
    return True


@njit(cache=True, error_model="numpy")
def _light_path(g, dstack, a, film, width, height, max_depth, beta, f, tmp):
    nl = beta.shape[0]
    # -- choose a source by flux, a point on its sphere and a cosine-weighted direction
    r = np.random.random()
    k = 0
    while k < a.src_cdf.shape[0] - 1 and r > a.src_cdf[k]:
        k += 1
    pk = a.src_cdf[k] - (a.src_cdf[k - 1] if k > 0 else 0.0)
    for j in range(nl):
        beta[j] = a.src_flux[k, j] / pk
    beta0 = 0.0
    for j in range(nl):
        beta0 = max(beta0, beta[j])
    nx, ny, nz = _uniform_sphere(np.random.random(), np.random.random())
    cx, cy, cz = a.src_pos[k, 0], a.src_pos[k, 1], a.src_pos[k, 2]
    rad = a.src_radius[k]
    ox = cx + (rad + a.eps) * nx
    oy = cy + (rad + a.eps) * ny
    oz = cz + (rad + a.eps) * nz
    dx, dy, dz = _cosine_dir(nx, ny, nz, np.random.random(), np.random.random())
    # coherence state: virtual centre and radius of the source
    cvx, cvy, cvz, rho = cx, cy, cz, rad
    med = a.src_medium[k]
    med_obj = a.src_medium_obj[k]
    depth = 0          # surface vertices so far (max_depth bounds them)
    n_medium = 0       # scattering events in media (bounded separately, by MAX_MEDIUM_EVENTS)
    while depth < max_depth:
        t, kind, prim, b1, b2 = intersect(g, ox, oy, oz, dx, dy, dz, 0.0, np.inf)
        if med >= 0:
            sbar = 0.0
            for j in range(nl):
                sbar += a.med_sigma_t[med, j]
            sbar /= nl
            ts = -math.log(1.0 - np.random.random()) / sbar if sbar > 0.0 else np.inf
            if ts < t:
                # scattering event: the medium becomes the source (the state is reset)
                for j in range(nl):
                    beta[j] *= (a.med_sigma_s[med, j] / sbar
                                * math.exp(-(a.med_sigma_t[med, j] - sbar) * ts))
                ox, oy, oz = ox + ts * dx, oy + ts * dy, oz + ts * dz
                cvx, cvy, cvz = (a.obj_center[med_obj, 0], a.obj_center[med_obj, 1],
                                 a.obj_center[med_obj, 2])
                rho = a.obj_radius[med_obj]
                dx, dy, dz = _rayleigh_dir(dx, dy, dz, np.random.random(), np.random.random())
                n_medium += 1
                if n_medium > MAX_MEDIUM_EVENTS or not _survive(beta, beta0, n_medium):
                    return
                continue
            if kind >= 0:
                for j in range(nl):
                    beta[j] *= math.exp(-(a.med_sigma_t[med, j] - sbar) * t)
        if kind < 0:
            return
        px, py, pz = ox + t * dx, oy + t * dy, oz + t * dz
        obj = object_index(g, kind, prim)
        mat = a.obj_mat[obj]
        mt = a.mat_type[mat]
        if mt == EMITTER:
            return
        front, nsx, nsy, nsz, ngx, ngy, ngz = _oriented_normals(
            g, kind, prim, b1, b2, px, py, pz, dx, dy, dz)
        cix, ciy, ciz = _norm(px - cvx, py - cvy, pz - cvz)  # centre ray direction at p
        # a surface lit straight from a source is seen by the camera pass (direct lighting,
        # camera side); light tracing connects only the vertices after that
        direct = depth == 0 and n_medium == 0 and a.direct_camera == 1
        if mt == DIFFUSE:
            ix, iy, w, dist = _camera_project(a.cam, width, height, px, py, pz)
            if ix >= 0 and not direct:
                wx, wy, wz = (a.cam[0] - px) / dist, (a.cam[1] - py) / dist, (a.cam[2] - pz) / dist
                cos_o = _dot(wx, wy, wz, ngx, ngy, ngz)
                if cos_o > 0.0:
                    for j in range(nl):
                        f[j] = a.mat_albedo[mat, j] / math.pi
                    _connect(g, a.eps, film, px, py, pz, ngx, ngy, ngz, beta, f, cos_o,
                             wx, wy, wz, dist, ix, iy, w)
            for j in range(nl):
                beta[j] *= a.mat_albedo[mat, j]
            cvx, cvy, cvz = a.obj_center[obj, 0], a.obj_center[obj, 1], a.obj_center[obj, 2]
            rho = a.obj_radius[obj]
            dx, dy, dz = _cosine_dir(ngx, ngy, ngz, np.random.random(), np.random.random())
            ox, oy, oz = px + a.eps * ngx, py + a.eps * ngy, pz + a.eps * ngz
        elif mt == CONDUCTOR or mt == PERFECT_MIRROR:
            cos_i = -_dot(dx, dy, dz, nsx, nsy, nsz)
            if mt == CONDUCTOR:
                for j in range(nl):
                    beta[j] *= _fresnel_conductor(cos_i, a.mat_eta[mat, j], a.mat_kappa[mat, j])
            rcx, rcy, rcz = _reflect(cix, ciy, ciz, nsx, nsy, nsz)
            cvx, cvy, cvz = _move_centre(cvx, cvy, cvz, px, py, pz, rcx, rcy, rcz)
            dx, dy, dz = _reflect(dx, dy, dz, nsx, nsy, nsz)
            ox, oy, oz = px + a.eps * ngx, py + a.eps * ngy, pz + a.eps * ngz
        elif mt == DIELECTRIC:
            n_in = a.mat_ior[mat]
            eta = 1.0 / n_in if front else n_in
            cos_i = -_dot(dx, dy, dz, nsx, nsy, nsz)
            fr = _fresnel_dielectric(cos_i, eta)
            if np.random.random() < fr:
                rcx, rcy, rcz = _reflect(cix, ciy, ciz, nsx, nsy, nsz)
                dx, dy, dz = _reflect(dx, dy, dz, nsx, nsy, nsz)
                ox, oy, oz = px + a.eps * ngx, py + a.eps * ngy, pz + a.eps * ngz
            else:
                ok, tx, ty, tz = _refract(dx, dy, dz, nsx, nsy, nsz, eta)
                if not ok:
                    return
                okc, rcx, rcy, rcz = _refract(cix, ciy, ciz, nsx, nsy, nsz, eta)
                if not okc:
                    rcx, rcy, rcz = tx, ty, tz
                dx, dy, dz = tx, ty, tz
                ox, oy, oz = px - a.eps * ngx, py - a.eps * ngy, pz - a.eps * ngz
                if front:
                    med = a.mat_medium[mat]
                    med_obj = obj if med >= 0 else -1
                else:
                    med = -1
                    med_obj = -1
            cvx, cvy, cvz = _move_centre(cvx, cvy, cvz, px, py, pz, rcx, rcy, rcz)
        elif mt == DIFFRACTIVE:
            dmat = a.mat_dif[mat]
            tx, ty, tz, bx, by, bz = _frame(nsx, nsy, nsz, a.obj_tangent[obj, 0],
                                            a.obj_tangent[obj, 1], a.obj_tangent[obj, 2])
            if a.mat_geometric[mat] == 1:
                wix, wiy, wiz = -dx, -dy, -dz
            else:
                wix, wiy, wiz = -cix, -ciy, -ciz
                if _dot(wix, wiy, wiz, nsx, nsy, nsz) <= 1e-6:
                    wix, wiy, wiz = -dx, -dy, -dz
            lix = _dot(wix, wiy, wiz, tx, ty, tz)
            liy = _dot(wix, wiy, wiz, bx, by, bz)
            liz = _dot(wix, wiy, wiz, nsx, nsy, nsz)
            s = math.sqrt((px - cvx) ** 2 + (py - cvy) ** 2 + (pz - cvz) ** 2)
            ratio = rho / max(s, rho * 1.0000001)
            ix, iy, w, dist = _camera_project(a.cam, width, height, px, py, pz)
            if ix >= 0 and not direct:
                wx, wy, wz = (a.cam[0] - px) / dist, (a.cam[1] - py) / dist, (a.cam[2] - pz) / dist
                cos_o = _dot(wx, wy, wz, nsx, nsy, nsz)
                if cos_o > 0.0 and _dot(wx, wy, wz, ngx, ngy, ngz) > 0.0:
                    lox = _dot(wx, wy, wz, tx, ty, tz)
                    loy = _dot(wx, wy, wz, bx, by, bz)
                    dif_eval(dstack, dmat, lix, liy, liz, lox, loy, cos_o, ratio, f)
                    _connect(g, a.eps, film, px, py, pz, ngx, ngy, ngz, beta, f, cos_o,
                             wx, wy, wz, dist, ix, iy, w)
            lox, loy, loz, is_delta = dif_sample(dstack, dmat, lix, liy, liz, ratio,
                                                 np.random.random(), np.random.random(),
                                                 np.random.random(), tmp)
            if loz <= 0.0:
                return
            for j in range(nl):
                beta[j] *= tmp[j]
            dx = lox * tx + loy * bx + loz * nsx
            dy = lox * ty + loy * by + loz * nsy
            dz = lox * tz + loy * bz + loz * nsz
            if _dot(dx, dy, dz, ngx, ngy, ngz) <= 0.0:
                return
            if is_delta:
                rcx, rcy, rcz = _reflect(cix, ciy, ciz, nsx, nsy, nsz)
                cvx, cvy, cvz = _move_centre(cvx, cvy, cvz, px, py, pz, rcx, rcy, rcz)
            else:
                cvx, cvy, cvz = _move_centre(cvx, cvy, cvz, px, py, pz, dx, dy, dz)
            ox, oy, oz = px + a.eps * ngx, py + a.eps * ngy, pz + a.eps * ngz
        else:
            return
        depth += 1
        if not _survive(beta, beta0, depth):
            return


@njit(cache=True, parallel=True, error_model="numpy")
def trace_light(g, dstack, a, films, width, height, max_depth, n_paths, seeds):
    """Trace ``n_paths`` light paths per slot into ``films`` (slot, row, col, wavelength).

    Slot ``i`` draws its paths from ``np.random.seed(seeds[i])``, so the result is the same
    whatever the number of threads. The films receive the unnormalised flux estimate: divide
    by the total number of paths of all slots.
    """
    n_slots = films.shape[0]
    nl = films.shape[3]
    for slot in prange(n_slots):
        np.random.seed(seeds[slot])
        beta = np.empty(nl)
        f = np.empty(nl)
        tmp = np.empty(nl)
        film = films[slot]
        for _ in range(n_paths):
            _light_path(g, dstack, a, film, width, height, max_depth, beta, f, tmp)


# ---------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _direct_light(g, dstack, a, mat, obj, px, py, pz, nsx, nsy, nsz, ngx, ngy, ngz,
                  wox, woy, woz, beta, out, f):
    """Light reaching a diffuse or diffractive point straight from the sources, toward wo.

    One direction per source, uniform in the cone the source subtends: it decides visibility
    (partial occlusion included) and, for classical materials, the incidence. A wave-mode
    diffractive material is looked up with the direction to the source centre and the angular
    radius rho/s, and receives the whole source's irradiance L Omega cos(theta_c) (the table
    already holds the lobe convolved with the source, Eq. 44). Adds beta x radiance to ``out``.
    """
    nl = beta.shape[0]
    mt = a.mat_type[mat]
    if mt == DIFFRACTIVE:
        tx, ty, tz, bx, by, bz = _frame(nsx, nsy, nsz, a.obj_tangent[obj, 0],
                                        a.obj_tangent[obj, 1], a.obj_tangent[obj, 2])
        lox = _dot(wox, woy, woz, tx, ty, tz)
        loy = _dot(wox, woy, woz, bx, by, bz)
        loz = _dot(wox, woy, woz, nsx, nsy, nsz)
        if loz <= 0.0:
            return
    for k in range(a.src_pos.shape[0]):
        if a.src_medium[k] >= 0:
            continue
        vx, vy, vz = a.src_pos[k, 0] - px, a.src_pos[k, 1] - py, a.src_pos[k, 2] - pz
        dist = math.sqrt(vx * vx + vy * vy + vz * vz)
        rad = a.src_radius[k]
        if dist <= rad:
            continue
        cx, cy, cz = vx / dist, vy / dist, vz / dist
        sin_a = rad / dist
        cos_a = math.sqrt(max(0.0, 1.0 - sin_a * sin_a))
        omega = 2.0 * math.pi * (1.0 - cos_a)
        dx, dy, dz = _cone_dir(cx, cy, cz, cos_a, np.random.random(), np.random.random())
        cos_g = _dot(dx, dy, dz, ngx, ngy, ngz)
        if cos_g <= 0.0:
            continue
        e = a.eps
        _t, kind, prim, _b1, _b2 = intersect(g, px + e * ngx, py + e * ngy, pz + e * ngz,
                                            dx, dy, dz, 0.0, np.inf)
        if kind < 0 or object_index(g, kind, prim) != a.src_obj[k]:
            continue
        if mt == DIFFUSE:
            k_w = cos_g * omega / math.pi
            for j in range(nl):
                out[j] += beta[j] * a.mat_albedo[mat, j] * k_w * a.src_radiance[k, j]
        else:
            wix, wiy, wiz = cx, cy, cz
            if a.mat_geometric[mat] == 1 or _dot(cx, cy, cz, nsx, nsy, nsz) <= 1e-6:
                wix, wiy, wiz = dx, dy, dz  # classical, or the centre below the horizon
            liz = _dot(wix, wiy, wiz, nsx, nsy, nsz)
            if liz <= 0.0:
                continue
            lix = _dot(wix, wiy, wiz, tx, ty, tz)
            liy = _dot(wix, wiy, wiz, bx, by, bz)
            dif_eval(dstack, a.mat_dif[mat], lix, liy, liz, lox, loy, loz, sin_a, f)
            k_w = liz * omega
            for j in range(nl):
                out[j] += beta[j] * f[j] * k_w * a.src_radiance[k, j]


@njit(cache=True, error_model="numpy")
def _camera_ray(g, dstack, a, ox, oy, oz, dx, dy, dz, max_depth, beta, out, tmp, f):
    """Radiance along a camera ray that follows smooth surfaces only.

    It adds the emitters it reaches and, at the first diffuse or diffractive surface, the
    light that surface receives straight from the sources (:func:`_direct_light`); light
    tracing skips exactly those paths.
    """
    nl = beta.shape[0]
    for j in range(nl):
        beta[j] = 1.0
        out[j] = 0.0
    med = -1
    dif_d = -1          # a diffractive vertex whose delta part the ray followed
    dif_cos = 0.0
    dif_len = 0.0       # path length since that vertex
    first_glint = False  # vertex 0 reflected the ray in a plane whose images glint_pass draws
    smooth_seen = False  # a smooth vertex lies between the camera and the current vertex
    after_diffuse = False  # the previous vertex was diffuse (its direct light was sampled)
    # v smooth vertices before an emitter make a path of v surface vertices, as many as a
    # light path may have (max_depth); a surface found after max_depth of them ends the ray
    for v in range(max_depth + 1):
        t, kind, prim, b1, b2 = intersect(g, ox, oy, oz, dx, dy, dz, 0.0, np.inf)
        if kind < 0:
            return
        if med >= 0:
            for j in range(nl):
                beta[j] *= math.exp(-a.med_sigma_t[med, j] * t)
        if dif_d >= 0:
            dif_len += t
        px, py, pz = ox + t * dx, oy + t * dy, oz + t * dz
        obj = object_index(g, kind, prim)
        mat = a.obj_mat[obj]
        mt = a.mat_type[mat]
        if mt == EMITTER:
            k = a.mat_source[mat]
            if v == 1 and first_glint and a.src_medium[k] < 0:
                return  # camera -> plane -> source: counted by glint_pass
            if after_diffuse:
                return  # counted by the direct-light sample at that diffuse vertex
            if dif_d >= 0:
                ratio = a.src_radius[k] / (dif_len + a.src_radius[k])
                if not dif_specular(dstack, dif_d, dif_cos, ratio, tmp):
                    return
                for j in range(nl):
                    beta[j] *= tmp[j]
            for j in range(nl):
                out[j] += beta[j] * a.src_radiance[k, j]
            return
        if v == max_depth:
            return
        front, nsx, nsy, nsz, ngx, ngy, ngz = _oriented_normals(
            g, kind, prim, b1, b2, px, py, pz, dx, dy, dz)
        cos_i = -_dot(dx, dy, dz, nsx, nsy, nsz)
        glint = v == 0 and a.obj_glint[obj] == 1
        if (mt == DIFFUSE or mt == DIFFRACTIVE) and dif_d < 0 and a.direct_camera == 1:
            _direct_light(g, dstack, a, mat, obj, px, py, pz, nsx, nsy, nsz, ngx, ngy, ngz,
                          -dx, -dy, -dz, beta, out, f)
        if mt == CONDUCTOR or mt == PERFECT_MIRROR:
            if mt == CONDUCTOR:
                for j in range(nl):
                    beta[j] *= _fresnel_conductor(cos_i, a.mat_eta[mat, j], a.mat_kappa[mat, j])
            dx, dy, dz = _reflect(dx, dy, dz, nsx, nsy, nsz)
            ox, oy, oz = px + a.eps * ngx, py + a.eps * ngy, pz + a.eps * ngz
            first_glint = glint
        elif mt == DIELECTRIC:
            n_in = a.mat_ior[mat]
            eta = 1.0 / n_in if front else n_in
            fr = _fresnel_dielectric(cos_i, eta)
            if np.random.random() < fr:
                dx, dy, dz = _reflect(dx, dy, dz, nsx, nsy, nsz)
                ox, oy, oz = px + a.eps * ngx, py + a.eps * ngy, pz + a.eps * ngz
                first_glint = glint
            else:
                ok, dx, dy, dz = _refract(dx, dy, dz, nsx, nsy, nsz, eta)
                if not ok:
                    return
                # radiance scales as n^2 across an interface: what the camera side carries
                # back from index n_t reaches index n_i multiplied by (n_i / n_t)^2
                for j in range(nl):
                    beta[j] *= eta * eta
                ox, oy, oz = px - a.eps * ngx, py - a.eps * ngy, pz - a.eps * ngz
                med = a.mat_medium[mat] if front else -1
        elif mt == DIFFRACTIVE and a.mat_geometric[mat] == 0 and dif_d < 0:
            dif_d = a.mat_dif[mat]
            dif_cos = cos_i
            dif_len = 0.0
            dx, dy, dz = _reflect(dx, dy, dz, nsx, nsy, nsz)
            ox, oy, oz = px + a.eps * ngx, py + a.eps * ngy, pz + a.eps * ngz
            first_glint = glint
        elif mt == DIFFUSE and smooth_seen and dif_d < 0 and a.direct_camera == 1:
            # a diffuse surface seen through smooth ones: light tracing cannot reach the camera
            # from it, so its indirect light is path traced from here (classical light: the
            # diffuse bounce resets the coherence, and the direct light at every later vertex
            # comes from the sources themselves)
            bmax = 0.0
            for j in range(nl):
                beta[j] *= a.mat_albedo[mat, j]
                bmax = max(bmax, beta[j])
            q = min(1.0, bmax)
            if q <= 0.0 or np.random.random() >= q:
                return
            for j in range(nl):
                beta[j] /= q
            dx, dy, dz = _cosine_dir(ngx, ngy, ngz, np.random.random(), np.random.random())
            ox, oy, oz = px + a.eps * ngx, py + a.eps * ngy, pz + a.eps * ngz
            after_diffuse = True
            continue
        else:
            return
        after_diffuse = False
        smooth_seen = True


@njit(cache=True, error_model="numpy")
def glint_pass(g, dstack, a, film, width, height, pair_obj, pair_src, pair_n, seed):
    """Mirror images of the sources in flat smooth surfaces, sampled where they are.

    A small source seen in a flat mirror (or as the coherent peak of a flat diffractive bar) is
    an image far smaller than a pixel, which jittered camera rays find only by chance. For each
    pair (flat object ``pair_obj[q]``, source ``pair_src[q]``) this draws ``pair_n[q]`` camera
    directions uniformly inside the cone that the source's mirror image subtends at the camera
    (solid angle Omega), follows each to the plane and on to the source, and adds
    beta L Omega / (n Omega_pixel) to the pixel the direction falls in: an unbiased estimate
    of the camera -> plane -> source paths, which :func:`camera_pass` then leaves out.
    """
    nl = film.shape[2]
    np.random.seed(seed)
    beta = np.empty(nl)
    tmp = np.empty(nl)
    cam = a.cam
    qx, qy, qz = cam[0], cam[1], cam[2]
    for q in range(pair_obj.shape[0]):
        o = pair_obj[q]
        k = pair_src[q]
        n_s = pair_n[q]
        mat = a.obj_mat[o]
        mt = a.mat_type[mat]
        pnx, pny, pnz = a.obj_plane[o, 0], a.obj_plane[o, 1], a.obj_plane[o, 2]
        pd = a.obj_plane[o, 3]
        cx, cy, cz = a.src_pos[k, 0], a.src_pos[k, 1], a.src_pos[k, 2]
        rad = a.src_radius[k]
        hs = _dot(pnx, pny, pnz, cx, cy, cz) - pd
        hc = _dot(pnx, pny, pnz, qx, qy, qz) - pd
        if hs * hc <= 0.0:
            continue
        vx, vy, vz = cx - 2.0 * hs * pnx, cy - 2.0 * hs * pny, cz - 2.0 * hs * pnz
        ax, ay, az = vx - qx, vy - qy, vz - qz
        dist = math.sqrt(ax * ax + ay * ay + az * az)
        if dist <= rad:
            continue
        ax, ay, az = ax / dist, ay / dist, az / dist
        sin_a = rad / dist
        cos_a = math.sqrt(max(0.0, 1.0 - sin_a * sin_a))
        omega = 2.0 * math.pi * (1.0 - cos_a)
        for _ in range(n_s):
            dx, dy, dz = _cone_dir(ax, ay, az, cos_a, np.random.random(), np.random.random())
            ix, iy, wpix, _d = _camera_project(cam, width, height, qx + dx, qy + dy, qz + dz)
            if ix < 0:
                continue
            t, kind, prim, b1, b2 = intersect(g, qx, qy, qz, dx, dy, dz, 0.0, np.inf)
            if kind < 0 or object_index(g, kind, prim) != o:
                continue
            px, py, pz = qx + t * dx, qy + t * dy, qz + t * dz
            front, nsx, nsy, nsz, ngx, ngy, ngz = _oriented_normals(
                g, kind, prim, b1, b2, px, py, pz, dx, dy, dz)
            cos_i = -_dot(dx, dy, dz, nsx, nsy, nsz)
            rx, ry, rz = _reflect(dx, dy, dz, nsx, nsy, nsz)
            _t2, kind2, prim2, _b1, _b2 = intersect(g, px + a.eps * ngx, py + a.eps * ngy,
                                                   pz + a.eps * ngz, rx, ry, rz, 0.0, np.inf)
            if kind2 < 0 or object_index(g, kind2, prim2) != a.src_obj[k]:
                continue
            if mt == CONDUCTOR:
                for j in range(nl):
                    beta[j] = _fresnel_conductor(cos_i, a.mat_eta[mat, j], a.mat_kappa[mat, j])
            elif mt == PERFECT_MIRROR:
                for j in range(nl):
                    beta[j] = 1.0
            elif mt == DIELECTRIC:
                n_in = a.mat_ior[mat]
                fr = _fresnel_dielectric(cos_i, 1.0 / n_in if front else n_in)
                for j in range(nl):
                    beta[j] = fr
            else:
                s_len = math.sqrt((px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2)
                if not dif_specular(dstack, a.mat_dif[mat], cos_i, rad / s_len, tmp):
                    continue
                for j in range(nl):
                    beta[j] = tmp[j]
            wgt = omega / n_s * wpix
            for j in range(nl):
                film[iy, ix, j] += beta[j] * a.src_radiance[k, j] * wgt


@njit(cache=True, parallel=True, error_model="numpy")
def camera_pass(g, dstack, a, film, width, height, spp, max_depth, seeds):
    """The camera-side estimators (:func:`_camera_ray`): ``spp`` jittered rays per pixel.

    ``film`` (row, col, wavelength) receives the pixel-averaged radiance. Row ``r`` draws
    from ``np.random.seed(seeds[r])``, so the result does not depend on the thread count.
    """
    nl = film.shape[2]
    cam = a.cam
    for row in prange(height):
        np.random.seed(seeds[row])
        beta = np.empty(nl)
        out = np.empty(nl)
        tmp = np.empty(nl)
        f = np.empty(nl)
        for col in range(width):
            for _ in range(spp):
                fx = (col + np.random.random()) / width
                fy = (row + np.random.random()) / height
                xi = (2.0 * fx - 1.0) * cam[12]
                yi = (1.0 - 2.0 * fy) * cam[13]
                dx = cam[3] + xi * cam[6] + yi * cam[9]
                dy = cam[4] + xi * cam[7] + yi * cam[10]
                dz = cam[5] + xi * cam[8] + yi * cam[11]
                dx, dy, dz = _norm(dx, dy, dz)
                _camera_ray(g, dstack, a, cam[0], cam[1], cam[2], dx, dy, dz, max_depth,
                            beta, out, tmp, f)
                for j in range(nl):
                    film[row, col, j] += out[j] / spp
