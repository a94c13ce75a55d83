"""The coherence-tracking path tracer against closed forms, and its reproducibility.

Mirrors :mod:`scatterkit.render.engine` and :mod:`scatterkit.render.integrator`.
Tolerances come from the Monte Carlo standard errors the renderer reports (from the spread of
its batches), not from fixed margins.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap

import numpy as np
import pytest

from scatterkit.render import load_scene, render

PLANE_SCENE = """
[render]
width = {w}
height = {h}
spp = {spp}
camera_spp = 4
max_depth = {depth}
wavelengths = "400nm:700nm:8"
seed = 3

[camera]
position = [0.0, -0.25, 0.25]
look_at = [0.0, 0.0, 0.0]
fov_deg = 50

[[source]]
position = [0.03, 0.02, 0.08]
radius = "1 cm"
spectrum = "D65"
radiance = 2.0

[material.white]
type = "diffuse"
albedo = {albedo}

[[object]]
shape = "rect"
center = [0.0, 0.0, 0.0]
size = [0.6, 0.6]
material = "white"
"""


def _scene(tmp_path, text, **kw):
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(text.format(**kw)))
    return load_scene(path)


def _plane_hits(scene, w, h):
    """World point on z = 0 seen through each pixel centre, and a mask of valid pixels."""
    cam = scene.camera
    pos = np.asarray(cam.position, float)
    fwd = np.asarray(cam.look_at, float) - pos
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(cam.up, float))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    tw = math.tan(math.radians(cam.fov_deg) / 2)
    th = tw * h / w
    xs = (2 * (np.arange(w) + 0.5) / w - 1) * tw
    ys = (1 - 2 * (np.arange(h) + 0.5) / h) * th
    d = fwd + xs[None, :, None] * right + ys[:, None, None] * up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    t = -pos[2] / d[..., 2]
    p = pos + t[..., None] * d
    inside = (t > 0) & (np.abs(p[..., 0]) < 0.3) & (np.abs(p[..., 1]) < 0.3)
    return p, inside


@pytest.mark.parametrize("direct", ["camera", "light"])
def test_irradiance_under_spherical_source(tmp_path, direct):
    """A Lambertian plane under a spherical source of radiance L, radius R, whose centre is at
    distance D and angle theta from the normal, has radiance a L (R/D)^2 cos(theta) (exact
    while the whole sphere is above the plane). Checked for both estimators of direct light:
    sampling the source from the camera side, and light tracing with camera connections."""
    w, h = 48, 36
    scene = _scene(tmp_path, PLANE_SCENE, w=w, h=h, spp=400 if direct == "light" else 1,
                   depth=1, albedo=0.5)
    if direct == "camera":
        scene = dataclasses.replace(
            scene, settings=dataclasses.replace(scene.settings, camera_spp=64))
    ds = render(scene, progress=False, direct=direct)
    y = ds["XYZ"].sel(channel="Y").values
    se = ds["Y_stderr"].values
    p, inside = _plane_hits(scene, w, h)
    src = scene.sources[0]
    c = np.asarray(src.position)
    r = src.radius_m
    v = c - p
    dist = np.linalg.norm(v, axis=-1)
    expected = 0.5 * src.radiance * (r / dist) ** 2 * (v[..., 2] / dist)
    # exclude the pixels where the source sphere is in front of the plane
    to_src = c - np.asarray(scene.camera.position)
    cam_d = p - np.asarray(scene.camera.position)
    cam_d /= np.linalg.norm(cam_d, axis=-1, keepdims=True)
    along = cam_d @ to_src
    miss = np.linalg.norm(to_src - along[..., None] * cam_d, axis=-1) > 1.5 * r
    m = inside & miss
    assert m.sum() > 0.8 * inside.sum()
    # per-pixel errors are Monte Carlo noise of the size the renderer reports: the summed
    # squared error over ~1500 pixels matches the summed reported variance within ~10 %
    # (the variance estimates themselves come from 16 or more batches each)
    ratio = float(np.sum((y[m] - expected[m]) ** 2) / np.sum(se[m] ** 2))
    assert 0.75 < ratio < 1.3, ratio
    rel = (y[m] - expected[m]) / expected[m]
    mean_se = float(np.sqrt(np.sum((se[m] / expected[m]) ** 2)) / m.sum())
    # the pixel-centre evaluation of a smooth field adds a bias below 1e-3 at this sampling
    assert abs(float(np.mean(rel))) < 4 * mean_se + 1e-3


def test_source_seen_directly_has_its_radiance(tmp_path):
    """Pixels wholly inside the image of the source show exactly its radiance (Y)."""
    w, h = 48, 36
    scene = _scene(tmp_path, PLANE_SCENE, w=w, h=h, spp=1, depth=1, albedo=0.0)
    ds = render(scene, progress=False)
    y = ds["XYZ"].sel(channel="Y").values
    src = scene.sources[0]
    assert np.isclose(np.max(y), src.radiance, rtol=1e-9)
    assert np.sum(np.isclose(y, src.radiance, rtol=1e-9)) >= 4


def test_reproducible_and_thread_independent(tmp_path):
    import numba

    scene = _scene(tmp_path, PLANE_SCENE, w=24, h=16, spp=200, depth=3, albedo=0.7)
    a = render(scene, progress=False)["radiance"].values
    b = render(scene, progress=False)["radiance"].values
    np.testing.assert_array_equal(a, b)
    n = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        c = render(scene, progress=False)["radiance"].values
    finally:
        numba.set_num_threads(n)
    np.testing.assert_array_equal(a, c)
    d = render(scene, seed=99, progress=False)["radiance"].values
    assert not np.array_equal(a, d)


def test_time_limit_stops(tmp_path, capsys):
    scene = _scene(tmp_path, PLANE_SCENE, w=24, h=16, spp=1, depth=2, albedo=0.5)
    ds = render(scene, time_s=0.5, progress=True)
    assert ds.attrs["light_paths"] >= 4 * 16384
    assert ds.attrs["trace_time_s"] < 10.0


@pytest.mark.parametrize("albedo", [0.3, 0.8])
def test_interreflection_energy_in_a_closed_sphere(tmp_path, albedo):
    """Integrating sphere: a source of flux Phi at the centre of a closed diffuse shell of
    radius Rs and albedo a gives the wall radiance a Phi / (pi 4 pi Rs^2 (1 - a)) everywhere
    (direct plus all interreflections)."""
    text = f"""
    [render]
    width = 16
    height = 12
    spp = 2000
    camera_spp = 1
    max_depth = 64
    wavelengths = "400nm:700nm:4"
    seed = 5
    [camera]
    position = [0.0, 0.0, 0.3]
    look_at = [0.2, 0.0, 0.3]
    fov_deg = 60
    [[source]]
    position = [0.0, 0.0, 0.0]
    radius = "2 cm"
    spectrum = "D65"
    radiance = 1.0
    [material.wall]
    type = "diffuse"
    albedo = {albedo}
    [[object]]
    shape = "sphere"
    center = [0.0, 0.0, 0.0]
    radius = 0.5
    material = "wall"
    """
    path = tmp_path / "furnace.toml"
    path.write_text(textwrap.dedent(text))
    from scatterkit.render.scene import SceneError

    # the camera sits inside the shell: that is refused for a scene file ...
    with pytest.raises(SceneError):
        load_scene(path)
    # ... so build the scene without that check (the physics is what is tested here)
    from scatterkit.render import scene as scene_mod

    scene = scene_mod.load_scene(path, check=False)
    ds = render(scene, progress=False)
    y = ds["XYZ"].sel(channel="Y").values
    # the source seen directly covers the centre; the wall fills the rest
    src_r, rs = 0.02, 0.5
    flux_y = 4 * math.pi**2 * src_r**2 * 1.0
    expected = albedo * flux_y / (math.pi * 4 * math.pi * rs**2 * (1 - albedo))
    wall = y < 0.5
    se = ds["Y_stderr"].values[wall]
    mean = float(np.mean(y[wall]))
    tol = 4 * float(np.sqrt(np.sum(se**2))) / wall.sum()
    assert abs(mean - expected) < tol + 2e-3 * expected


MIRROR_SCENE = """
[render]
width = 40
height = 30
spp = 1
camera_spp = {cspp}
max_depth = 4
wavelengths = "400nm:700nm:8"
seed = 2

[camera]
position = [0.0, -0.2, 0.1]
look_at = [0.0, 0.0, 0.0]
fov_deg = 40

[[source]]
position = [0.0, 0.2, 0.1]
radius = "{radius}"
radiance = 3.0

[material.mirror]
type = "conductor"
material = "{metal}"

[[object]]
shape = "rect"
center = [0.0, 0.0, 0.0]
size = [0.3, 0.3]
material = "mirror"
"""


@pytest.mark.parametrize(("radius", "metal"), [("0.2 mm", "perfect"), ("3 mm", "perfect"),
                                               ("0.2 mm", "aluminium")])
def test_mirror_image_of_a_source_carries_radiance_times_solid_angle(tmp_path, radius, metal):
    """The mirror image of a sphere of radiance L and radius R seen at distance D (camera to
    the virtual centre) adds up, over the pixels, to R_F L Omega with
    Omega = 2 pi (1 - sqrt(1 - (R/D)^2)) and R_F the Fresnel reflectance at the mirror angle
    (sum over pixels of Y x pixel solid angle). This holds for sub-pixel images (drawn by
    glint_pass) and for images of many pixels alike."""
    scene = _scene(tmp_path, MIRROR_SCENE, cspp=4, radius=radius, metal=metal)
    ds = render(scene, progress=False)
    y = ds["XYZ"].sel(channel="Y").values.astype(float)
    w, h = 40, 30
    tw = math.tan(math.radians(40) / 2)
    th = tw * h / w
    xs = (2 * (np.arange(w) + 0.5) / w - 1) * tw
    ys = (1 - 2 * (np.arange(h) + 0.5) / h) * th
    cos3 = (1 + xs[None, :] ** 2 + ys[:, None] ** 2) ** -1.5
    a_pix = 4 * tw * th / (w * h)
    total = float(np.sum(y * a_pix * cos3))
    src = scene.sources[0]
    cam = np.asarray(scene.camera.position)
    virtual = np.asarray(src.position) * np.array([1, 1, -1])
    dist = float(np.linalg.norm(virtual - cam))
    omega = 2 * math.pi * (1 - math.sqrt(1 - (src.radius_m / dist) ** 2))
    if metal == "perfect":
        r_f = 1.0
    else:
        from scatterkit.materials import Material
        from scatterkit.polarization import fresnel_reflectance
        from scatterkit.render.film import cmf_bins, source_bins

        cos_i = float(virtual[2] - cam[2]) / dist * -1
        wl = scene.settings.wavelengths.wavelengths_m
        eps = Material.resolve("aluminium").index(wl) ** 2
        rf = fresnel_reflectance(math.acos(abs(cos_i)), eps)
        lb = source_bins(scene.settings.wavelengths, "D65", 1.0)
        r_f = float(np.sum(rf * lb * cmf_bins(scene.settings.wavelengths)[:, 1]))
    # the image's edge pixels are integrated with 16 x camera_spp samples per pixel and the
    # pixel solid angle is taken at the pixel centre: together well below 1 %
    assert total == pytest.approx(r_f * src.radiance * omega, rel=0.01)


def test_lamp_inside_glass_is_seen_with_radiance_over_n_squared(tmp_path):
    """A source of radiance L at the centre of a glass sphere (index n) is seen along radial
    rays, at normal incidence: the radiance in the air is L (1 - R0) / n^2 with
    R0 = ((n - 1) / (n + 1))^2 (radiance scales as n^2 across an interface; the reflected part
    returns to the source, which absorbs it). Its apparent radius is n times larger, so the
    intensity is conserved."""
    text = """
    [render]
    width = 41
    height = 41
    spp = 1
    camera_spp = 64
    max_depth = 4
    wavelengths = "400nm:700nm:4"
    [camera]
    position = [0.0, -0.5, 0.0]
    look_at = [0.0, 0.0, 0.0]
    fov_deg = 12
    [[source]]
    position = [0.0, 0.0, 0.0]
    radius = "1 cm"
    radiance = 2.0
    [material.glass]
    type = "dielectric"
    ior = 1.5
    [[object]]
    shape = "sphere"
    center = [0.0, 0.0, 0.0]
    radius = "4 cm"
    material = "glass"
    """
    path = tmp_path / "lamp.toml"
    path.write_text(textwrap.dedent(text))
    ds = render(load_scene(path), progress=False)
    y = ds["XYZ"].sel(channel="Y").values.astype(float)
    centre = y[18:23, 18:23]
    n = 1.5
    expected = 2.0 * (1 - ((n - 1) / (n + 1)) ** 2) / n**2
    # the centre pixels see the source whole; the camera pass chooses reflection with the
    # Fresnel probability (4 %), a binomial noise of ~2.5 % per pixel at 64 rays: 25 pixels
    se = expected * math.sqrt(0.04 * 0.96 / 64) / 0.96 / 5
    assert abs(float(centre.mean()) - expected) < 4 * se
