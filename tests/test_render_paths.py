"""Every light path counted: secondary sources, path coverage, clamps and slots.

Mirrors the estimators of :mod:`scatterkit.render.integrator` and the engine's census
(:mod:`scatterkit.render.engine`). Tolerances are the renderers' reported standard errors
(``Y_stderr``, the spread of their batches) times 4, plus stated model allowances.

* **Secondary sources** (a diffuse surface or a medium re-emitting light) restart as point
  sources at the scattering point, so what a diffractive surface receives from them cannot
  depend on how the emitter is cut into objects, and a uniform bright field gives every mode
  the radiance times the BRDF integrated over the incident directions.
* **Path coverage**: a source inside a medium lights a diffuse object in it (next-event
  estimation inside the medium); the milky vase of Fig. 1 (lit through its glass and seen
  through it, merged from photons) against an independent photon simulation written here.
"""

from __future__ import annotations

import math
import textwrap
import warnings

import numpy as np
import pytest
from numba import njit

from scatterkit import synth, tables
from scatterkit.errors import SamplingWarning
from scatterkit.render import clamp_report, load_scene, render
from scatterkit.render import scene as scene_mod
from scatterkit.render.diffractive import dif_eval, dif_specular

WL = "450nm:650nm:4"
THETAS_DEG = [0.0, 20.0, 40.0, 60.0, 80.0]
RATIOS = [1e-3, 0.01, 0.1]


@pytest.fixture(scope="module")
def surface(tmp_path_factory):
    """A rough copper patch (Gaussian heights, rms 30 nm, correlation 0.5 um, 12.8 um wide):
    about half the light in the coherent peak, a diffuse lobe ~0.3 wide in direction cosines.
    Its wave table (5 incidences, 3 ratios, 32^2 directions, 4 bins) and the height map for the
    geometric mode."""
    from scatterkit.data_formats import write

    d = tmp_path_factory.mktemp("paths")
    hm = synth.gaussian_random_surface(64, 0.2e-6, 30e-9, 0.5e-6, seed=3)
    write(hm, d / "gauss.x3p")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SamplingWarning)
        tables.brdf_table(hm, d / "gauss.nc", theta_i_rad=np.radians(THETAS_DEG),
                          source_ratio=RATIOS, wavelengths=WL, resolution=32, workers=0,
                          material="copper")
    return d


def _panel(kind, d):
    if kind == "wave":
        return f'type = "diffractive"\nmode = "wave"\ntables = ["{d / "gauss.nc"}"]'
    if kind == "geometric":
        return (f'type = "diffractive"\nmode = "geometric"\ntables = ["{d / "gauss.nc"}"]\n'
                f'surface = "{d / "gauss.x3p"}"')
    if kind == "perfect":
        return 'type = "conductor"\nmaterial = "perfect"'
    return 'type = "conductor"\nmaterial = "copper"'


def _region(ds, rows, cols):
    """Mean Y over a pixel block and its standard error (pixels taken as independent)."""
    y = ds["XYZ"].sel(channel="Y").values.astype(float)[rows, cols]
    se = ds["Y_stderr"].values.astype(float)[rows, cols]
    return float(y.mean()), float(np.sqrt(np.sum(se**2)) / se.size)


# -- secondary sources: tessellation -----------------------------------------------------------
FLOOR_SCENE = """
[render]
width = 40
height = 40
spp = 16
camera_spp = 64
max_depth = 6
wavelengths = "{wl}"
seed = {seed}
[camera]
position = [0.0, -0.5, 0.3]
look_at = [0.0, 0.0, 0.15]
fov_deg = 14
[[source]]
position = [0.0, 0.25, 0.45]
radius = "2 cm"
radiance = 1000.0
[material.floor]
type = "diffuse"
albedo = 0.5
[material.panel]
{panel}
[[object]]
shape = "rect"
material = "panel"
center = [0.0, 0.0, 0.15]
size = [0.1, 0.1]
normal = [0, -1, 0]
tangent = [1, 0, 0]
"""


def _floor(n):
    step = 0.6 / n
    out = []
    for i in range(n):
        for j in range(n):
            cx, cy = -0.3 + (i + 0.5) * step, -0.55 + (j + 0.5) * step
            out.append(f'[[object]]\nshape = "rect"\nmaterial = "floor"\n'
                       f'center = [{cx:.9f}, {cy:.9f}, 0.0]\nsize = [{step:.9f}, {step:.9f}]\n')
    return "\n".join(out)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["wave", "geometric"])
def test_light_from_a_large_diffuse_emitter_does_not_depend_on_its_tessellation(
        surface, tmp_path, kind):
    """A 10 cm diffractive panel lit only by a 60 cm diffuse floor (the lamp is behind the
    panel's plane), the camera seeing the floor in the panel's mirror direction: the floor as
    one rect and cut into 6 x 6 tiles give the same panel radiance within 4 sigma (the issue
    measured 1.1e-2 +- 3.9e-3 against 7.9e-5 +- 7.7e-5 when the floor became its objects'
    bounding spheres). The panel also shows about what a smooth copper mirror shows
    (7.02e-2 here): wave 6.46e-2, geometric 7.56e-2, the two lobes averaging the floor's
    gradient over different widths."""
    res = {}
    for n in (1, 6):
        text = FLOOR_SCENE.format(wl=WL, seed=5 + n, panel=_panel(kind, surface)) + _floor(n)
        path = tmp_path / f"floor{n}.toml"
        path.write_text(textwrap.dedent(text))
        ds = render(load_scene(path), progress=False)
        res[n] = _region(ds, slice(12, 28), slice(12, 28))
    (y1, e1), (y6, e6) = res[1], res[6]
    assert y1 > 0 and y6 > 0
    assert abs(y1 - y6) < 4 * math.hypot(e1, e6), (res, kind)
    # in the smooth copper mirror's range (the floor's radiance varies over the lobe)
    assert 0.8 < y1 / 7.02e-2 < 1.2, y1


# -- secondary sources: a uniform bright field --------------------------------------------------
def _bright_field_geometry():
    """Panel at P = (0.3, 0, 0) in an integrating sphere (R = 0.5 m, albedo 0.8) whose lamp
    (radius 1 cm) sits at the centre: the walls are lit directly as uniformly as by their
    interreflections. The panel's normal makes 50 deg with the lamp direction; a black ball
    next to the lamp hides it from the panel (its shadow falls behind the panel). The camera
    looks at the panel at 40 deg, in the plane at right angles to the lamp's, so that neither
    the mirror direction nor the lobe reaches the black ball."""
    ell = np.array([-1.0, 0.0, 0.0])
    n = np.array([-math.cos(math.radians(50)), 0.0, math.sin(math.radians(50))])
    b1 = ell - (ell @ n) * n
    b1 /= np.linalg.norm(b1)
    t2 = np.cross(n, b1)
    wo = math.cos(math.radians(40)) * n + math.sin(math.radians(40)) * t2
    p = np.array([0.3, 0.0, 0.0])
    return p, n, t2, wo, p + 0.2 * wo


BRIGHT_SCENE = """
[render]
width = 32
height = 32
spp = 2
camera_spp = {cspp}
max_depth = 40
wavelengths = "{wl}"
seed = {seed}
[camera]
position = [{cx:.9f}, {cy:.9f}, {cz:.9f}]
look_at = [0.3, 0.0, 0.0]
fov_deg = 10
[[source]]
position = [0.0, 0.0, 0.0]
radius = "1 cm"
radiance = 1.0
[material.wall]
type = "diffuse"
albedo = 0.8
[material.black]
type = "diffuse"
albedo = 0.0
[material.panel]
{panel}
[[object]]
shape = "sphere"
material = "wall"
center = [0.0, 0.0, 0.0]
radius = 0.5
[[object]]
shape = "sphere"
material = "black"
center = [0.06, 0.0, 0.0]
radius = 0.025
[[object]]
shape = "rect"
material = "panel"
center = [0.3, 0.0, 0.0]
size = [0.05, 0.05]
normal = [{nx:.9f}, {ny:.9f}, {nz:.9f}]
tangent = [{tx:.9f}, {ty:.9f}, {tz:.9f}]
"""


@njit(cache=True)
def _incident_integral(st, d, wox, woy, woz, ratio, n, acc, tmp):
    """acc = integral over incident directions of f(wi, wo) cos(theta_i) dOmega_i (midpoint
    rule on the (u, v) disk, cos dOmega = du dv) for a point source (``ratio``)."""
    acc[:] = 0.0
    h = 2.0 / n
    for iv in range(n):
        v = -1.0 + (iv + 0.5) * h
        for iu in range(n):
            u = -1.0 + (iu + 0.5) * h
            r2 = u * u + v * v
            if r2 >= 1.0:
                continue
            dif_eval(st, d, u, v, math.sqrt(1.0 - r2), wox, woy, woz, ratio, tmp)
            for q in range(acc.shape[0]):
                acc[q] += tmp[q] * h * h


def _expected_factor(surface, kind, scene, tangent, normal, wo):
    """Y-weighted integral of f over the incident hemisphere at wo (plus the delta), for light
    from point secondary sources (the walls), with the scene's spectrum."""
    from scatterkit.render.engine import prepare
    from scatterkit.render.film import cmf_bins

    prep = prepare(scene)
    st = prep.stack
    t = tangent - (tangent @ normal) * normal
    t /= np.linalg.norm(t)
    b = np.cross(normal, t)
    lo = (wo @ t, wo @ b, wo @ normal)
    nl = scene.settings.wavelengths.size
    acc, tmp = np.zeros(nl), np.zeros(nl)
    _incident_integral(st, 0, *lo, 0.0, 1024, acc, tmp)
    spec = np.zeros(nl)
    dif_specular(st, 0, lo[2], 0.0, spec)
    ybar = cmf_bins(scene.settings.wavelengths)[:, 1]
    w = np.asarray(prep.arrays.src_radiance[0]) * ybar
    return float(((acc + spec) * w).sum() / w.sum()), float((acc * w).sum() / w.sum())


@pytest.mark.slow
def test_uniform_bright_field_gives_every_mode_albedo_times_radiance(surface, tmp_path):
    """Furnace-like: a panel in the uniform light of an integrating sphere's walls. A perfect
    mirror shows the wall radiance L; a diffractive panel must show L times the BRDF integrated
    over the incident hemisphere at the viewing direction (delta included), A(wo), within
    4 sigma plus 0.3 % (the midpoint rule and the field's uniformity), in both modes. Measured:
    A = 0.665 (wave) and 0.678 (geometric), the flat copper's Fresnel reflectance 0.66: the
    modes differ by their own scatter (2 %), and the images by the same amount within the
    noise."""
    _p, n, t2, wo, cam = _bright_field_geometry()
    out = {}
    scenes = {}
    for k, kind in enumerate(("perfect", "wave", "geometric")):
        text = BRIGHT_SCENE.format(wl=WL, seed=11 + k, cspp=64, panel=_panel(kind, surface),
                                   cx=cam[0], cy=cam[1], cz=cam[2], nx=n[0], ny=n[1], nz=n[2],
                                   tx=t2[0], ty=t2[1], tz=t2[2])
        path = tmp_path / f"bright_{kind}.toml"
        path.write_text(textwrap.dedent(text))
        # the camera sits inside the sphere: build the scene without that check
        scenes[kind] = scene_mod.load_scene(path, check=False)
        ds = render(scenes[kind], progress=False)
        out[kind] = _region(ds, slice(8, 24), slice(8, 24))
    big_l, e_l = out["perfect"]
    assert big_l > 0
    factors = {}
    for kind in ("wave", "geometric"):
        a_full, _ = _expected_factor(surface, kind, scenes[kind], t2, n, wo)
        factors[kind] = a_full
        y, e = out[kind]
        expected = big_l * a_full
        tol = 4 * math.hypot(e, a_full * e_l) + 3e-3 * expected
        assert abs(y - expected) < tol, (kind, y, expected, tol, out)
    # the two modes of one surface agree with each other as their BRDFs do, and both with the
    # flat copper's Fresnel reflectance at 40 deg within 3 % (the surface's own scatter: slope
    # corrections and light the wave table holds beyond its direction grid)
    y_w, e_w = out["wave"]
    y_g, e_g = out["geometric"]
    model = big_l * (factors["wave"] - factors["geometric"])
    assert abs((y_w - y_g) - model) < 4 * math.hypot(e_w, e_g), (out, factors)
    r_f = _copper_fresnel(scenes["wave"], 40.0)
    for kind, a_full in factors.items():
        assert abs(a_full - r_f) < 0.03 * r_f, (kind, a_full, r_f)


def _copper_fresnel(scene, theta_deg):
    from scatterkit.materials import Material
    from scatterkit.polarization import fresnel_reflectance
    from scatterkit.render.film import cmf_bins, source_bins

    wl = scene.settings.wavelengths
    eps = Material.resolve("copper").index(wl.wavelengths_m) ** 2
    rf = fresnel_reflectance(math.radians(theta_deg), eps)
    w = source_bins(wl, "D65", 1.0) * cmf_bins(wl)[:, 1]
    return float(np.sum(rf * w) / np.sum(w))


# -- a source inside a medium lighting a diffuse object in it -----------------------------------
INSIDE_SCENE = """
[render]
width = 24
height = 24
spp = 64
camera_spp = 64
max_depth = 8
wavelengths = "400nm:700nm:4"
seed = 4
[camera]
position = [0.0, -0.3, 0.0]
look_at = [0.0, 0.0, -0.015]
fov_deg = 6
[[source]]
position = [0.0, 0.0, 0.02]
radius = "4 mm"
radiance = 10.0
[material.glass]
type = "dielectric"
ior = 1.33
{medium_key}
[material.white]
type = "diffuse"
albedo = 0.5
{medium}
[[object]]
shape = "sphere"
material = "glass"
center = [0.0, 0.0, 0.0]
radius = "5 cm"
[[object]]
shape = "rect"
material = "white"
center = [0.0, 0.0, -0.015]
size = ["3 cm", "3 cm"]
normal = [0.0, -0.6, 0.8]
"""


def test_source_in_a_medium_lights_a_diffuse_object_in_it(tmp_path):
    """A lamp and a white card inside a water sphere, seen through the water: a medium of
    sigma_s = 1e-6 /m must not change the card's radiance (it cut it by 47 % when next-event
    estimation skipped sources inside media); both equal within 4 sigma."""
    res = {}
    for name, key, med in (
            ("clear", "", ""),
            ("thin", 'medium = "thin"',
             '[medium.thin]\ntype = "homogeneous"\nsigma_s_per_m = 1e-6')):
        path = tmp_path / f"{name}.toml"
        path.write_text(textwrap.dedent(INSIDE_SCENE.format(medium_key=key, medium=med)))
        ds = render(load_scene(path), progress=False)
        res[name] = _region(ds, slice(6, 18), slice(6, 18))
    (yc, ec), (yt, et) = res["clear"], res["thin"]
    assert yc > 0
    assert abs(yc - yt) < 4 * math.hypot(ec, et), res


# -- Fig. 1's milky vase against an independent photon simulation -------------------------------
VASE_SCENE = """
[render]
width = 48
height = 48
spp = 1000
camera_spp = 16
max_depth = 16
wavelengths = "545nm:565nm:1"
seed = 2
[camera]
position = [0.0, -0.4, 0.0]
look_at = [0.0, 0.0, 0.0]
fov_deg = 12
[[source]]
position = [0.2, 0.0, 0.0]
radius = "3 mm"
radiance = 1000.0
[material.water]
type = "dielectric"
ior = 1.33
medium = "milk"
[medium.milk]
type = "homogeneous"
phase = "rayleigh"
sigma_s_per_m = 28.6
[[object]]
shape = "sphere"
material = "water"
center = [0.0, 0.0, 0.0]
radius = "3.5 cm"
"""


def _fresnel(cos_i, eta):
    sin2 = eta * eta * np.maximum(0.0, 1 - cos_i * cos_i)
    cos_t = np.sqrt(np.maximum(0.0, 1 - sin2))
    rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    return np.where(sin2 >= 1, 1.0, 0.5 * (rs * rs + rp * rp)), cos_t


def _photon_simulation(n, lamp, lamp_r, radiance, big_r, ior, sigma_s, cam, det_r, rng):
    """Irradiance at the camera (integral of L dOmega) from a sphere of milky water lit by a
    small Lambertian lamp: photons from the lamp (intensity L pi r^2 in every direction, sent
    into the cone that holds the sphere), Fresnel reflection and refraction (unpolarised,
    chosen by probability), free flights in the water and Rayleigh scattering, until they
    leave; those whose rays pass within ``det_r`` of the camera count, divided by pi det_r^2.
    Independent of the renderer (numpy, written for this test)."""
    lamp, cam = np.asarray(lamp, float), np.asarray(cam, float)
    intensity = radiance * math.pi * lamp_r**2
    dist = np.linalg.norm(lamp)
    axis = -lamp / dist
    cos_max = math.sqrt(1 - (big_r / dist) ** 2)
    ct = 1 - rng.random(n) * (1 - cos_max)
    st = np.sqrt(1 - ct * ct)
    ph = 2 * math.pi * rng.random(n)
    e1 = np.cross(axis, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    d = ct[:, None] * axis + (st * np.cos(ph))[:, None] * e1 + (st * np.sin(ph))[:, None] * e2
    w = np.full(n, intensity * 2 * math.pi * (1 - cos_max) / n)
    p = np.repeat(lamp[None], n, axis=0)
    inside = np.zeros(n, bool)
    alive = np.ones(n, bool)
    caught = 0.0
    for _ in range(500):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        pp, dd, ins, ww = p[idx], d[idx], inside[idx], w[idx]
        b = np.sum(pp * dd, axis=1)
        disc = b * b - (np.sum(pp * pp, axis=1) - big_r**2)
        sq = np.sqrt(np.maximum(disc, 0.0))
        t = np.where(ins, -b + sq, -b - sq)
        hit = (disc > 0) & (t > 1e-12)
        leave = ~ins & ~hit
        q = cam - pp[leave]
        along = np.sum(q * dd[leave], axis=1)
        perp2 = np.sum(q * q, axis=1) - along**2
        caught += float(np.sum(ww[leave][(along > 0) & (perp2 < det_r**2)]))
        alive[idx[leave]] = False
        ts = np.where(ins, -np.log1p(-rng.random(idx.size)) / sigma_s, np.inf)
        scat = np.flatnonzero(ins & (ts < t))
        if scat.size:
            r = rng.random(scat.size)
            a = 4 * r - 2
            s = np.sqrt(a * a + 1)
            mu = np.clip(np.cbrt(a + s) + np.cbrt(a - s), -1, 1)
            phi = 2 * math.pi * rng.random(scat.size)
            d0 = dd[scat]
            helper = np.where(np.abs(d0[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
            f1 = np.cross(d0, helper)
            f1 /= np.linalg.norm(f1, axis=1, keepdims=True)
            f2 = np.cross(d0, f1)
            sm = np.sqrt(1 - mu * mu)
            p[idx[scat]] = pp[scat] + ts[scat, None] * d0
            d[idx[scat]] = (mu[:, None] * d0 + (sm * np.cos(phi))[:, None] * f1
                            + (sm * np.sin(phi))[:, None] * f2)
        surf = np.flatnonzero(hit & ~(ins & (ts < t)))
        if surf.size:
            ph_ = pp[surf] + t[surf, None] * dd[surf]
            nrm = ph_ / big_r
            ins_s = ins[surf]
            nrm = np.where(ins_s[:, None], -nrm, nrm)
            d0 = dd[surf]
            cos_i = -np.sum(d0 * nrm, axis=1)
            eta = np.where(ins_s, ior, 1 / ior)
            fr, cos_t = _fresnel(cos_i, eta)
            refl = rng.random(surf.size) < fr
            new = np.where(refl[:, None], d0 + 2 * cos_i[:, None] * nrm,
                           eta[:, None] * d0 + (eta * cos_i - cos_t)[:, None] * nrm)
            d[idx[surf]] = new / np.linalg.norm(new, axis=1, keepdims=True)
            p[idx[surf]] = ph_
            inside[idx[surf]] = np.where(refl, ins_s, ~ins_s)
    return caught / (math.pi * det_r**2)


@pytest.mark.slow
def test_milky_vase_matches_an_independent_photon_simulation(tmp_path):
    """A reduced Fig. 1 vase: a water sphere (radius 3.5 cm, index 1.33, Rayleigh medium of
    optical depth 2 across) lit from the side by a 3 mm lamp at 20 cm, seen from 40 cm: the
    light that leaves the vase toward the camera, integrated over the image (sum of Y times
    the pixel solid angle), against the photon simulation of this module (1.5e6 photons, a
    4 cm detector). The glow is lit through the glass and seen through it: the renderer merges
    it from photons (95 % of the light here; the rest is the lamp's glint, drawn by the glint
    pass). Acceptance: within 10 %. Measured: render 0.962e-3 to 0.973e-3 (+-0.8 %) against
    0.977e-3 to 1.007e-3 (+-2 %), a ratio of 0.975 +- 0.012; before the merging the renderer
    gave 16 times too little."""
    path = tmp_path / "vase.toml"
    path.write_text(textwrap.dedent(VASE_SCENE))
    scene = load_scene(path)
    ds = render(scene, progress=False)
    y = ds["XYZ"].sel(channel="Y").values.astype(float)
    se = ds["Y_stderr"].values.astype(float)
    w = h = 48
    tw = math.tan(math.radians(6.0))
    xs = (2 * (np.arange(w) + 0.5) / w - 1) * tw
    omega = 4 * tw * tw / (w * h) * (1 + xs[None, :] ** 2 + xs[:, None] ** 2) ** -1.5
    e_render = float(np.sum(y * omega))
    s_render = float(np.sqrt(np.sum((se * omega) ** 2)))
    assert ds.attrs["light_fraction_merged"] > 0.5
    rng = np.random.default_rng(20260101)
    n_sim = 1_500_000
    e_sim = _photon_simulation(n_sim, (0.2, 0.0, 0.0), 3e-3, 1000.0, 0.035, 1.33, 28.6,
                               (0.0, -0.4, 0.0), 0.04, rng)
    ratio = e_render / e_sim
    assert abs(ratio - 1) < 0.10, (e_render, s_render, e_sim)
    assert s_render < 0.03 * e_render


# -- clamps and slots ---------------------------------------------------------------------------
@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_lookup_clamps_are_counted_and_reported(surface, tmp_path):
    """Secondary light looked up at the most coherent node and incidences beyond the table's
    last node are counted per material, in the Dataset's attributes and the summary line."""
    text = FLOOR_SCENE.format(wl=WL, seed=1, panel=_panel("wave", surface)) + _floor(1)
    text = text.replace("spp = 16", "spp = 1").replace("camera_spp = 64", "camera_spp = 2")
    path = tmp_path / "floor.toml"
    path.write_text(textwrap.dedent(text))
    ds = render(load_scene(path), progress=False)
    n = int(ds.attrs["lookups"][0])
    point = int(ds.attrs["lookups_ratio_point_secondary"][0])
    assert n > 500
    assert 0.9 * n < point <= n          # nearly all its light comes from the floor
    assert int(ds.attrs["lookups_ratio_below"][0]) == 0
    assert ds.attrs["diffractive_materials"] == "panel"
    assert "material panel:" in ds.attrs["clamp_summary"]
    assert "point secondary source" in ds.attrs["clamp_summary"]


def test_a_too_small_source_is_counted_below_the_table(surface, tmp_path):
    """Virtual sources seen through a mirror can fall below a table's smallest ratio without
    the scene check seeing them (it checks primary sources): such lookups are counted."""
    text = f"""
    [render]
    width = 16
    height = 16
    spp = 8
    camera_spp = 1
    max_depth = 3
    wavelengths = "{WL}"
    [camera]
    position = [0.0, -0.3, 0.25]
    look_at = [0.0, 0.0, 0.0]
    fov_deg = 30
    [[source]]
    position = [0.0, 0.0, -0.8]
    radius = "0.2 mm"
    radiance = 1e4
    [material.panel]
    {_panel("wave", surface)}
    [material.mirror]
    type = "conductor"
    material = "perfect"
    [[object]]
    shape = "rect"
    material = "panel"
    center = [0.0, 0.0, 0.0]
    size = [0.1, 0.1]
    [[object]]
    shape = "rect"
    material = "mirror"
    center = [0.0, 0.0, 0.5]
    size = [1.0, 1.0]
    normal = [0, 0, -1]
    """
    path = tmp_path / "virtual.toml"
    path.write_text(textwrap.dedent(text))
    # the source sits behind the panel and is refused by no check (it lights nothing
    # directly); through the mirror it is 0.2 mm at ~1.8 m: rho/s ~ 1.1e-4 < 1e-3
    ds = render(scene_mod.load_scene(path, check=False), progress=False)
    assert int(ds.attrs["lookups_ratio_below"][0]) > 0


def test_light_slots_follow_the_thread_count(monkeypatch):
    import numba

    from scatterkit.render import engine

    assert engine.light_slots() == max(engine.MIN_SLOTS, numba.get_num_threads())
    monkeypatch.setattr(numba, "get_num_threads", lambda: 12)
    assert engine.light_slots() == 12


def test_light_cut_at_max_depth_is_named_before_rendering_and_reported(tmp_path):
    """In a closed diffuse sphere (albedo 0.8) with max_depth 2, light keeps bouncing: the light
    paths cut at two surface vertices still carry 0.8^2 = 64 % of the emitted flux (before
    Russian roulette, which is unbiased); render names that class before the bulk of the paths
    and reports it after, in the summary and the attributes."""
    text = """
    [render]
    width = 8
    height = 8
    spp = 200
    camera_spp = 1
    max_depth = 2
    wavelengths = "400nm:700nm:4"
    [camera]
    position = [0.0, 0.0, 0.3]
    look_at = [0.2, 0.0, 0.3]
    fov_deg = 60
    [[source]]
    position = [0.0, 0.0, 0.0]
    radius = "2 cm"
    [material.wall]
    type = "diffuse"
    albedo = 0.8
    [[object]]
    shape = "sphere"
    center = [0.0, 0.0, 0.0]
    radius = 0.5
    material = "wall"
    """
    path = tmp_path / "cut.toml"
    path.write_text(textwrap.dedent(text))
    lines = []
    ds = render(scene_mod.load_scene(path, check=False), progress=False, log=lines.append)
    cut = ds.attrs["flux_cut_at_max_depth"]
    assert abs(cut - 0.64) < 0.02, cut
    assert any("not rendered: paths longer than max_depth = 2" in line for line in lines)
    # and after it, in the summary and the attributes
    assert ds.attrs["max_depth"] == 2
    report = clamp_report(ds)
    assert any(line.startswith(f"not rendered: {100 * cut:.2g} % of the emitted flux")
               and "max_depth = 2" in line for line in report), report
    assert ds.attrs["clamp_summary"].startswith("no table lookups; not rendered:")
