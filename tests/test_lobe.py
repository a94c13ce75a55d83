"""Tests of the BRDF engine (scatterkit.lobe) against the oracles of physics.md Sec. 8.

Each test names the physical property it checks; tolerances come from the discretisation
(window width, grid steps) or from the statistics of the realisations, as stated.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import special

import scatterkit
from scatterkit import synth
from scatterkit.errors import SamplingWarning, ScatterkitValueError
from scatterkit.heightmap import HeightMap
from scatterkit.lobe import direction_grid, evaluate
from scatterkit.lobe.grid import _obliquity_factor
from scatterkit.polarization import church_q, fresnel_reflectance, obliquity_c, q_bar
from scatterkit.response import FrequencyResponse
from scatterkit.source import NaturalSource

AL = complex(0.958, 6.69)
EPS_AL = AL**2


def _response(hm, theta_deg, wl=(0.5e-6, 0.5e-6), **kw):
    return FrequencyResponse.compute(hm, theta_i_rad=math.radians(theta_deg),
                                     wavelength_range_m=wl, **kw)


def _box(center_u, center_v, half, n):
    u = np.linspace(center_u - half, center_u + half, n)
    v = np.linspace(center_v - half, center_v + half, n)
    uu, vv = np.meshgrid(u, v)
    return uu, vv, u[1] - u[0]


# -- flat mirror (oracles 6, 7) ----------------------------------------------------------------
@pytest.fixture(scope="module")
def mirror_128um():
    hm = HeightMap(np.zeros((256, 256)), 0.5e-6, 0.5e-6)
    return _response(hm, 40)


def test_flat_mirror_albedo_equals_fresnel_reflectance(mirror_128um):
    r = float(fresnel_reflectance(math.radians(40), EPS_AL))
    assert r == pytest.approx(0.918879, abs=1e-6)
    uu, vv, _ = _box(-math.sin(math.radians(40)), 0.0, 0.1, 41)
    coherent = evaluate(mirror_128um, source_ratio=0.0, wavelengths_m=[0.5e-6],
                        directions=(uu.ravel(), vv.ravel()), eps=EPS_AL)
    # Hann window: the coherent specular lobe integrates to R to the window's leakage, 1e-4
    assert coherent.albedo[0] / r == pytest.approx(1.0, abs=2e-4)
    partial = evaluate(mirror_128um, source_ratio=0.05, wavelengths_m=[0.5e-6],
                       directions=(uu.ravel(), vv.ravel()), eps=EPS_AL)
    # physics.md 5.4(a): +0.07 % for alpha = 0.05, L = 128 um (C Qbar varies across the image)
    assert partial.albedo[0] / r == pytest.approx(1.0007, abs=3e-4)
    assert coherent.albedo_specular[0] == pytest.approx(r, rel=1e-12)


def test_flat_mirror_under_a_source_shows_the_source_image(mirror_128um):
    th = math.radians(40)
    r = float(fresnel_reflectance(th, EPS_AL))
    alpha = 0.05
    peak_expected = 3 * r / (2 * math.pi * alpha**2 * math.cos(th))
    assert peak_expected == pytest.approx(229.09, abs=0.01)
    us = -math.sin(th)
    n = 801
    cut_v = np.linspace(-0.08, 0.08, n)
    cut_u = us + np.linspace(-0.08, 0.08, n)
    ex = np.concatenate([np.full(n, us), cut_u])
    ey = np.concatenate([cut_v, np.zeros(n)])
    lobe = evaluate(mirror_128um, source_ratio=alpha, wavelengths_m=[0.5e-6],
                    directions=(ex, ey), eps=EPS_AL)
    f_v, f_u = lobe.brdf[0, :n], lobe.brdf[0, n:]
    # the window response (width ~ 1.5 lambda / L = 0.006) rounds the peak by a few 1e-3
    assert np.nanmax(lobe.brdf) == pytest.approx(peak_expected, rel=5e-3)

    def half_width(x, f):
        above = x[f >= 0.5 * np.nanmax(f)]
        return 0.5 * (above.max() - above.min())

    # out of plane: half-max half-width sqrt(3)/2 alpha in direction cosine (= angle here)
    assert half_width(cut_v, f_v) == pytest.approx(math.sqrt(3) / 2 * alpha, rel=0.02)
    # in plane: sqrt(3)/2 alpha cos(theta_i) in u, i.e. sqrt(3)/2 alpha cos_i / cos_o in angle
    assert half_width(cut_u, f_u) == pytest.approx(math.sqrt(3) / 2 * alpha * math.cos(th),
                                                   rel=0.02)


# -- gratings (oracles 8, 9, 10) ---------------------------------------------------------------
def _grating(theta_period=5e-6, amplitude=0.04e-6, rows=128, cols=640, pitch=0.125e-6):
    x = np.arange(cols) * pitch
    h = amplitude * np.sin(2 * np.pi * x / theta_period)
    return HeightMap(np.tile(h, (rows, 1)), pitch, pitch)


def test_grating_orders_appear_at_the_grating_equation_angles():
    lam, period = 0.5e-6, 5e-6
    resp = _response(_grating(period), 0)
    u = np.linspace(-0.35, 0.35, 1401)
    lobe = evaluate(resp, source_ratio=0.0, wavelengths_m=[lam],
                    directions=(u, np.zeros_like(u)), eps=EPS_AL)
    f = lobe.brdf[0]
    for m, theta_deg in ((1, 5.7392), (2, 11.5370), (3, 17.4576)):
        for sign in (1, -1):
            near = np.abs(u - sign * math.sin(math.radians(theta_deg))) < 0.02
            u_peak = u[near][np.argmax(f[near])]
            assert math.degrees(math.asin(abs(u_peak))) == pytest.approx(theta_deg, abs=0.03), m


def _order_efficiency(resp, lam, u_m, half=0.06, n=121, ratio=0.02, eps=EPS_AL):
    uu, vv, du = _box(u_m, 0.0, half, n)
    lobe = evaluate(resp, source_ratio=ratio, wavelengths_m=[lam],
                    directions=(uu.ravel(), vv.ravel()), eps=eps)
    return float(np.nansum(lobe.brdf) * du * du)


@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_grating_efficiencies_match_the_bessel_closed_form_at_20_degrees():
    lam, period, amp = 0.5e-6, 5e-6, 0.04e-6
    th = math.radians(20)
    resp = _response(_grating(period, amp, rows=256), 20)
    total = 0.0
    for m, expected in ((0, 0.573397), (1, 0.158953), (-1, 0.168738)):
        # grating equation in the forward direction u_hat = -x (source on the +x side):
        # sin(theta_m) = sin(theta_i) + m lambda / P, i.e. u = -(sin(theta_i) + m lambda / P)
        u_m = -(math.sin(th) + m * lam / period)
        eta = _order_efficiency(resp, lam, u_m, half=0.05)
        # closed form C_m Qbar_m J_m(gamma_m A)^2, to the window leakage between orders (~1e-3)
        assert eta == pytest.approx(expected, rel=4e-3), m
        total += eta
    # the three orders against the DHR on the FFT grid: the rest is orders |m| >= 2
    lobe = evaluate(resp, source_ratio=0.02, wavelengths_m=[lam], directions=([0.0], [0.0]),
                    eps=EPS_AL)
    assert lobe.albedo[0] == pytest.approx(0.920965, rel=2e-3)
    assert lobe.albedo[0] > total


def test_pure_phase_screen_orders_carry_all_the_energy():
    # normal incidence, theta_m small: sum_m J_m(gamma_m A)^2 weighted by C_m Qbar_m is R
    resp = _response(_grating(5e-6, 0.04e-6, rows=128), 0)
    lobe = evaluate(resp, source_ratio=0.02, wavelengths_m=[0.5e-6], directions=([0.0], [0.0]),
                    eps=-1e12 + 0j)  # a perfect conductor: R = 1
    z = 4 * math.pi / 0.5e-6 * 0.04e-6
    assert sum(special.jv(m, z) ** 2 for m in range(-20, 21)) == pytest.approx(1.0, abs=1e-12)
    assert lobe.albedo[0] == pytest.approx(1.0, abs=3e-3)


# -- tilt and reciprocity (oracles 14, 15) -----------------------------------------------------
@pytest.mark.parametrize(("sign", "expected_deg"), [(-1.0, 28.854), (1.0, 31.146)])
def test_a_tilted_plane_moves_the_mirror_peak_by_twice_its_slope(sign, expected_deg):
    # physics.md oracle 15 takes x along the forward (mirror-side) direction, which is -x here
    # (source on +x): heights rising toward the mirror side tip the normal toward the source
    # and move the peak to theta_i - 2 beta; rising toward the source, to theta_i + 2 beta
    beta = 0.01
    x = np.arange(512) * 0.25e-6
    hm = HeightMap(np.tile(sign * beta * x, (64, 1)), 0.25e-6, 0.25e-6)
    resp = _response(hm, 30, level_degree=-1)
    u = np.linspace(-0.6, -0.4, 4001)
    lobe = evaluate(resp, source_ratio=0.0, wavelengths_m=[0.5e-6],
                    directions=(u, np.zeros_like(u)), eps=EPS_AL)
    u_peak = u[np.nanargmax(lobe.brdf[0])]
    # 30 deg -/+ 2 atan(0.01); the grid step of u is 5e-5 (0.003 deg)
    assert math.degrees(math.asin(-u_peak)) == pytest.approx(expected_deg, abs=0.015)


def test_levelling_removes_the_tilt_shift():
    x = np.arange(512) * 0.25e-6
    hm = HeightMap(np.tile(0.01 * x, (64, 1)), 0.25e-6, 0.25e-6)
    resp = _response(hm, 30)
    u = np.linspace(-0.6, -0.4, 2001)
    lobe = evaluate(resp, source_ratio=0.0, wavelengths_m=[0.5e-6],
                    directions=(u, np.zeros_like(u)), eps=EPS_AL)
    assert -u[np.nanargmax(lobe.brdf[0])] == pytest.approx(0.5, abs=2e-4)


def _order_value(theta_i_deg, phi_i_deg, u_out, ratio, period=2e-6, method="levels"):
    hm = _grating(period, 0.03e-6, rows=256, cols=640, pitch=0.125e-6)
    resp = FrequencyResponse.compute(hm, theta_i_rad=math.radians(theta_i_deg),
                                     phi_i_rad=math.radians(phi_i_deg),
                                     wavelength_range_m=(0.5e-6, 0.5e-6))
    lobe = evaluate(resp, source_ratio=ratio, wavelengths_m=[0.5e-6],
                    directions=([u_out], [0.0]), eps=EPS_AL, method=method)
    return float(lobe.brdf[0, 0])


def _reciprocal_pair():
    """Order m = -1 of a 2 um grating lit at 10 deg leaves at 25.065 deg on the mirror side."""
    th_i, lam, period = 10.0, 0.5e-6, 2e-6
    u_out = -math.sin(math.radians(th_i)) - lam / period
    theta_1 = math.degrees(math.asin(-u_out))
    assert theta_1 == pytest.approx(25.065, abs=1e-3)
    return th_i, theta_1, u_out


@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_coherent_reciprocity_of_a_grating_order():
    th_i, theta_1, u_out = _reciprocal_pair()
    forward = _order_value(th_i, 0.0, u_out, 0.0, method="exact")
    # reversed path: the source where the viewer was (on the -x side, phi_i = 180 deg), the
    # viewer where the source was (u = +sin 10 deg); G0, gamma, C and Qbar are symmetric, so
    # the exact evaluation (no gamma levels, whose positions depend on theta_i) agrees to
    # round-off
    reverse = _order_value(theta_1, 180.0, math.sin(math.radians(th_i)), 0.0, method="exact")
    assert reverse / forward == pytest.approx(1.0, rel=1e-9)


def test_partially_coherent_order_peaks_follow_the_source_image_ellipse():
    # alpha >> lambda / L: each order is an image of the source with peak 3 eta / (2 pi alpha^2
    # cos theta_i); reversing the path turns the ratio into cos(theta_1) / cos(theta_i)
    th_i, theta_1, u_out = _reciprocal_pair()
    forward = _order_value(th_i, 0.0, u_out, 0.06)
    reverse = _order_value(theta_1, 180.0, math.sin(math.radians(th_i)), 0.06)
    expected = math.cos(math.radians(theta_1)) / math.cos(math.radians(th_i))
    assert expected == pytest.approx(0.9198, abs=1e-4)
    # physics.md oracle 14 measured 0.9203 at alpha = 0.06 (window width 1.5 lambda / L)
    assert forward / reverse == pytest.approx(expected, rel=2e-3)


# -- random surfaces (oracles 11, 12, 13, 17) --------------------------------------------------
def _rr_closed_form(theta_i, ex, ey, lam, sigma, ell, eps):
    """Rayleigh-Rice BRDF with the Gaussian PSD, independent of the engine's FFTs."""
    ez = np.sqrt(1 - ex**2 - ey**2)
    theta_o = np.arccos(ez)
    phi_o = np.arctan2(-ey, -ex)  # specular half-plane along -x for phi_i = 0
    fx = (ex + math.sin(theta_i)) / lam
    fy = ey / lam
    psd = math.pi * sigma**2 * ell**2 * np.exp(-(math.pi * ell) ** 2 * (fx**2 + fy**2))
    qb = q_bar(church_q(theta_i, theta_o, phi_o, eps))
    return 16 * math.pi**2 / lam**4 * math.cos(theta_i) * ez * qb * psd


def test_rayleigh_rice_reference_matches_scatmech():
    # the reference used below against NIST SCATMECH's Microroughness_BRDF_Model (natural light,
    # polarisation-blind: half the squared Frobenius norm of its Jones BRDF), lengths in um
    brdf = pytest.importorskip("pySCATMECH.brdf")
    model = brdf.BRDF_Model("Microroughness_BRDF_Model", psd="Gaussian_PSD_Function")
    model.setParameters({"lambda": 0.5, "substrate": "(0.958,6.69)", "psd.sigma": 0.004,
                         "psd.length": 0.25})
    th = math.radians(30)
    for to_deg, po_deg in ((10, 0), (40, 30), (60, 150), (75, -90)):
        to, po = math.radians(to_deg), math.radians(po_deg)
        jones = np.asarray(model.JonesBRDF(th, to, po))
        scatmech = 0.5 * float(np.sum(np.abs(jones) ** 2))
        # the same direction in the map frame: azimuth po from the mirror half-plane (-x)
        ex, ey = -math.sin(to) * math.cos(po), -math.sin(to) * math.sin(po)
        ours = _rr_closed_form(th, np.array([ex]), np.array([ey]), 0.5e-6, 4e-9, 0.25e-6,
                               EPS_AL)[0]
        assert ours == pytest.approx(scatmech, rel=1e-6), (to_deg, po_deg)


@pytest.mark.slow
def test_smooth_gaussian_surfaces_reduce_to_rayleigh_rice():
    lam, sigma, ell, th = 0.5e-6, 4e-9, 0.25e-6, math.radians(30)
    rng = np.random.default_rng(7)
    ex = rng.uniform(-0.95, 0.95, 3000)
    ey = rng.uniform(-0.95, 0.95, 3000)
    keep = (ex**2 + ey**2 < math.sin(math.radians(80)) ** 2) & (
        (ex + math.sin(th)) ** 2 + ey**2 > math.sin(math.radians(5)) ** 2)
    ex, ey = ex[keep], ey[keep]
    n_real = 12
    ratios = []
    for seed in range(n_real):
        hm = synth.gaussian_random_surface((256, 256), 0.125e-6, sigma, ell, seed=seed)
        resp = _response(hm, 30)
        lobe = evaluate(resp, source_ratio=0.0, wavelengths_m=[lam], directions=(ex, ey),
                        eps=EPS_AL)
        ratios.append(lobe.brdf[0] / _rr_closed_form(th, ex, ey, lam, sigma, ell, EPS_AL))
    ratios = np.array(ratios)
    mean = float(np.mean(ratios))
    # expected: exp(-g) = 0.991..0.997 (physics.md 5.4 b); the synthesis normalises the rms of
    # each realisation, whose own spread and the speckle of 12 realisations over ~2000
    # directions with ~600 independent speckle cells give a standard error below 1 %
    assert 0.975 < mean < 1.01
    # speckle: per-direction spread over realisations is 1 / sqrt(n_real) of the mean
    contrast = float(np.mean(np.std(ratios, axis=0) / np.mean(ratios, axis=0)))
    assert contrast == pytest.approx(math.sqrt((n_real - 1) / n_real), rel=0.1)


@pytest.mark.slow  # over 10 s on 2 cores
def test_coherent_speckle_contrast_is_one_and_a_source_lowers_it():
    # a rough patch (sigma = 0.3 um >> lambda, no specular left), L = 51 um, normal incidence;
    # the box around the lobe centre spans ~190 speckle cells (N_bw lambda / L = 0.015) where
    # the mean lobe is flat to 1 %; three realisations
    contrast = {0.0: [], 0.05: []}
    uu, vv, _ = _box(0.0, 0.0, 0.1, 81)
    for seed in (3, 4, 5):
        hm = synth.gaussian_random_surface((512, 512), 0.1e-6, 0.3e-6, 3e-6, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SamplingWarning)
            resp = _response(hm, 0)  # coherent: evaluate() picks the finer smoothing grid
        for ratio in contrast:
            f = evaluate(resp, source_ratio=ratio, wavelengths_m=[0.5e-6],
                         directions=(uu.ravel(), vv.ravel()), eps=EPS_AL).brdf[0]
            contrast[ratio].append(float(np.std(f) / np.mean(f)))
    # fully developed speckle: exponential statistics, contrast 1 (physics.md 4.2 measured
    # 0.96 with Hann); ~570 cells in all give a standard error of about 4 %
    assert np.mean(contrast[0.0]) == pytest.approx(0.96, abs=0.1)
    # d_c = 0.715 lambda / alpha = 7 um on the 51 um patch: physics.md 4.2 measured 0.22
    assert np.mean(contrast[0.05]) == pytest.approx(0.22, abs=0.08)


@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_energy_splits_into_specular_and_diffuse_parts():
    lam, th = 0.5e-6, math.radians(30)
    hm = synth.gaussian_random_surface((512, 512), 0.25e-6, 5e-9, 2e-6, seed=11)
    resp = _response(hm, 30)
    lobe = evaluate(resp, source_ratio=0.0, wavelengths_m=[lam], directions=([0.0], [0.0]),
                    eps=EPS_AL)
    r = float(fresnel_reflectance(th, EPS_AL))
    assert lobe.albedo[0] / r == pytest.approx(1.0, abs=1.5e-3)
    sigma = resp.field.sigma_m
    g = (4 * math.pi * sigma * math.cos(th) / lam) ** 2
    assert lobe.albedo_specular[0] / r == pytest.approx(math.exp(-g), rel=2e-3)
    diffuse = lobe.albedo[0] - lobe.albedo_specular[0]
    # TIS = R g to first order; the leakage and C Qbar across the narrow lobe give ~1 %
    assert diffuse / (r * g) == pytest.approx(1.0, rel=0.05)


# -- fast route against brute force (oracle 16) -----------------------------------------------
@pytest.mark.parametrize(("rms", "ratio", "bound"), [
    (0.03e-6, 0.0, 0.006),
    (0.03e-6, 0.2, 0.008),
    (0.1e-6, 0.05, 0.012),
    (5e-9, 0.05, 0.005),
    (5e-9, 0.6, 0.005),
])
@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_fast_route_agrees_with_exact_evaluation(rms, ratio, bound):
    # bounds: the measured error (0.2 %, 0.4 %, 0.6 %, 0.2 %, <0.1 %) with a 2x margin;
    # the first four use the finer smoothing grid, the last (a wide kernel) the stored one
    hm = synth.gaussian_random_surface((48, 48), 0.1e-6, rms, 0.6e-6, seed=1)
    resp = _response(hm, 30, wl=(0.4e-6, 0.7e-6))
    rng = np.random.default_rng(0)
    ex, ey = rng.uniform(-0.8, 0.8, 150), rng.uniform(-0.8, 0.8, 150)
    wl = [0.4e-6, 0.55e-6, 0.7e-6]
    fast = evaluate(resp, source_ratio=ratio, wavelengths_m=wl, directions=(ex, ey),
                    eps=EPS_AL).brdf
    exact = evaluate(resp, source_ratio=ratio, wavelengths_m=wl, directions=(ex, ey),
                     eps=EPS_AL, method="exact").brdf
    ok = np.isfinite(exact)
    assert np.array_equal(ok, np.isfinite(fast))
    assert np.sum(np.abs(fast[ok] - exact[ok])) / np.sum(exact[ok]) < bound


def test_exact_coherent_lobe_is_the_direct_fourier_sum():
    hm = synth.gaussian_random_surface((24, 24), 0.1e-6, 0.05e-6, 0.4e-6, seed=2)
    resp = _response(hm, 20, wl=(0.6e-6, 0.6e-6))
    ex, ey = np.array([0.1, -0.5, 0.3]), np.array([0.2, 0.0, -0.4])
    lam = 0.6e-6
    k = 2 * math.pi / lam
    got = evaluate(resp, source_ratio=0.0, wavelengths_m=[lam], directions=(ex, ey), eps=EPS_AL,
                   method="exact").brdf[0]
    fld = resp.field
    rows, cols = fld.heights_m.shape
    y, x = np.mgrid[0:rows, 0:cols]
    th = math.radians(20)
    for i in range(3):
        ez = math.sqrt(1 - ex[i] ** 2 - ey[i] ** 2)
        gamma = k * (math.cos(th) + ez)
        gx, gy = k * (ex[i] + math.sin(th)), k * ey[i]
        t = fld.weights * np.exp(-1j * gamma * fld.heights_m)
        big_t = np.sum(t * np.exp(-1j * (gx * x * fld.pitch_x_m + gy * y * fld.pitch_y_m)))
        big_t *= fld.pitch_x_m * fld.pitch_y_m
        fac = _obliquity_factor("rr", th, ex[i:i + 1], ey[i:i + 1], EPS_AL,
                                np.array([-1.0, 0.0]), np.array([0.0, -1.0]))[0]
        expect = fac * abs(big_t) ** 2 / (lam**2 * fld.area_w_m2)
        assert got[i] == pytest.approx(expect, rel=1e-9)


# -- models, sampling, validation --------------------------------------------------------------
@pytest.mark.parametrize(("n", "theta_i", "cells"), [
    (1.5 + 0j, 0.0, {(20, 0): 1.002, (40, 0): 1.035, (60, 0): 1.317, (80, 0): 5.71,
                     (40, 90): 1.073, (60, 90): 1.496, (40, 180): 1.035}),
    (AL, 30.0, {(20, 0): 1.004, (40, 0): 1.012, (60, 0): 1.378, (80, 0): 7.75,
                (40, 90): 1.015, (60, 90): 0.926, (40, 180): 1.083}),
])
def test_paper_literal_to_normalised_ratio_matches_physics_table(n, theta_i, cells):
    th = math.radians(theta_i)
    u_hat, v_hat = np.array([-1.0, 0.0]), np.array([0.0, -1.0])
    for (theta_o, phi_o), expected in cells.items():
        to, po = math.radians(theta_o), math.radians(phi_o)
        # direction with azimuth phi_o from the specular half-plane (u_hat = -x, v_hat = -y)
        ex = math.sin(to) * (math.cos(po) * u_hat[0] + math.sin(po) * v_hat[0])
        ey = math.sin(to) * (math.cos(po) * u_hat[1] + math.sin(po) * v_hat[1])
        f_h = _obliquity_factor("paper", th, np.array([ex]), np.array([ey]), n * n, u_hat, v_hat)
        f_rr = _obliquity_factor("rr", th, np.array([ex]), np.array([ey]), n * n, u_hat, v_hat)
        assert f_h[0] / f_rr[0] == pytest.approx(expected, rel=2e-3), (theta_o, phi_o)


def test_normalised_and_paper_forms_agree_at_specular():
    th = math.radians(35)
    ex, ey = np.array([-math.sin(th)]), np.array([0.0])
    u_hat, v_hat = np.array([-1.0, 0.0]), np.array([0.0, -1.0])
    r = float(fresnel_reflectance(th, EPS_AL))
    assert float(obliquity_c(th, th)) == pytest.approx(1.0)
    for model in ("rr", "paper"):
        assert _obliquity_factor(model, th, ex, ey, EPS_AL, u_hat, v_hat)[0] == \
            pytest.approx(r, rel=1e-9)


def test_directions_outside_the_resolvable_cone_are_nan():
    hm = synth.gaussian_random_surface((64, 64), 0.5e-6, 5e-9, 3e-6, seed=0)
    resp = _response(hm, 30)
    u, v = direction_grid(64)
    uu, vv = np.meshgrid(u, v)
    lobe = evaluate(resp, source_ratio=0.01, wavelengths_m=[0.5e-6],
                    directions=(uu.ravel(), vv.ravel()), eps=EPS_AL)
    f0x = (uu.ravel() + 0.5) / 0.5e-6
    f0y = vv.ravel() / 0.5e-6
    expect = (uu.ravel() ** 2 + vv.ravel() ** 2 < 1) & (np.abs(f0x) <= 1e6) & (np.abs(f0y) <= 1e6)
    assert np.array_equal(np.isfinite(lobe.brdf[0]), expect)


def test_steep_slopes_are_upsampled_with_a_warning_or_refused():
    x = np.arange(64) * 0.1e-6
    steep = HeightMap(np.tile(0.6e-6 * np.sin(2 * np.pi * x / 1.6e-6), (64, 1)), 0.1e-6, 0.1e-6)
    with pytest.warns(SamplingWarning, match="upsampling"):
        resp = _response(steep, 0, wl=(0.4e-6, 0.4e-6))
    assert resp.field.upsampling >= 2
    wall = HeightMap(np.tile(np.where(x > 3e-6, 50e-6, 0.0), (64, 1)), 0.1e-6, 0.1e-6)
    with pytest.raises(ScatterkitValueError, match="too steep"):
        _response(wall, 0, wl=(0.4e-6, 0.4e-6), level_degree=-1)


@pytest.mark.parametrize(("heights", "kwargs", "match"), [
    (np.full((16, 16), np.nan), {}, "no measured points"),
    (np.zeros((2, 16)), {}, "too small"),
    (np.zeros((16, 16)), {"theta_i_rad": math.radians(90)}, "theta_i"),
    (np.zeros((16, 16)), {"pad": 1.5}, "pad"),
])
def test_bad_response_input_raises_clear_errors(heights, kwargs, match):
    args = {"theta_i_rad": 0.3, "wavelength_range_m": (0.5e-6, 0.5e-6)} | kwargs
    with pytest.raises(ScatterkitValueError, match=match):
        FrequencyResponse.compute(HeightMap(heights, 1e-7, 1e-7), **args)


def test_a_source_enclosing_the_surface_is_refused():
    with pytest.raises(ScatterkitValueError):
        NaturalSource(0.3, 0.2)
    resp = _response(HeightMap(np.zeros((16, 16)), 1e-7, 1e-7), 0)
    with pytest.raises(ScatterkitValueError, match="enclose"):
        evaluate(resp, source_ratio=1.2, wavelengths_m=[0.5e-6], directions=([0.0], [0.0]),
                 eps=EPS_AL)


def test_wavelengths_outside_the_response_range_are_refused():
    resp = _response(HeightMap(np.zeros((16, 16)), 1e-7, 1e-7), 0)
    with pytest.raises(ScatterkitValueError, match="outside the range"):
        evaluate(resp, source_ratio=0.0, wavelengths_m=[0.7e-6], directions=([0.0], [0.0]),
                 eps=EPS_AL)


# -- the one-call API and its Dataset ----------------------------------------------------------
@pytest.fixture(scope="module")
def lobe_ds():
    hm = synth.gaussian_random_surface((96, 96), 0.1e-6, 10e-9, 1e-6, seed=4)
    src = NaturalSource(8e-3, 0.05, theta_i_rad=math.radians(30))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SamplingWarning)
        return scatterkit.brdf(hm, src, material="aluminium", wavelengths="400nm:700nm:4",
                               resolution=48)


def test_dataset_has_the_contract_variables_and_units(lobe_ds):
    ds = lobe_ds
    assert ds.brdf.dims == ("wavelength", "v", "u")
    assert ds.brdf.attrs["units"] == "1/sr"
    assert ds.wavelength.attrs["units"] == "m"
    assert ds.XYZ.dims == ("v", "u", "channel") and ds.sRGB.dims == ("v", "u", "channel")
    assert ds.brdf_luminance.dims == ("v", "u")
    for name in ("albedo", "albedo_specular", "n", "kappa"):
        assert ds[name].dims == ("wavelength",)
    for key in ("theta_i_rad", "phi_i_rad", "source_radius_m", "source_distance_m",
                "coherence_radius_550nm_m", "material", "model", "window", "pixel_pitch_x_m",
                "patch_size_x_m", "surface_sha256", "scatterkit_version", "runtime_s"):
        assert key in ds.attrs
    outside = ds.u.values[None, :] ** 2 + ds.v.values[:, None] ** 2 >= 1
    assert np.isnan(ds.brdf.values[:, outside]).all()


def test_mirror_direction_is_at_minus_sin_theta_for_phi_zero(lobe_ds):
    lum = np.nan_to_num(lobe_ds.brdf_luminance.values)
    iv, iu = np.unravel_index(np.argmax(lum), lum.shape)
    assert lobe_ds.u.values[iu] == pytest.approx(-0.5, abs=2 / 48)
    assert lobe_ds.v.values[iv] == pytest.approx(0.0, abs=2 / 48)


def test_lobe_round_trips_through_netcdf(lobe_ds, tmp_path):
    import xarray as xr

    path = tmp_path / "lobe.nc"
    lobe_ds.to_netcdf(path, engine="h5netcdf")
    back = xr.open_dataset(path, engine="h5netcdf")
    assert np.allclose(back.brdf.values, lobe_ds.brdf.values, equal_nan=True)
    assert back.attrs["model"] == "rr"


def test_azimuth_of_incidence_rotates_the_lobe():
    hm = HeightMap(np.zeros((64, 64)), 0.25e-6, 0.25e-6)
    src = NaturalSource(5e-3, 0.1, theta_i_rad=math.radians(30), phi_i_rad=math.radians(90))
    ds = scatterkit.brdf(hm, src, material=AL, wavelengths=550e-9, resolution=64)
    lum = np.nan_to_num(ds.brdf_luminance.values)
    iv, iu = np.unravel_index(np.argmax(lum), lum.shape)
    # source toward +y: the mirror direction is at v = -sin(theta_i), u = 0
    assert ds.v.values[iv] == pytest.approx(-0.5, abs=2 / 64)
    assert ds.u.values[iu] == pytest.approx(0.0, abs=2 / 64)


def test_missing_points_get_zero_weight():
    h = np.zeros((64, 64))
    h[10:20, 10:20] = np.nan
    hm = HeightMap(h, 0.25e-6, 0.25e-6)
    resp = _response(hm, 30)
    assert np.all(resp.field.weights[10:20, 10:20] == 0)
    lobe = evaluate(resp, source_ratio=0.0, wavelengths_m=[0.5e-6], directions=([0.0], [0.0]),
                    eps=EPS_AL)
    assert lobe.albedo[0] / float(fresnel_reflectance(math.radians(30), EPS_AL)) == \
        pytest.approx(1.0, abs=2e-3)


def test_small_patch_against_coherence_radius_warns():
    hm = HeightMap(np.zeros((32, 32)), 0.25e-6, 0.25e-6)
    src = NaturalSource(1e-3, 1.0)  # d_c = 0.715 * 0.55 um * 1000 = 393 um >> 8 um
    with pytest.warns(SamplingWarning, match="coherence radii"):
        scatterkit.brdf(hm, src, material=AL, wavelengths=550e-9, resolution=16)


def test_level_pairs_counts_the_ffts_the_fast_route_makes():
    from scatterkit.lobe import level_pairs

    hm = synth.gaussian_random_surface((32, 32), 0.1e-6, 0.05e-6, 0.5e-6, seed=0)
    resp = _response(hm, 30, wl=(0.4e-6, 0.7e-6))
    wl = np.array([0.4e-6, 0.55e-6, 0.7e-6])
    calls = []
    u, v = direction_grid(24)
    uu, vv = np.meshgrid(u, v)
    evaluate(resp, source_ratio=0.05, wavelengths_m=wl, directions=(uu.ravel(), vv.ravel()),
             eps=EPS_AL, progress=lambda: calls.append(1))
    assert len(calls) == int(level_pairs(resp, wl).sum())


def test_fast_route_agrees_with_exact_evaluation_near_the_horizon():
    # gamma varies like sqrt(1 - |e|^2) near grazing: the fast route continues the lobe past the
    # horizon and combines the levels at each grazing direction (a review found 3.7 % here)
    hm = synth.gaussian_random_surface((64, 64), 0.1e-6, 0.03e-6, 1.0e-6, seed=2)
    resp = _response(hm, 30, wl=(0.55e-6, 0.55e-6))
    rng = np.random.default_rng(0)
    r = np.sqrt(rng.uniform(0.97**2, 1.0, 60))  # theta_o > 76 deg; bins are 0.02 apart here
    a = rng.uniform(0, 2 * np.pi, 60)
    ex, ey = r * np.cos(a), r * np.sin(a)
    kw = dict(source_ratio=0.1, wavelengths_m=[0.55e-6], directions=(ex, ey), eps=EPS_AL)
    fast = evaluate(resp, **kw).brdf[0]
    exact = evaluate(resp, method="exact", **kw).brdf[0]
    ok = np.isfinite(exact)
    assert np.array_equal(ok, np.isfinite(fast))
    # the default bound: 1 % relative L1 against the exact evaluation
    assert np.sum(np.abs(fast[ok] - exact[ok])) / np.sum(exact[ok]) < 0.01


def test_a_pitch_too_coarse_for_the_hemisphere_warns_with_the_pitch_needed():
    hm = synth.gaussian_random_surface((64, 64), 1e-6, 10e-9, 8e-6, seed=0)
    src = NaturalSource(5e-3, 0.05, theta_i_rad=math.radians(30))
    with pytest.warns(SamplingWarning, match=r"resolves only .* pitch of 167 nm"):
        ds = scatterkit.brdf(hm, src, material=AL, wavelengths=500e-9, resolution=32)
    assert float(ds.resolvable_fraction[0]) < 0.5


def test_grazing_incidence_on_a_small_patch_warns():
    hm = HeightMap(np.zeros((32, 32)), 0.25e-6, 0.25e-6)
    src = NaturalSource(5e-3, 0.02, theta_i_rad=math.radians(85))
    with pytest.warns(SamplingWarning, match="horizon"):
        scatterkit.brdf(hm, src, material=AL, wavelengths=600e-9, resolution=16)


# -- accuracy contract, reduced cases (issue 13; benchmarks/bench_brdf_accuracy.py) ------------
def _contract(fast, exact, peak):
    """|ln(fast/exact)| where exact >= max(1e-9, 1e-12 peak), and the invented-floor count."""
    thr = max(1e-9, 1e-12 * peak)
    ok = np.isfinite(exact)
    above = ok & (exact >= thr)
    below = ok & (exact < thr)
    with np.errstate(divide="ignore"):
        lnr = np.abs(np.log(np.where(fast[above] > 0, fast[above], 1e-300) / exact[above]))
    floor = int(np.sum(below & (fast > 1e-9 + 10 * exact)))
    return lnr, floor, above


def _contract_directions(theta_deg, ratio, n=60, seed=0, ring_width=0.08):
    """Random directions over the hemisphere, a disk around the mirror direction (source image
    and the ring outside it) and the mirror direction itself (last)."""
    rng = np.random.default_rng(seed)
    r = np.sqrt(rng.uniform(0, 0.98, n))
    a = rng.uniform(0, 2 * np.pi, n)
    mu0 = -math.sin(math.radians(theta_deg))
    rr = (ratio + ring_width) * np.sqrt(rng.uniform(0, 1, n))
    aa = rng.uniform(0, 2 * np.pi, n)
    ex = np.concatenate([r * np.cos(a), mu0 + rr * np.cos(aa), [mu0]])
    ey = np.concatenate([r * np.sin(a), rr * np.sin(aa), [0.0]])
    keep = ex**2 + ey**2 < 0.99
    return ex[keep], ey[keep]


def _fast_and_exact(hm, theta_deg, ratio, wl=0.55e-6, n=60, seed=0, **kw):
    resp = _response(hm, theta_deg, wl=(wl, wl))
    ex, ey = _contract_directions(theta_deg, ratio, n, seed)
    args = dict(source_ratio=ratio, wavelengths_m=[wl], directions=(ex, ey), eps=EPS_AL, **kw)
    fast = evaluate(resp, **args)
    exact = evaluate(resp, method="exact", **args)
    return fast, exact


@pytest.mark.parametrize(("label", "make", "theta_deg", "ratio"), [
    ("flat mirror", lambda: HeightMap(np.zeros((128, 128)), 0.1e-6, 0.1e-6), 30, 8e-3 / 0.3),
    ("flat mirror, grazing", lambda: HeightMap(np.zeros((96, 96)), 0.1e-6, 0.1e-6), 80, 0.02),
    ("super-polished K-correlation 0.3 nm",
     lambda: synth.polished_surface(128, 0.1e-6, 0.3e-9, seed=3), 70, 8e-3 / 0.3),
    ("super-polished Gaussian 0.2 nm",
     lambda: synth.gaussian_random_surface(96, 0.1e-6, 0.2e-9, 1e-6, seed=4), 30, 0.01),
    ("polished 5 nm, tiny source",
     lambda: synth.gaussian_random_surface(96, 0.1e-6, 5e-9, 1e-6, seed=1), 30, 2e-4),
    ("rough 0.2 um", lambda: synth.gaussian_random_surface(96, 0.1e-6, 0.2e-6, 2e-6, seed=2),
     0, 0.05),
])
def test_fast_route_meets_the_pointwise_contract_over_twelve_decades(label, make, theta_deg,
                                                                     ratio):
    # issue 13: where exact >= max(1e-9 /sr, 1e-12 peak), |ln(fast/exact)| <= 0.02 at the 95th
    # percentile and <= 0.10 at the worst direction; below, no invented floor
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SamplingWarning)
        fast, exact = _fast_and_exact(make(), theta_deg, ratio)
    f, e = fast.brdf[0], exact.brdf[0]
    lnr, floor, above = _contract(f, e, peak=float(e[-1]))
    assert above.sum() > 20, label
    assert np.percentile(lnr, 95) <= 0.02, label
    assert lnr.max() <= 0.10, label
    assert floor == 0, label


@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_error_estimate_covers_the_actual_error_and_is_not_wildly_pessimistic():
    # brdf_rel_error against the exact evaluation, pooled over three kinds of lobe
    cover, over = [], []
    cases = [(synth.gaussian_random_surface(96, 0.1e-6, 5e-9, 1e-6, seed=1), 30, 2e-4),
             (synth.gaussian_random_surface(96, 0.1e-6, 0.05e-6, 1e-6, seed=5), 30, 0.03),
             (HeightMap(np.zeros((128, 128)), 0.1e-6, 0.1e-6), 30, 0.05)]
    for hm, th, ratio in cases:
        fast, exact = _fast_and_exact(hm, th, ratio, n=50, seed=1)
        f, e, est = fast.brdf[0], exact.brdf[0], fast.rel_error[0]
        _, _, above = _contract(f, e, peak=float(e[-1]))
        # the reference's own float64 floor (its rel_error) is not the fast route's error
        actual = np.abs(f[above] - e[above]) / e[above]
        actual = np.maximum(actual - exact.rel_error[0][above] * e[above] / f[above], 0.0)
        cover.append(actual <= est[above])
        over.append(est[above] / np.maximum(actual, 1e-12))
    cover = np.concatenate(cover)
    assert cover.mean() >= 0.9
    # not wildly pessimistic: the median estimate is within ~30x of the actual error, and the
    # estimate stays small where the route is accurate
    assert np.median(np.concatenate(over)) < 30


def test_exact_method_computes_the_albedo_of_a_mirror_and_a_rough_patch():
    th = math.radians(30)
    r = float(fresnel_reflectance(th, EPS_AL))
    mirror = _response(HeightMap(np.zeros((64, 64)), 0.25e-6, 0.25e-6), 30)
    kw = dict(source_ratio=0.05, wavelengths_m=[0.5e-6], directions=([0.0], [0.0]), eps=EPS_AL)
    exact = evaluate(mirror, method="exact", **kw)
    # Hann window on a 16 um patch: the specular lobe integrates to R within its leakage
    assert exact.albedo[0] / r == pytest.approx(1.0, abs=2e-3)
    # against the fast route (same bins, levels and per-tile obliquity instead of exact gamma)
    assert exact.albedo[0] == pytest.approx(evaluate(mirror, **kw).albedo[0], rel=2e-4)
    rough = _response(synth.gaussian_random_surface((48, 48), 0.1e-6, 0.1e-6, 1e-6, seed=1), 30)
    e_r = evaluate(rough, method="exact", **kw).albedo[0]
    assert np.isfinite(e_r) and 0.8 * r < e_r < 1.001 * r
    assert e_r == pytest.approx(evaluate(rough, **kw).albedo[0], rel=2e-3)


def test_brdf_dataset_carries_the_error_estimate(lobe_ds):
    err = lobe_ds.brdf_rel_error
    assert err.dims == lobe_ds.brdf.dims and err.attrs["units"] == "1"
    finite = np.isfinite(lobe_ds.brdf.values)
    assert np.array_equal(np.isnan(err.values), ~finite)
    assert np.all(err.values[finite] >= 0)
    for key in ("error_rel_median", "error_rel_p95", "clamped_negative_count",
                "coherent_pointwise_wavelengths", "coherent_direct_points",
                "coherent_grid_points"):
        assert key in lobe_ds.attrs


def _rr_series_ratio(theta_i, ex, ey, lam, sigma, ell):
    """Second Kirchhoff-Gauss term over the first (physics.md 5.4 c) at each direction."""
    ez = np.sqrt(1 - ex**2 - ey**2)
    g = (2 * math.pi / lam * (math.cos(theta_i) + ez) * sigma) ** 2
    f2 = ((ex + math.sin(theta_i)) ** 2 + ey**2) / lam**2
    return g / 4 * np.exp((math.pi * ell) ** 2 * f2 / 2)


@pytest.mark.slow
def test_rayleigh_rice_holds_out_of_the_plane_of_incidence():
    # issue 13: sigma 3 nm, l 0.5 um Gaussian maps (512^2, 5 mm at 10 cm, 30 deg), averaged over
    # realisations, agree with first-order Rayleigh-Rice within 5 % per 5-deg bin of theta_s
    # <= 70 at phi_s = 0, 90 and 180 deg, where the second Kirchhoff-Gauss term is below 5 %.
    # f / f_RR does not depend on the azimuth to first order, so each bin takes a +-10 deg wedge
    # around its azimuth. Speckle: the smoothed lobe fluctuates by lambda / (L alpha) = 0.2 over
    # cells of the source size alpha = 0.05, so a bin holds only a few cells per realisation;
    # the bin's standard error SE is measured from the realisations and the criterion is
    # 5 % + 3 SE (the before-fix route was off by 30-40 % out of the plane)
    lam, sigma, ell, th = 0.55e-6, 3e-9, 0.5e-6, math.radians(30)
    edges = np.arange(5.0, 71.0, 5.0)
    rng = np.random.default_rng(3)
    per_bin = 40
    dirs, labels = [], []
    for phi_s in (0.0, 90.0, 180.0):
        for lo in edges[:-1]:
            ts = np.radians(rng.uniform(lo, lo + 5.0, per_bin))
            ps = np.radians(phi_s + rng.uniform(-10.0, 10.0, per_bin))
            # azimuth phi_s from the mirror half-plane (u_hat = -x, v_hat = -y)
            dirs.append((-np.sin(ts) * np.cos(ps), -np.sin(ts) * np.sin(ps)))
            labels.append((phi_s, lo))
    ex = np.concatenate([d[0] for d in dirs])
    ey = np.concatenate([d[1] for d in dirs])
    # Rayleigh-Rice is the diffuse part: leave out the source image and the window's main lobe
    # around the mirror direction (2.5 alpha + 3 lambda / L = 0.16 in direction cosine)
    off_specular = np.hypot(ex + math.sin(th), ey) > 0.16
    kept = off_specular.reshape(-1, per_bin).mean(axis=1) >= 0.5
    n_real = 10
    bins = np.zeros((n_real, len(labels)))
    for seed in range(n_real):
        hm = synth.gaussian_random_surface((512, 512), 0.1e-6, sigma, ell, seed=seed)
        resp = _response(hm, 30, wl=(lam, lam))
        f = evaluate(resp, source_ratio=0.05, wavelengths_m=[lam], directions=(ex, ey),
                     eps=EPS_AL).brdf[0]
        # each realisation against its own rms (the synthesis fixes the expected rms only)
        ratio = f / _rr_closed_form(th, ex, ey, lam, resp.field.sigma_m, ell, EPS_AL)
        ratio = np.where(off_specular, ratio, np.nan).reshape(len(labels), per_bin)
        bins[seed] = np.nanmean(ratio, axis=1)
    mean = bins.mean(axis=0)
    se = bins.std(axis=0, ddof=1) / math.sqrt(n_real)
    second = _rr_series_ratio(th, ex, ey, lam, sigma, ell).reshape(len(labels), per_bin)
    checked = [n for n in range(len(labels)) if np.max(second[n]) < 0.05 and kept[n]]
    # 25 of the 39 bins: the others have a second term above 5 % or hold the specular lobe
    assert len(checked) >= 22
    for n in checked:
        # expected exp(-g) = 0.996 and a window smear of the PSD below 2 %
        assert abs(mean[n] - 1.0) <= 0.05 + 3 * se[n], (labels[n], mean[n], se[n])
    # over all checked bins: exp(-g) = 0.996, within 1 % (window smear) + 3 standard errors.
    # Measured with 10 realisations: SE 2-8 % per bin, so a single bin resolves 5 % only to
    # within 3 SE (about 100 realisations would resolve it alone); the float32 route's 30-40 %
    # out of the plane fails even so
    overall = bins[:, checked].mean(axis=1)
    se_all = overall.std(ddof=1) / math.sqrt(n_real)
    assert abs(float(overall.mean()) - 0.996) <= 0.01 + 3 * se_all
