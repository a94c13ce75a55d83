"""Wave effects in rendered images: source coherence and scattering media change the contrast of
the diffraction pattern a grating bar reflects (scatterkit.render, ``mode = "wave"``).

The scene
---------
A metal bar (a 12 cm x 2 cm rect, map x axis along its length) carries a sinusoidal grating
(period :math:`\\Lambda` = 3.2 um, amplitude 100 nm, grooves across the bar) tabulated by
:func:`scatterkit.tables.brdf_table` over five incidences and source ratios
:math:`\\rho/s` from 1e-3 to 0.3, at one wavelength (550 nm, so the orders do not disperse into
overlapping rainbows). A spherical source 15 cm from the bar centre at 45 deg and a camera at the
mirror position see, along the bar, the grating equation swept through the orders: the bar
point at :math:`x` sends light to the camera in the direction whose offset from the mirror
direction is :math:`\\Delta(x) = u_i(x) + u_o(x)` (direction cosines along the bar, from the
source and from the camera), which runs from about +0.43 to -0.44 over the bar. Order
:math:`m` is bright where :math:`\\Delta = m\\lambda/\\Lambda = 0.172\\,m`: the image shows
bands across the bar, the first and second orders on either side of the mirror point.

Why the pattern needs coherence
-------------------------------
A source of angular radius :math:`\\rho/s` illuminates the grating with light whose transverse
coherence length is :math:`\\ell_c \\approx \\lambda s/\\rho` (van Cittert-Zernike). The
orders are separated by :math:`\\lambda/\\Lambda` in direction cosines and each is smeared by
the source kernel of radius :math:`\\rho/s`; equivalently the pattern survives while the
coherence length spans several periods, :math:`\\ell_c \\gg \\Lambda`, i.e.
:math:`\\rho/s \\ll \\lambda/\\Lambda = 0.17`. The small source here has :math:`\\rho/s
\\approx 1\\text{-}1.8 \\times 10^{-3}` (:math:`\\ell_c` ~ 0.3-0.55 mm, a hundred periods and
more): sharp orders. The large one has :math:`\\rho/s \\approx 0.17\\text{-}0.3`
(:math:`\\ell_c` ~ 1.8-3.2 um, at most one period): the orders merge into one smooth lobe
(Steinberg & Yan 2021, Fig. 8). A scattering
medium between the source and the bar makes every scattering event a new, independent
source; the scattered light comes from the whole illuminated volume, centimetres wide, so its
coherence length is again of order :math:`\\Lambda` and its contribution is smooth
(Steinberg & Yan 2021, Fig. 1); the renderer makes every scattering point a new point source,
seen from the bar in its own direction (docs/render.md, "The coherence model"). A smooth
dielectric refracts the light without destroying its coherence (it maps the source to a
virtual one of the same size), so clear glass keeps the pattern.

The contrast measure
--------------------
The band profile :math:`P` is the sum of the luminance Y over each image row (a row is a line
across the bar, at fixed :math:`x`): summing across the bar makes it independent of how far
the light spreads across the grooves, where the source kernel also widens the reflection.
Rows with :math:`0.09 \\le |\\Delta| \\le 0.40` are used: outside the direct glint (the
coherent specular peak, which the renderer carries as a delta through its camera pass, whose
noise is not in ``Y_stderr``, and the blanked table cells around it) and inside the bar. On
each side of the glint a quadratic in :math:`\\Delta` is fitted and removed (the projector
:math:`R`); the contrast is the rms of the remaining pattern relative to the mean,

.. math::

    C = \\frac{1}{\\bar P}\\sqrt{\\frac{|R P|^2 - \\sum_i R_{ii}\\,\\sigma_i^2}{n - 6}},

where :math:`\\sigma_i^2` is the Monte Carlo variance of :math:`P_i` (the sum of the squared
``Y_stderr`` of the row): the expected noise contribution to :math:`|RP|^2` is exactly
:math:`\\operatorname{tr}(R\\Sigma) = \\sum R_{ii}\\sigma_i^2`, so :math:`C` estimates the
contrast of the noise-free image. Removing the smooth envelope keeps what is left of the orders
and discards the overall slope of a broad lobe (which depends on where its centre is, not on
the coherence). Each case is rendered with two seeds; its uncertainty (the standard error of
their mean) is the larger of half their difference and half the two propagated Monte Carlo
errors combined (:func:`_contrast`). The two estimates agree: over five seeds the contrasts
scatter by about their propagated errors (small source 1.22-1.30, +-0.08 each).

Not tested: the geometric mode. Its image under the small source has structure too (the
caustics at the largest slopes of the sinusoid, C ~ 0.5 here), which the large source's angular
size blurs away (C ~ 0.1) just as it blurs the wave-mode orders: in this far-field model the
loss of coherence under a large source *is* the incoherent sum over its points, i.e. the
geometric blur of the point-source pattern, so "no dependence beyond the geometric blur" would
need a blur model of the image and is not a clean statement for one comparison.

Cost: one 64 x 64 table (~4 s) and 10 renders of 1.8-3.6 M light paths: ~17 s on 2 idle cores.
"""

from __future__ import annotations

import math
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

from scatterkit import synth, tables
from scatterkit.errors import SamplingWarning
from scatterkit.render import load_scene, render

WAVELENGTH = "550nm"
PERIOD_M = 3.2e-6
THETAS_DEG = [10.0, 25.0, 40.0, 55.0, 70.0]   # the bar sees 23-57 deg from the source
RATIOS = [1e-3, 0.01, 0.1, 0.3]
RESOLUTION = 64
SRC = (-0.106, 0.0, 0.106)                 # 15 cm from the bar centre, 45 deg
CAM = (0.106, 0.0, 0.106)                  # the mirror position
BAR = (0.12, 0.02)                         # length along x (map x) and width, m
R_SMALL = 2e-4                             # rho/s = 1.0e-3 .. 1.8e-3 over the bar
R_LARGE = 0.035                            # rho/s = 0.17 .. 0.30 over the bar
W, H = 32, 96
FOV_DEG = 20.0
LIGHT_PATHS = 1_800_000                    # per render (28 batches for Y_stderr)
D_LO, D_HI = 0.09, 0.40                    # |Delta| range of the analysed rows

SCENE = """
[render]
width = {w}
height = {h}
spp = {spp}
camera_spp = 4
max_depth = {depth}
wavelengths = "{wl}"
seed = {seed}

[camera]
position = {cam}
look_at = [0.0, 0.0, 0.0]
up = [0, 0, 1]
fov_deg = {fov}

[[source]]
position = {src}
radius = {radius}
radiance = {radiance}

[material.grating]
type = "diffractive"
tables = ["grating.nc"]
symmetry = "mirror"
mode = "wave"

[[object]]
shape = "rect"
center = [0.0, 0.0, 0.0]
size = [{bar_l}, {bar_w}]
tangent = [1, 0, 0]
material = "grating"
"""

# A water-like layer (n = 1.33) under the source: 20 x 40 x 3 cm, its top 1.6 cm below the
# source centre. Every straight line from the source to the bar crosses it (through the top and
# the bottom face, which are parallel, so it neither focuses nor deviates the light), and no
# camera ray to the bar touches it.
SLAB = """
[material.water]
type = "dielectric"
ior = 1.33
medium = "milk"

[medium.milk]
type = "rayleigh"
sigma_s_per_m = {sigma}

[[object]]
shape = "box"
center = [-0.1, 0.0, 0.075]
size = [0.2, 0.4, 0.03]
material = "water"
"""


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    """The folder with the grating's table, made once (about 4 s)."""
    d = tmp_path_factory.mktemp("wave")
    # 64 x 64 at 0.25 um: a 16 um patch, five periods; the Hann-windowed orders are ~2 cells
    # wide at resolution 64, so the grid resolves each order (the table's grid sums equal its
    # albedo) and the orders, 5.5 cells apart, are well separated
    hm = synth.sinusoidal_grating(64, 0.25e-6, PERIOD_M, 100e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SamplingWarning)
        tables.brdf_table(hm, d / "grating.nc", theta_i_rad=np.radians(THETAS_DEG),
                          source_ratio=RATIOS, wavelengths=WAVELENGTH, resolution=RESOLUTION,
                          workers=0)
    return d


def _vec(v) -> str:
    return "[" + ", ".join(f"{float(x):.6g}" for x in v) + "]"


def _scene(d: Path, name: str, *, radius: float, seed: int, extra: str = "", depth: int = 4,
           paths: int = LIGHT_PATHS):
    """The bar scene (module docstring) under a source of this radius, at equal flux: the
    radiance scales as 1/radius^2 (the flux is 4 pi^2 R^2 L)."""
    text = SCENE.format(w=W, h=H, spp=max(1, round(paths / (W * H))), depth=depth,
                        wl=WAVELENGTH, seed=seed, cam=_vec(CAM), fov=FOV_DEG, src=_vec(SRC),
                        radius=radius, radiance=(R_LARGE / radius) ** 2,
                        bar_l=BAR[0], bar_w=BAR[1])
    path = d / f"{name}.toml"
    path.write_text(textwrap.dedent(text) + textwrap.dedent(extra))
    return load_scene(path)


def _row_offsets(scene) -> np.ndarray:
    """Delta = u_i + u_o (along the bar) at the point seen through the centre of each row."""
    cam = scene.camera
    pos = np.asarray(cam.position, float)
    fwd = np.asarray(cam.look_at, float) - pos
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(cam.up, float))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    th = math.tan(math.radians(cam.fov_deg) / 2) * H / W
    ys = (1 - 2 * (np.arange(H) + 0.5) / H) * th
    d = fwd + ys[:, None] * up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    p = pos - (pos[2] / d[:, 2])[:, None] * d
    src = np.asarray(SRC, float)
    vi = src - p
    vo = pos - p
    return vi[:, 0] / np.linalg.norm(vi, axis=1) + vo[:, 0] / np.linalg.norm(vo, axis=1)


def _contrast(ds, delta: np.ndarray) -> tuple[float, float]:
    """Noise-corrected, envelope-free contrast of the band profile and its Monte Carlo error.

    See the module docstring. The error propagates Gaussian noise of variance sigma_i^2 in
    P_i: Var|RP|^2 = 4 r^T Sigma r + 2 tr((R Sigma)^2) with r = RP, and the mean's error.
    """
    y = ds["XYZ"].sel(channel="Y").values.astype(np.float64)
    se = ds["Y_stderr"].values.astype(np.float64)
    assert np.all(np.isfinite(y)) and np.all(np.isfinite(se))
    prof = y.sum(axis=1)
    var = (se**2).sum(axis=1)
    blocks, res, rdiag, sig = [], [], [], []
    for side in (1.0, -1.0):
        m = (side * delta >= D_LO) & (side * delta <= D_HI)
        x = delta[m]
        a = np.stack([np.ones_like(x), x, x * x], axis=1)
        r_mat = np.eye(x.size) - a @ np.linalg.pinv(a)
        blocks.append(r_mat)
        res.append(r_mat @ prof[m])
        rdiag.append(np.diag(r_mat))
        sig.append(var[m])
    r = np.concatenate(res)
    v = np.concatenate(sig)
    n = r.size
    dof = n - 6
    mean = float(np.concatenate([prof[(s * delta >= D_LO) & (s * delta <= D_HI)]
                                 for s in (1.0, -1.0)]).mean())
    q = (float(r @ r) - float(np.concatenate(rdiag) @ v)) / dof
    c = math.sqrt(max(q, 0.0)) / mean
    # Monte Carlo error of q and of the mean
    tr2 = 0.0
    i0 = 0
    for r_mat in blocks:
        k = r_mat.shape[0]
        rs = r_mat * v[i0:i0 + k][None, :]
        tr2 += float(np.sum(rs * rs.T))
        i0 += k
    dq = math.sqrt(4.0 * float(r * r @ v) + 2.0 * tr2) / dof
    dmean = math.sqrt(float(v.sum())) / n
    # half the range of sqrt over q +- dq: finite also where q is near 0
    dc_q = (math.sqrt(max(q + dq, 0.0)) - math.sqrt(max(q - dq, 0.0))) / (2.0 * mean)
    return c, math.hypot(dc_q, c * dmean / mean)


def _measure(d: Path, name: str, **kw) -> tuple[float, float, dict]:
    """Contrast over two seeds: mean, uncertainty (max of the seed spread and the propagated
    error), and details for the report."""
    cs, dcs, totals = [], [], []
    for seed in (11, 12):
        scene = _scene(d, f"{name}_{seed}", seed=seed, **kw)
        ds = render(scene, progress=False)
        c, dc = _contrast(ds, _row_offsets(scene))
        cs.append(c)
        dcs.append(dc)
        totals.append(float(ds["XYZ"].sel(channel="Y").values.sum()))
    mean = 0.5 * (cs[0] + cs[1])
    sigma = max(0.5 * abs(cs[0] - cs[1]), 0.5 * math.hypot(*dcs))
    info = {"seeds": cs, "propagated": dcs, "Y_total": totals}
    print(f"{name}: C = {mean:.3f} +- {sigma:.3f}  {info}")
    return mean, sigma, info




@pytest.fixture(scope="module")
def direct_small(assets):
    """The small source lighting the bar directly: the reference of every comparison."""
    return _measure(assets, "small", radius=R_SMALL)


@pytest.mark.slow  # over 10 s on 2 cores
def test_smallest_source_gives_higher_contrast_than_largest(assets, direct_small):
    """Steinberg & Yan 2021, Fig. 8: the same grating under a small and a large source of the
    same flux.

    Under the small source (:math:`\\rho/s \\approx 10^{-3}`, coherence length ~0.3-0.55 mm,
    a hundred grating periods and more) the table's orders are sharp (width ~0.035 in direction
    cosines, set by the 16 um patch) and 0.172 apart, so the profile has dark valleys between
    bright bands. Under the large one (:math:`\\rho/s` = 0.17-0.30, coherence length about one
    period) each order is smeared over a disk of radius :math:`\\rho/s`, wider than the order
    spacing, and what is left after removing the smooth envelope is a small ripple. Measured
    (two seeds each, 1.8 M paths): C = 1.27 +- 0.03 against 0.24 +- 0.01; the test asks for a
    difference of at least 5 combined standard errors and a ratio of at least 3 (the physics
    predicts a factor ~6 here; a ratio near 1 would mean the lookup ignores the source size).
    """
    c_s, sd_s, info_s = direct_small
    c_l, sd_l, info_l = _measure(assets, "large", radius=R_LARGE)
    assert c_s - c_l > 5.0 * math.hypot(sd_s, sd_l), (c_s, sd_s, c_l, sd_l)
    assert c_s > 3.0 * c_l, (c_s, c_l)
    # the contrast measure is not a noise artefact: the noise-free estimates of two seeds
    # agree within their propagated errors (both cases, 4 sigma)
    for info in (info_s, info_l):
        a, b = info["seeds"]
        assert abs(a - b) < 4.0 * math.hypot(*info["propagated"]), info


@pytest.mark.slow  # ~130 CPU-s (two layers at max_depth 64, twice the paths for the milky one)
def test_scattering_medium_lowers_contrast_and_clear_glass_keeps_it(assets, direct_small):
    """Steinberg & Yan 2021, Fig. 1: the small source seen through a water layer, clear and
    milky (Rayleigh scattering, :math:`\\sigma_s` = 60 /m at 550 nm).

    A flat layer rather than a sphere: a sphere in front of the source is a ball lens that
    changes the illumination of the bar, so the clear-glass control would no longer compare
    like with like (a sphere around the source is tested below).

    Clear (:math:`\\sigma_s = 0`): the layer's parallel faces only displace the light and move
    the virtual source (it keeps the source's radius, so :math:`\\rho/s` stays ~1e-3): the
    bands stay sharp; they shift by ~0.04 in :math:`\\Delta` against the analysed rows and the
    irradiance rises ~13 % (the layer brings the apparent source closer), so C is compared with
    the direct one only loosely (measured 1.08 +- 0.05 against 1.25 +- 0.06; the test asks for
    more than 0.7 of it).

    Milky: the optical depth along the light's path through the 3 cm layer is about 2.1
    (3.1-3.9 cm at the refraction angles of 17-39 deg), so only 10-15 % of the light reaches
    the bar unscattered, and coherent. The scattered light is re-emitted by the layer's points, each
    an incoherent point secondary source seen from the bar in its own direction (docs/render.md,
    "The coherence model"): the glow reaches the bar from a spread of directions and adds a
    smooth background: the bar gets about 28 % of the clear case's light, about half of it
    scattered. The residual pattern is diluted accordingly: C = 0.64 +- 0.05 (3.6 M paths per
    seed), where the two-part mixture predicts 0.45-0.6 (coherent share 0.42-0.53 of the mean
    times the clear-layer C, plus the ripple of the smooth part). The test asks the milky
    contrast to be below both the clear-layer and the direct one by 4 combined standard errors
    (measured: 6.4 and 8.3), and below 0.75 of the clear one (measured 0.59). These figures
    were measured when the scattered light was re-emitted from the layer's bounding sphere
    (looked up at the table's largest ratio); the assertions hold with point secondary sources
    too (the physics is the same: scattered light from many directions carries no pattern).

    ``max_depth = 64``: every scattering event is a path vertex; with the default 8 the bar
    receives ~25 % less light through this layer (multiple scattering cut off).
    """
    c_d, sd_d, _ = direct_small
    c_g, sd_g, info_g = _measure(assets, "clear", radius=R_SMALL,
                                 extra=SLAB.format(sigma=0.0), depth=64)
    # twice the paths: the scattered light is noisier and the residual pattern weaker
    c_m, sd_m, info_m = _measure(assets, "milky", radius=R_SMALL,
                                 extra=SLAB.format(sigma=60.0), depth=64,
                                 paths=2 * LIGHT_PATHS)
    # control: smooth dielectrics keep the coherence
    assert c_g > 0.7 * c_d, (c_g, c_d)
    # scattering destroys it
    assert c_g - c_m > 4.0 * math.hypot(sd_g, sd_m), (c_g, sd_g, c_m, sd_m)
    assert c_d - c_m > 4.0 * math.hypot(sd_d, sd_m), (c_d, sd_d, c_m, sd_m)
    assert c_m < 0.75 * c_g, (c_m, c_g)
    # the milky layer scatters most of the light away: the bar is darker, but not black
    y_g, y_m = np.mean(info_g["Y_total"]), np.mean(info_m["Y_total"])
    assert 0.12 * y_g < y_m < 0.6 * y_g, (y_g, y_m)


MEDIUM_AROUND = """
[material.water]
type = "dielectric"
ior = 1.33
medium = "milk"

[medium.milk]
type = "rayleigh"
sigma_s_per_m = 70.0

[[object]]
shape = "sphere"
center = {src}
radius = 0.03
material = "water"
"""


@pytest.mark.slow  # over 10 s on 2 cores
def test_medium_enclosing_the_source_lowers_contrast(assets, direct_small):
    """The small source at the centre of a 3 cm milky water sphere (optical depth 2.1 along a
    radius): the unscattered light leaves radially (no refraction at normal incidence), so the
    geometry is that of the direct case, and ~88 % of the light is scattered and re-emitted by
    the sphere, a secondary source of radius 3 cm (:math:`\\rho/s` = 0.15-0.26, coherence
    length about one period): the bands must fade as under a large source. Expected
    C ~ 0.3-0.4 against 1.25: the unscattered 12 % carry the direct pattern (share 0.12 x
    C = 1.25) and the scattered 88 % look like a 3 cm source at the same place (measured with
    a plain 3 cm source of equal flux: C = 0.27 +- 0.02). The test asks for less than 0.6 of
    the direct contrast and a difference of 4 combined standard errors. (A version of the
    renderer that missed this light measured 1.24 +- 0.05, the direct value: the test fails
    when the medium's light is lost.)"""
    c_d, sd_d, _ = direct_small
    c_m, sd_m, _ = _measure(assets, "milk_sphere", radius=R_SMALL,
                            extra=MEDIUM_AROUND.format(src=_vec(SRC)), depth=64)
    assert c_d - c_m > 4.0 * math.hypot(sd_d, sd_m), (c_d, sd_d, c_m, sd_m)
    assert c_m < 0.6 * c_d, (c_m, c_d)
