"""The classical limit: scatterkit's renderer against Mitsuba 3 on the same scenes.

Mirrors :mod:`scatterkit.render.mitsuba`. "The image matches Mitsuba 3 rendering the same
scene (same geometry, camera, emitter radiance, BRDFs) to within the Monte Carlo noise of
both, measured as the mean relative error over pixels with a stated bound."

How the images are compared (:func:`_compare`)
----------------------------------------------
*Pixels.* Only pixels whose camera rays all meet a diffuse surface first
(:func:`scatterkit.render.mitsuba.primary_hit_mask`, 8 x 8 rays per pixel, edges included) and
whose Mitsuba luminance is at least 5 % of the 99th percentile of those ("lit") are compared.
Pixels that see a source, a mirror or glass are left out of the chi^2 of the diffuse scenes:
there Mitsuba's path tracer finds the caustics seen in mirrors only by chance (heavy-tailed
pixels) and scatterkit merges them from photons (blurred by the merging radius); they are
compared on their own (the emitters through smooth surfaces, the room in a mirror, the medium
in glass, below).

*Noise.* Each renderer renders each scene 16 times with different seeds. scatterkit's
per-pixel standard error is its pooled ``Y_stderr`` (the spread of its light-path slots and
camera sub-passes, at least 240 degrees of freedom: :func:`_scatterkit`), which each test
checks against the spread of its 16 images (:func:`_check_stderr`). Mitsuba's is the spread
of its 16 images (15 degrees of freedom). Pixels are independent in Mitsuba; in
scatterkit one light path reaches up to ``max_depth`` pixels, but the measured spread of
the image total over seeds equals the quadrature sum of the per-pixel errors to within the
spread's own uncertainty (0.089 % vs 0.096 % on scene A's geometry, 4 seeds), so the pixels
are treated as independent.

*chi^2.* ``z = (Y_sk - Y_mi) / sqrt(se_sk^2 + se_mi^2)``. Because both errors are estimated,
``z`` is Student-t distributed with the Welch-Satterthwaite degrees of freedom ``nu`` of the
pixel, so ``E[z^2] = nu / (nu - 2)`` and ``Var[z^2] = 2 nu^2 (nu - 1) / ((nu - 2)^2 (nu - 4))``;
the mean of ``z^2`` over the ``N`` lit pixels must lie within ``CHI2_SIGMAS = 5`` of these
standard deviations of the mean of these expectations. The model ignores the correlation of
scatterkit's pixels (one light path reaches several) and the skew of the pixel values, which
widen the spread of the mean ``z^2`` a little: over 8 independent pairs of renders of scene A
its standardised value had a standard deviation of 1.24 +- 0.33 (1.15 and 0.90 for pairs of
scatterkit and of Mitsuba renders of scene B), so 5 model standard deviations are about 4
measured ones.

*Mean relative error.* Two figures: the flux-weighted ``R = sum Y_sk / sum Y_mi - 1`` and the
plain mean over pixels ``MRE = mean(Y_sk / Y_mi) - 1``, from which the known bias of dividing
by a noisy estimate, ``mean((se_mi / Y_mi)^2)``, is subtracted. Their standard errors follow
from the per-pixel errors; each must be below ``4 sigma + MODEL``. ``MODEL = 1e-3`` allows for
what the noise model leaves out: both renderers put the same pixel-averaged radiance in a
pixel (box filter, same pinhole mapping, same analytic spheres and planar rects and boxes), so
no systematic difference is expected; float32 films and ray offsets of 1e-7 of the scene size
change the mean by far less than 1e-4. Measured agreement, light tracing alone
(``direct = "light"``) with 4x the samples of the tests: scene A R = -0.04 % +- 0.04 %,
MRE = -0.06 % +- 0.04 %, mean z^2 = 0.995 (expected 1.014 +- 0.030); scene A's geometry at
max_depth 8: R = -0.03 % +- 0.05 %; scene B (against the particle tracer) R = -0.12 % +-
0.08 %, MRE = -0.17 % +- 0.09 %, mean z^2 = 1.110 (expected 1.035 +- 0.040). With the
tests' samples and direct lighting from the camera side: scene A R = -0.03 % +- 0.05 %,
mean z^2 = 1.061 (expected 1.033 +- 0.031); scene B R = +0.10 % +- 0.13 %, mean z^2 = 1.101
(expected 1.096 +- 0.045).

*Colour.* Every albedo is grey and the source is D65, so every pixel's spectrum is a multiple
of D65: Mitsuba (RGB variant, emitter ``(Y, Y, Y)``) gives R = G = B = Y, and scatterkit
gives ``Y`` times the linear sRGB of its own D65 white, which is (1.0004, 1.0007, 0.9923) for
8 bins over 400-700 nm (the blue deficit: the bins stop at 400 nm where z-bar is still
large). The channel ratios are compared against that white, within the same bounds as Y.
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")

from scatterkit.errors import ScatterkitValueError  # noqa: E402
from scatterkit.render import load_scene, render  # noqa: E402
from scatterkit.render import mitsuba as smi  # noqa: E402

#: Allowance for differences the noise model does not cover (see the module docstring).
MODEL = 1e-3
#: Bound on the mean z^2, in standard deviations of the t model (see the module docstring).
CHI2_SIGMAS = 5.0
#: Renders per comparison and renderer (seeds): Mitsuba's per-pixel standard errors are their
#: spread; scatterkit's are its pooled ``Y_stderr``, checked against their spread.
N_SEEDS = 16
#: Degrees of freedom of scatterkit's pooled ``Y_stderr`` (a lower bound, see _scatterkit).
NU_SK = N_SEEDS * 15

WALLS = """
[material.white]
type = "diffuse"
albedo = 0.7
[material.grey]
type = "diffuse"
albedo = 0.35
[material.dark]
type = "diffuse"
albedo = 0.15

[[object]]
shape = "rect"
material = "white"
center = ["0 cm", "0 cm", "0 cm"]
size = ["{fw} cm", "{fd} cm"]
[[object]]
shape = "rect"
material = "grey"
center = ["0 cm", "{back} cm", "25 cm"]
size = ["{fw} cm", "50 cm"]
normal = [0, -1, 0]
"""

# A: an open box (floor, ceiling, back and left walls), a diffuse sphere and a rotated box.
SCENE_A = """
[render]
width = 64
height = 48
spp = 2048
camera_spp = 16
max_depth = 3
wavelengths = "400nm:700nm:8"
seed = 11

[camera]
position = ["0 cm", "-95 cm", "25 cm"]
look_at = ["0 cm", "0 cm", "22 cm"]
fov_deg = 36.0

[[source]]
position = ["-5 cm", "-2 cm", "40 cm"]
radius = "4 cm"
spectrum = "D65"
radiance = 1.0
""" + WALLS.format(fw=50, fd=40, back=20) + """
[[object]]
shape = "rect"
material = "white"
center = ["0 cm", "0 cm", "50 cm"]
size = ["50 cm", "40 cm"]
normal = [0, 0, -1]
[[object]]
shape = "rect"
material = "dark"
center = ["-25 cm", "0 cm", "25 cm"]
size = ["40 cm", "50 cm"]
normal = [1, 0, 0]
tangent = [0, 1, 0]
[[object]]
shape = "sphere"
material = "white"
center = ["-10 cm", "4 cm", "8 cm"]
radius = "8 cm"
[[object]]
shape = "box"
material = "grey"
center = ["11 cm", "6 cm", "10 cm"]
size = ["10 cm", "14 cm", "20 cm"]
rotate_z_deg = 25.0
"""

# B: a glass sphere and a perfect-mirror sphere on a floor: caustics and refraction.
SCENE_B = """
[render]
width = 48
height = 36
spp = 4096
camera_spp = 16
max_depth = 8
wavelengths = "400nm:700nm:8"
seed = 12

[camera]
position = ["0 cm", "-70 cm", "45 cm"]
look_at = ["0 cm", "0 cm", "5 cm"]
fov_deg = 40.0

[[source]]
position = ["-8 cm", "8 cm", "36 cm"]
radius = "7 cm"
spectrum = "D65"
radiance = 1.0
""" + WALLS.format(fw=70, fd=60, back=30) + """
[material.glass]
type = "dielectric"
ior = 1.5
[material.mirror]
type = "conductor"
material = "perfect"

[[object]]
shape = "sphere"
material = "glass"
center = ["3 cm", "-3 cm", "7 cm"]
radius = "7 cm"
[[object]]
shape = "sphere"
material = "mirror"
center = ["-16 cm", "-6 cm", "5 cm"]
radius = "5 cm"
[[object]]
shape = "box"
material = "grey"
center = ["18 cm", "10 cm", "6 cm"]
size = ["8 cm", "8 cm", "12 cm"]
rotate_z_deg = -30.0
"""


# C: emitters seen through a glass sphere and in a mirror sphere; everything else black.
SCENE_C = """
[render]
width = 48
height = 36
spp = 1
camera_spp = 64
max_depth = {depth}
wavelengths = "400nm:700nm:8"

[camera]
position = ["0 cm", "-40 cm", "10 cm"]
look_at = ["0 cm", "0 cm", "8 cm"]
fov_deg = 40.0

[[source]]
position = ["-6 cm", "40 cm", "14 cm"]
radius = "8 cm"
[[source]]
position = ["25 cm", "-25 cm", "30 cm"]
radius = "4 cm"
radiance = 2.0

[material.black]
type = "diffuse"
albedo = 0.0
[material.glass]
type = "dielectric"
ior = 1.5
[material.mirror]
type = "conductor"
material = "perfect"

[[object]]
shape = "rect"
material = "black"
center = [0, 0, 0]
size = [1, 1]
[[object]]
shape = "sphere"
material = "glass"
center = ["-6 cm", "0 cm", "8 cm"]
radius = "6 cm"
[[object]]
shape = "sphere"
material = "mirror"
center = ["7 cm", "0 cm", "8 cm"]
radius = "5 cm"
"""


def _load(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return load_scene(path)


def _t2_moments(nu):
    """Mean and variance of t^2 for a Student t with nu (> 4) degrees of freedom."""
    mean = nu / (nu - 2.0)
    var = 2.0 * nu**2 * (nu - 1.0) / ((nu - 2.0) ** 2 * (nu - 4.0))
    return mean, var


def _compare(y_sk, se_sk, nu_sk, y_mi, se_mi, nu_mi, keep, relative=True):
    """The statistics of the module docstring over the pixels ``keep`` (without the per-pixel
    relative figures, which need ``Y > 0``, when ``relative`` is false)."""
    y_sk, se_sk, y_mi, se_mi = (np.asarray(a, float)[keep] for a in (y_sk, se_sk, y_mi, se_mi))
    n = y_sk.size
    var = se_sk**2 + se_mi**2
    z2 = (y_sk - y_mi) ** 2 / var
    # Welch-Satterthwaite degrees of freedom, per pixel
    nu = var**2 / (se_sk**4 / nu_sk + se_mi**4 / nu_mi)
    e_z2, v_z2 = _t2_moments(nu)
    ratio = float(y_sk.sum() / y_mi.sum() - 1.0)
    sig_ratio = float(math.sqrt(np.sum(se_sk**2) + (1 + ratio) ** 2 * np.sum(se_mi**2))
                      / y_mi.sum())
    out = {
        "n": n,
        "chi2": float(np.mean(z2)),
        "chi2_expected": float(np.mean(e_z2)),
        "chi2_sigma": float(math.sqrt(np.sum(v_z2)) / n),
        "ratio": ratio,
        "ratio_sigma": sig_ratio,
    }
    if relative:
        rel_sk, rel_mi = se_sk / y_mi, se_mi / y_mi
        out["mre"] = float(np.mean(y_sk / y_mi) - 1.0 - np.mean(rel_mi**2))
        out["mre_sigma"] = float(math.sqrt(np.sum(rel_sk**2 + rel_mi**2)) / n)
        out["noise_sk"] = float(np.median(se_sk / y_sk))
        out["noise_mi"] = float(np.median(rel_mi))
    return out


def _check(st):
    msg = ", ".join(f"{k}={v:.4g}" for k, v in st.items())
    print(msg)  # shown with pytest -s: the measured agreement
    assert st["n"] > 1000, msg
    assert abs(st["chi2"] - st["chi2_expected"]) < CHI2_SIGMAS * st["chi2_sigma"], msg
    assert abs(st["ratio"]) < 4 * st["ratio_sigma"] + MODEL, msg
    assert abs(st["mre"]) < 4 * st["mre_sigma"] + MODEL, msg


def _scatterkit(scene, direct="camera"):
    """N_SEEDS scatterkit renders of ``spp / N_SEEDS`` light paths per pixel each.

    Returns the mean Y, two standard errors of it and the mean linear sRGB. The errors: from
    the renderer, ``sqrt(mean_k Y_stderr_k^2 / N_SEEDS)``, and from the spread of the
    N_SEEDS images. Each render's ``Y_stderr`` comes from at least 16 independent light-path
    slots and 16 camera sub-passes (``camera_spp = 16``), so the pooled estimate has at least
    ``N_SEEDS * 15 = 240`` degrees of freedom (:data:`NU_SK`); the spread has only 15, and at
    128-256 light paths per pixel per render its pixel values are skewed enough to make a
    15-degree t model too optimistic (mean z^2 3 standard deviations above it in scene A with
    light tracing alone), so the comparison uses the renderer's estimate and the spread
    checks it (:func:`_check_stderr`).
    """
    from dataclasses import replace

    st = scene.settings
    assert st.camera_spp >= 16
    ys, rgbs, v_rep = [], [], []
    for k in range(N_SEEDS):
        sc = replace(scene, settings=replace(st, seed=st.seed * 1000 + k))
        ds = render(sc, spp=st.spp / N_SEEDS, direct=direct, progress=False)
        assert ds.attrs["light_paths"] >= 16 * 16384  # >= 16 full slots of 16384 paths
        ys.append(ds["XYZ"].sel(channel="Y").values.astype(np.float64))
        rgbs.append(ds["sRGB_linear"].values.astype(np.float64))
        v_rep.append(ds["Y_stderr"].values.astype(np.float64) ** 2)
    ys = np.array(ys)
    return (ys.mean(axis=0), np.sqrt(np.mean(v_rep, axis=0) / N_SEEDS),
            ys.std(axis=0, ddof=1) / math.sqrt(N_SEEDS), np.mean(rgbs, axis=0))


def _check_stderr(se_rep, se_spread, keep):
    """The renderer's ``Y_stderr`` against the spread over seeds: the ratio of the summed
    variances over the compared pixels. Both sums are unbiased estimates of the same total;
    the spread's has ``N_SEEDS - 1`` degrees of freedom per pixel over more than 1000
    pixels, a relative standard error of about 1.2 %, so 15 % is over 10 standard errors and
    still catches an estimator that misses a part of the noise (e.g. the camera pass)."""
    q = float((se_rep[keep] ** 2).sum() / (se_spread[keep] ** 2).sum())
    print(f"Y_stderr^2 / spread^2 over the compared pixels: {q:.4f}")
    assert 0.85 < q < 1.15, q


def _mitsuba(scene, integrator, spp):
    """Mean and standard error of N_SEEDS Mitsuba renders, and the pixels to compare."""
    loaded = smi.load_mitsuba(scene, variant="scalar_rgb", integrator=integrator)
    imgs = np.array([smi.render_mitsuba(loaded, spp=spp, seed=1000 + s, variant="scalar_rgb")
                     for s in range(N_SEEDS)])
    keep = _lit(scene, loaded, spp)
    return imgs.mean(axis=0), imgs.std(axis=0, ddof=1) / math.sqrt(N_SEEDS), keep


def _lit(scene, loaded, spp):
    """Pixels to compare, chosen on an extra Mitsuba render of its own (seed 1): choosing
    them on the images being compared would favour pixels whose estimate fluctuated upward
    near the threshold and bias the ratios low."""
    keep = smi.primary_hit_mask(scene, samples=8)
    y_sel = smi.luminance(smi.render_mitsuba(loaded, spp=spp, seed=1, variant="scalar_rgb"))
    return keep & (y_sel > 0.05 * np.percentile(y_sel[keep], 99))


def _white(scene):
    """Linear sRGB of scatterkit's D65 source of Y = 1 on the scene's bins."""
    from scatterkit.measurement import xyz_to_srgb
    from scatterkit.render import film

    sm = scene.settings.wavelengths
    return xyz_to_srgb(film.source_bins(sm, "D65", 1.0) @ film.cmf_bins(sm), encode=False)


@pytest.fixture(scope="module")
def scene_a(tmp_path_factory):
    """Scene A and its Mitsuba reference (rendered once for both scatterkit modes)."""
    scene = _load(tmp_path_factory.mktemp("scene_a"), SCENE_A)
    return scene, _mitsuba(scene, "path", 128)


@pytest.mark.slow  # over 10 s on 2 cores
@pytest.mark.parametrize("direct", ["camera", "light"])
def test_diffuse_scene_matches_mitsuba_path_tracer(scene_a, direct):
    """Scene A (64 x 48): Lambertian walls, sphere and rotated box under one spherical source,
    with paths of at most 3 surface vertices (Mitsuba ``max_depth`` 4), against Mitsuba's
    path tracer; scatterkit with direct lighting from the camera side (the default) and with
    light tracing alone. The short paths make the test sensitive to the depth convention: one
    bounce more or less changes the image total by 1.9 % to 6.7 % in this scene, far outside
    the bound. scatterkit: 16 seeds x 128 light paths per pixel (16 camera rays per pixel);
    Mitsuba: 16 x 128 samples per pixel. Bounds and their origin: module docstring."""
    scene, (rgb_mi, rgb_se, keep) = scene_a
    y_sk, se_sk, se_spread, rgb_sk = _scatterkit(scene, direct)
    y_mi, se_mi = smi.luminance(rgb_mi), smi.luminance(rgb_se)  # R = G = B here
    np.testing.assert_allclose(rgb_mi[..., 0], rgb_mi[..., 2], rtol=1e-5, atol=1e-7)
    st = _compare(y_sk, se_sk, NU_SK, y_mi, se_mi, N_SEEDS - 1, keep)
    _check(st)
    _check_stderr(se_sk, se_spread, keep)
    # colour: each channel is Y times the sRGB of scatterkit's own D65 white
    white = _white(scene)
    assert np.all(np.abs(white - 1.0) < 0.01) and white[2] < 0.995
    for c in range(3):
        r_c = rgb_sk[..., c][keep].sum() / rgb_mi[..., c][keep].sum() - 1.0
        assert abs(r_c - (white[c] * (1 + st["ratio"]) - 1.0)) < 1e-5
        assert abs(r_c - (white[c] - 1.0)) < 4 * st["ratio_sigma"] + MODEL


@pytest.mark.slow  # over 10 s on 2 cores
def test_caustic_scene_matches_mitsuba_particle_tracer(tmp_path):
    """Scene B (48 x 36): a glass sphere (n = 1.5) and a perfect-mirror sphere on a diffuse
    floor, full depth (8 surface vertices, Mitsuba ``max_depth`` 9): the floor is lit through
    the glass (refraction caustic) and by the mirror. Compared with Mitsuba's particle tracer
    (``ptracer``), an independent implementation of the same light-tracing estimator, whose
    noise is as well behaved as scatterkit's. Mitsuba's path tracer is not used per pixel
    here: light reaching the floor through the glass is found only when a BSDF sample happens
    to hit the source through the sphere, so at affordable sample counts its pixel values are
    heavy-tailed; measured on this scene, 16 x 64 path-traced samples against 16 x 1024 gave
    mean z^2 = 1.83 and mean z = -0.51 (the typical render misses the rare bright paths), so
    its standard errors do not describe its errors. The path tracer with 16 x 1024 samples
    agrees with the particle tracer to 0.03 % in the image total.
    scatterkit (direct lighting from the camera side): 16 seeds x 256 light paths per pixel;
    Mitsuba: 16 x 256 light paths per pixel. Bounds and their origin: module docstring."""
    scene = _load(tmp_path, SCENE_B)
    y_sk, se_sk, se_spread, _ = _scatterkit(scene)
    rgb_mi, rgb_se, keep = _mitsuba(scene, "ptracer", 256)
    y_mi, se_mi = smi.luminance(rgb_mi), smi.luminance(rgb_se)
    # the pixels left out are the two spheres and the source (about 10 % of the image)
    assert 0.8 * keep.size < smi.primary_hit_mask(scene, samples=8).sum() < keep.size
    st = _compare(y_sk, se_sk, NU_SK, y_mi, se_mi, N_SEEDS - 1, keep)
    _check(st)
    _check_stderr(se_sk, se_spread, keep)


def test_source_radiance_and_d65_normalisation(tmp_path):
    """A source seen directly has Y = its ``radiance`` in Mitsuba as in scatterkit: exactly
    (1, 1, 1) x Y in the RGB variant, and within 4 standard errors of the wavelength-sampling
    noise (over the 8 x 8 pixels inside the disk) in the spectral variant, whose ``d65``
    plugin is normalised to Y = 1."""
    text = """
    [render]
    width = 12
    height = 12
    spp = 1
    max_depth = 1
    [camera]
    position = [0, -0.3, 0]
    look_at = [0, 0, 0]
    fov_deg = 5
    [[source]]
    position = [0, 0, 0]
    radius = 0.1
    radiance = 2.5
    [material.w]
    type = "diffuse"
    [[object]]
    shape = "rect"
    center = [0, 0, -0.5]
    size = [0.1, 0.1]
    material = "w"
    """
    scene = _load(tmp_path, text)
    img = smi.render_mitsuba(scene, spp=4, seed=0, variant="scalar_rgb")
    np.testing.assert_allclose(img, 2.5, rtol=1e-6)
    img = smi.render_mitsuba(scene, spp=512, seed=0, variant="scalar_spectral")
    y = smi.luminance(img[2:-2, 2:-2]).ravel()
    assert abs(y.mean() - 2.5) < 4 * y.std(ddof=1) / math.sqrt(y.size)
    ds = render(scene, progress=False)
    np.testing.assert_allclose(ds["XYZ"].sel(channel="Y").values, 2.5, rtol=1e-9)


def test_dict_geometry_matches_scatterkit_triangles():
    """The ``to_world`` maps of rect and box send Mitsuba's reference shapes onto the corners
    of :func:`rect_triangles` and :func:`box_triangles`."""
    from scatterkit.render import geometry as geo

    c, size = np.array([0.1, -0.2, 0.3]), (0.4, 0.15)
    n, t = np.array([0.3, -0.5, 0.8]), np.array([1.0, 0.2, 0.0])
    m = smi.rect_matrix(c, size, n, t)
    local = np.array([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1], [-1, 1, 0, 1]], float)
    world = (local @ m.T)[:, :3]
    verts, _ = geo.rect_triangles(c, size, n, t)
    np.testing.assert_allclose(world[[0, 1, 2]], verts[0], atol=1e-12)
    np.testing.assert_allclose(world[[0, 2, 3]], verts[1], atol=1e-12)
    # Mitsuba's rectangle faces +z locally: the map keeps the normal
    np.testing.assert_allclose(m[:3, 2], n / np.linalg.norm(n), atol=1e-12)

    bsize, rot = (0.3, 0.1, 0.2), math.radians(33.0)
    m = smi.box_matrix(c, bsize, rot)
    bits = np.arange(8)
    cube = np.stack([bits & 1, (bits >> 1) & 1, (bits >> 2) & 1], axis=1) * 2.0 - 1.0
    world = (np.c_[cube, np.ones(8)] @ m.T)[:, :3]
    verts, _ = geo.box_triangles(c, bsize, rot)
    ref = np.unique(verts.reshape(-1, 3).round(12), axis=0)
    np.testing.assert_allclose(np.unique(world.round(12), axis=0), ref, atol=1e-12)

    m = smi.mesh_matrix(2.0, (0.1, 0.2, 0.3), rot)
    p = np.array([0.05, -0.02, 0.01])
    expect = (2.0 * p) @ np.array([[math.cos(rot), -math.sin(rot), 0],
                                   [math.sin(rot), math.cos(rot), 0], [0, 0, 1]]).T + [.1, .2, .3]
    np.testing.assert_allclose((np.r_[p, 1.0] @ m.T)[:3], expect, atol=1e-12)


@pytest.mark.parametrize("suffix", ["obj", "stl"])
def test_mesh_placement_matches_load_mesh(tmp_path, suffix):
    """A mesh (OBJ as given, STL converted to PLY) is placed by Mitsuba where
    :func:`load_mesh` puts it: same bounding box after scale, rotation and translation."""
    import trimesh

    from scatterkit.render import geometry as geo

    ico = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
    ico.apply_scale([1.0, 0.5, 0.25])
    ico.apply_translation([0.5, 0.2, 1.0])
    ico.export(tmp_path / f"ico.{suffix}")
    text = SCENE_A.split("[[object]]")[0] + f"""
    [[object]]
    shape = "mesh"
    material = "white"
    file = "ico.{suffix}"
    scale = 0.08
    translate = ["-10 cm", "4 cm", "0 cm"]
    rotate_z_deg = 40
    """
    scene = _load(tmp_path, textwrap.dedent(text), "mesh.toml")
    obj = scene.objects[0]
    verts, _ = geo.load_mesh(obj.file, scale=obj.scale, translate=obj.translate,
                             rotate_z_rad=obj.rotate_z_rad)
    d = smi.to_mitsuba_dict(scene)
    assert d["object_1"]["type"] == ("obj" if suffix == "obj" else "ply")
    shape = mi.load_dict({k: v for k, v in d["object_1"].items() if k != "bsdf"})
    bbox = shape.bbox()
    pts = verts.reshape(-1, 3)
    np.testing.assert_allclose(np.array(bbox.min), pts.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(np.array(bbox.max), pts.max(axis=0), atol=1e-6)


def test_dict_materials_camera_and_refusals(tmp_path):
    """Materials, sources, camera and depth map as documented; diffractive materials and
    media are refused."""
    text = SCENE_B.replace('material = "perfect"', 'material = "aluminium"')
    scene = _load(tmp_path, text)
    d = smi.to_mitsuba_dict(scene)
    assert d["integrator"] == {"type": "path", "max_depth": 9, "hide_emitters": False}
    sensor = d["sensor"]
    assert sensor["fov_axis"] == "x" and sensor["fov"] == 40.0
    assert sensor["film"]["rfilter"] == {"type": "box"}
    assert (sensor["film"]["width"], sensor["film"]["height"]) == (48, 36)
    assert d["bsdf_white"]["type"] == "twosided"
    assert d["bsdf_white"]["bsdf"] == {"type": "diffuse", "reflectance": 0.7}
    assert d["bsdf_glass"] == {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0,
                               "id": "bsdf_glass"}
    al = d["bsdf_mirror"]["bsdf"]
    from scatterkit.materials import Material

    idx = complex(Material.resolve("aluminium").index(550e-9))
    assert al["type"] == "conductor"
    assert math.isclose(al["eta"], idx.real) and math.isclose(al["k"], idx.imag)
    src = d["source_1"]
    assert src["type"] == "sphere" and math.isclose(src["radius"], 0.07)
    assert src["emitter"]["radiance"] == {"type": "rgb", "value": [1.0, 1.0, 1.0]}
    assert src["bsdf"]["reflectance"] == 0.0  # scatterkit's sources absorb
    assert smi.to_mitsuba_dict(scene, max_depth=3, spp=7)["integrator"]["max_depth"] == 3
    ds = smi.to_mitsuba_dict(scene, variant="scalar_spectral")
    assert ds["source_1"]["emitter"]["radiance"] == {"type": "d65", "scale": 1.0}
    assert ds["bsdf_mirror"]["bsdf"]["eta"]["type"] == "irregular"
    perfect = smi.to_mitsuba_dict(_load(tmp_path, SCENE_B, "b.toml"))["bsdf_mirror"]["bsdf"]
    assert perfect == {"type": "conductor", "material": "none"}
    mi.set_variant("scalar_rgb")

    medium = SCENE_B.replace('ior = 1.5', 'ior = 1.5\nmedium = "milk"') + """
    [medium.milk]
    type = "rayleigh"
    sigma_s_per_m = 5.0
    """
    with pytest.raises(ScatterkitValueError, match="media"):
        smi.to_mitsuba_dict(_load(tmp_path, textwrap.dedent(medium), "m.toml"))
    sc = _load(tmp_path, SCENE_B, "c.toml")
    from dataclasses import replace

    from scatterkit.render.scene import DiffractiveSpec

    mats = dict(sc.materials)
    mats["grey"] = DiffractiveSpec("grey", (), "isotropic", "geometric", None, None, None,
                                   "perfect")
    with pytest.raises(ScatterkitValueError, match="diffractive"):
        smi.to_mitsuba_dict(replace(sc, materials=mats))


def _camera_pass_images(scene, n):
    """scatterkit images of a scene with black diffuse surfaces (only the camera pass adds
    light) for seeds 0 .. n-1."""
    from dataclasses import replace

    return np.array([
        render(replace(scene, settings=replace(scene.settings, seed=s)),
               progress=False)["XYZ"].sel(channel="Y").values for s in range(n)])


@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_emitters_through_glass_and_mirror_match_mitsuba(tmp_path):
    """Scene C (48 x 36): two sources seen directly, through a glass sphere (n = 1.5: two
    refractions, internal reflections) and in a mirror sphere; the diffuse floor is black,
    so only scatterkit's camera pass contributes and Mitsuba's path tracer renders the same
    paths (camera - smooth vertices - emitter). Compared over the pixels that see a sphere
    or a source. scatterkit: 16 seeds x 64 camera rays per pixel (per-pixel spread over the
    seeds, 15 degrees of freedom); Mitsuba: 16 x 64 samples per pixel. Pixels without noise in
    either image (a source seen directly or in the mirror, wholly inside) must agree to float32
    rounding; the others enter the chi^2 and the flux-weighted relative error of the module
    docstring. At max_depth 8 the paths that scatterkit's camera pass leaves out (see
    :func:`test_camera_pass_counts_smooth_vertices_like_light_paths`) carry less than 1e-5 of
    the light."""
    scene = _load(tmp_path, SCENE_C.format(depth=8))
    ys = _camera_pass_images(scene, N_SEEDS)
    y_sk, se_sk = ys.mean(axis=0), ys.std(axis=0, ddof=1) / math.sqrt(N_SEEDS)
    loaded = smi.load_mitsuba(scene, variant="scalar_rgb")
    imgs = np.array([smi.render_mitsuba(loaded, spp=64, seed=1000 + s, variant="scalar_rgb")
                     for s in range(N_SEEDS)])
    y_mi = smi.luminance(imgs.mean(axis=0))
    se_mi = smi.luminance(imgs.std(axis=0, ddof=1)) / math.sqrt(N_SEEDS)
    smooth = ~smi.primary_hit_mask(scene, samples=8)
    exact = smooth & (se_sk == 0) & (se_mi == 0)
    assert exact.sum() > 20
    np.testing.assert_allclose(y_sk[exact], y_mi[exact], rtol=1e-5)
    noisy = smooth & ~exact
    st = _compare(y_sk, se_sk, N_SEEDS - 1, y_mi, se_mi, N_SEEDS - 1, noisy, relative=False)
    msg = ", ".join(f"{k}={v:.4g}" for k, v in st.items())
    print(msg)
    assert st["n"] > 100, msg
    assert abs(st["chi2"] - st["chi2_expected"]) < CHI2_SIGMAS * st["chi2_sigma"], msg
    assert abs(st["ratio"]) < 4 * st["ratio_sigma"] + MODEL, msg


def test_camera_pass_counts_smooth_vertices_like_light_paths(tmp_path):
    """``max_depth`` counts surface vertices. A light path may have ``max_depth`` of them
    (Mitsuba ``max_depth + 1``), so the source seen through the glass sphere (camera, two
    refractions, source: 2 vertices) should appear at max_depth 2, as in Mitsuba with
    max_depth 3. scatterkit's camera pass stops one vertex earlier: at max_depth 2 its image
    matches Mitsuba's max_depth 2, and the image through the glass is missing."""
    scene = _load(tmp_path, SCENE_C.format(depth=2))
    y_sk = _camera_pass_images(scene, 1)[0]
    y_mi = smi.luminance(smi.render_mitsuba(scene, spp=64, seed=0, variant="scalar_rgb"))
    smooth = ~smi.primary_hit_mask(scene, samples=8)
    # more than a third of the light of the smooth pixels comes through the glass
    assert y_sk[smooth].sum() > 0.9 * y_mi[smooth].sum()


MIRROR_ROOM = """
[render]
width = 64
height = 48
spp = 1536
camera_spp = 16
max_depth = 4
wavelengths = "400nm:700nm:8"
seed = 7
[camera]
position = [0.0, -0.3, 0.1]
look_at = [0.0, 0.15, 0.1]
fov_deg = 50
[[source]]
position = [0.1, -0.1, 0.15]
radius = "1.5 cm"
radiance = 5.0
[material.white]
type = "diffuse"
albedo = 0.8
[material.mirror]
type = "conductor"
material = "perfect"
[[object]]
shape = "rect"
center = [0, 0, 0]
size = [1.0, 1.0]
material = "white"
[[object]]
shape = "rect"
center = [0, 0, 0.2]
size = [1.0, 1.0]
normal = [0, 0, -1]
material = "white"
[[object]]
shape = "rect"
center = [0, 0.15, 0.1]
size = [0.24, 0.18]
normal = [0, -1, 0]
material = "mirror"
"""


@pytest.mark.slow  # ~40 CPU-s (both renderers)
def test_diffuse_room_seen_in_a_mirror_matches_mitsuba(tmp_path):
    """A white floor and ceiling (albedo 0.8) seen in a perfect mirror: light tracing cannot
    connect a diffuse vertex to the camera through the mirror, so these pixels come from the
    camera-side path tracing behind smooth surfaces (direct light sampled at every diffuse
    vertex, interreflections by cosine bounces) and, for the light that reached the room
    through the mirror too (the source's reflection lighting the floor), from photon merging.
    Compared over the pixels that see the mirror (not the source, not the room directly)
    against Mitsuba's path tracer.

    Only the means are compared (the flux ratio and the mean relative error, each within 4
    sigma + MODEL, module docstring), not the per-pixel chi^2: both renderers reach the floor
    lit by the source's reflection in the mirror (diffuse -> mirror -> source) only when a
    cosine bounce happens to hit the source's image, so their per-pixel estimates are skewed
    (most renders low, a few high; measured mean z^2 1.3-1.4 with the deviations mostly
    negative and scattered without pattern), which a Gaussian chi^2 does not describe.
    """
    scene = _load(tmp_path, MIRROR_ROOM)
    y_sk, se_sk, _se_spread, _rgb = _scatterkit(scene)
    rgb_mi, rgb_se, _keep = _mitsuba(scene, "path", 1536 // N_SEEDS)
    y_mi, se_mi = smi.luminance(rgb_mi), smi.luminance(rgb_se)
    keep = ~smi.primary_hit_mask(scene, samples=8) & (y_mi < 2.0) & (y_mi > 0.0)
    st = _compare(y_sk, se_sk, NU_SK, y_mi, se_mi, N_SEEDS - 1, keep)
    print(st)
    assert st["n"] > 300, st
    assert abs(st["ratio"]) < 4 * st["ratio_sigma"] + MODEL, st
    assert abs(st["mre"]) < 4 * st["mre_sigma"] + MODEL, st


# -- media --------------------------------------------------------------------------------------
SCENE_M = """
[render]
width = 32
height = 24
spp = {spp}
camera_spp = 32
max_depth = 48
wavelengths = "400nm:700nm:8"
seed = 3
[camera]
position = ["0 cm", "-40 cm", "14 cm"]
look_at = ["0 cm", "0 cm", "7 cm"]
fov_deg = 30
[[source]]
position = ["1 cm", "0 cm", "7.5 cm"]
radius = "1.2 cm"
radiance = 5.0
[material.floor]
type = "diffuse"
albedo = 0.6
[material.back]
type = "diffuse"
albedo = 0.4
[material.glass]
type = "dielectric"
ior = 1.5
medium = "fog"
[medium.fog]
type = "homogeneous"
phase = "{phase}"
sigma_s_per_m = 45.0
sigma_a_per_m = 5.0
[[object]]
shape = "rect"
material = "floor"
center = ["0 cm", "0 cm", "0 cm"]
size = ["60 cm", "60 cm"]
[[object]]
shape = "rect"
material = "back"
center = ["0 cm", "25 cm", "25 cm"]
size = ["60 cm", "50 cm"]
normal = [0, -1, 0]
[[object]]
shape = "sphere"
material = "glass"
center = ["0 cm", "0 cm", "7 cm"]
radius = "6 cm"
"""


@pytest.mark.slow
@pytest.mark.parametrize("phase", ["rayleigh", "isotropic"])
def test_medium_in_glass_with_a_source_inside_matches_mitsuba_volpath(tmp_path, phase):
    """Scene M (32 x 24): a glass sphere (n = 1.5, radius 6 cm) filled with a homogeneous
    medium (sigma_s = 45 /m, sigma_a = 5 /m: optical depth 3 along the diameter) with the
    Rayleigh or the isotropic phase function, a source of radius 1.2 cm inside it, on a diffuse
    floor before a back wall; against Mitsuba 3's volumetric path tracer (``volpath``, the
    medium as the sphere's interior and the source's exterior, unbounded depth; scatterkit's
    48 surface vertices leave out less than 1e-6 of the light). Every lit pixel is compared
    (the glowing sphere, seen through its glass: next-event estimation inside the medium; the
    floor and wall it lights: light tracing; its internal reflections: merging), by the chi^2
    and the mean relative errors of the module docstring. scatterkit: 16 seeds x 512 light
    paths and 32 camera paths per pixel; Mitsuba: 16 x 128 samples per pixel."""
    scene = _load(tmp_path, SCENE_M.format(spp=16 * 512, phase=phase))
    y_sk, se_sk, se_spread, _ = _scatterkit(scene)
    loaded = smi.load_mitsuba(scene, variant="scalar_rgb", integrator="volpath")
    imgs = np.array([smi.render_mitsuba(loaded, spp=128, seed=1000 + s, variant="scalar_rgb")
                     for s in range(N_SEEDS)])
    y_mi = smi.luminance(imgs.mean(axis=0))
    se_mi = smi.luminance(imgs.std(axis=0, ddof=1)) / math.sqrt(N_SEEDS)
    # the pixels compared are chosen on a render of their own (see _lit)
    y_sel = smi.luminance(smi.render_mitsuba(loaded, spp=128, seed=1, variant="scalar_rgb"))
    keep = y_sel > 0.05 * np.percentile(y_sel, 99)
    st = _compare(y_sk, se_sk, NU_SK, y_mi, se_mi, N_SEEDS - 1, keep)
    msg = ", ".join(f"{k}={v:.4g}" for k, v in st.items())
    print(msg)
    assert st["n"] > 300, msg
    assert abs(st["chi2"] - st["chi2_expected"]) < CHI2_SIGMAS * st["chi2_sigma"], msg
    assert abs(st["ratio"]) < 4 * st["ratio_sigma"] + MODEL, msg
    assert abs(st["mre"]) < 4 * st["mre_sigma"] + MODEL, msg
    _check_stderr(se_sk, se_spread, keep)
