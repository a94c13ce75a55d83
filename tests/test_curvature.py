"""Tests of the wavefront curvature of a near source in the 2-D engine (scatterkit.curvature).

The independent reference is a brute-force sum over the radiators of the source ball: each
radiator lights the patch with its own spherical wave (exact distance to every surface point,
heights included, 1/R amplitude), the far field of every radiator is summed over the patch, and
intensities are averaged over radiators. Nothing of the coherence formalism is used.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from scatterkit import curvature as cv
from scatterkit.heightmap import HeightMap
from scatterkit.lobe import evaluate
from scatterkit.lobe.grid import _frame, _obliquity_factor
from scatterkit.response import FrequencyResponse

AL = complex(0.958, 6.69) ** 2
WL = 0.6e-6
TI = math.radians(20.0)


def _surface(n=64, pitch=1e-6, sigma=15e-9, ell=3e-6, seed=3):
    rng = np.random.default_rng(seed)
    f = np.fft.fftfreq(n, pitch)
    g = np.exp(-(np.pi * ell) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2) / 2)
    h = np.fft.ifft2(np.fft.fft2(rng.normal(size=(n, n))) * g).real
    return HeightMap(h * sigma / h.std(), pitch, pitch)


def _ball(n):
    """Lattice points (unit ball) for the radiators, n across the diameter."""
    c = (np.arange(n) + 0.5) / n * 2 - 1
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    keep = x * x + y * y + z * z <= 1.0
    return np.stack([x[keep], y[keep], z[keep]], axis=1)


def _reference(resp, ex, ey, *, wavelength, radius, distance, n_ball=10):
    """Brute-force BRDF (1/sr): radiators of the ball, spherical waves, far-field sums."""
    fld = resp.field
    rows, cols = fld.heights_m.shape
    x = (np.arange(cols) - 0.5 * (cols - 1)) * fld.pitch_x_m
    y = (np.arange(rows) - 0.5 * (rows - 1)) * fld.pitch_y_m
    xx, yy = np.meshgrid(x, y)
    pts = np.stack([xx.ravel(), yy.ravel(), fld.heights_m.ravel()], axis=1)  # (P, 3)
    w = fld.weights.ravel()
    k = 2 * math.pi / wavelength
    omega = np.array([math.sin(resp.theta_i_rad) * math.cos(resp.phi_i_rad),
                      math.sin(resp.theta_i_rad) * math.sin(resp.phi_i_rad),
                      math.cos(resp.theta_i_rad)])
    src = distance * omega[None, :] + radius * _ball(n_ball)  # (S, 3)
    ez = np.sqrt(1 - ex * ex - ey * ey)
    e = np.stack([ex, ey, ez], axis=1)  # (D, 3)
    out = np.zeros(ex.size)
    far = np.exp(-1j * k * (e @ pts.T))  # (D, P): the far-field phase, heights included
    for a in range(0, src.shape[0], 64):
        p = src[a:a + 64]
        r = np.linalg.norm(p[None, :, :] - pts[:, None, :], axis=2)  # (P, S)
        field = w[:, None] * (np.linalg.norm(p, axis=1)[None, :] / r) * np.exp(
            1j * k * (r - np.linalg.norm(p, axis=1)[None, :]))
        amp = far @ field  # (D, S)
        out += np.sum(np.abs(amp) ** 2, axis=1)
    s = out / src.shape[0] * (fld.pitch_x_m * fld.pitch_y_m) ** 2
    _, u_hat, v_hat = _frame(resp.theta_i_rad, resp.phi_i_rad)
    fac = _obliquity_factor("rr", resp.theta_i_rad, ex, ey, AL, u_hat, v_hat)
    return fac * s / (wavelength**2 * fld.area_w_m2)


def _cuts(theta_i, half=0.08, n=33):
    """In-plane and cross-plane cuts through the specular direction."""
    t = np.linspace(-half, half, n)
    ex = np.concatenate([-math.sin(theta_i) + t, np.full(n, -math.sin(theta_i))])
    ey = np.concatenate([np.zeros(n), t])
    return ex, ey


@pytest.fixture(scope="module")
def patch():
    hm = _surface()
    return FrequencyResponse.compute(hm, theta_i_rad=TI, wavelength_range_m=(WL, WL))


#: 64 um patch, 0.6 um: the edge phase is 2 rad at s = pi a^2 / (2 lambda) = 2.68 mm
NEAR = math.pi * (32e-6) ** 2 / (WL * 2.0)


def test_edge_phase_of_the_readme_case_is_1_5_rad():
    phase = cv.edge_phase((102e-6, 102e-6), theta_i_rad=0.0, phi_i_rad=0.0,
                          wavelength_m=550e-9, distance_m=0.01)
    assert phase == pytest.approx(math.pi * 51e-6**2 / (550e-9 * 0.01), rel=1e-12)
    assert phase == pytest.approx(1.486, abs=1e-3)
    # foreshortened along the plane of incidence, not across it
    tilted = cv.edge_phase((102e-6, 10e-6), theta_i_rad=math.radians(60), phi_i_rad=0.0,
                           wavelength_m=550e-9, distance_m=0.01)
    assert tilted == pytest.approx(0.25 * phase, rel=1e-12)


def test_curvature_phase_is_the_paraxial_spherical_wave():
    """k|Omega' x r|^2/2s is the quadratic term of k|s Omega' - r| minus its linear part."""
    s, lam = 2e-3, 0.5e-6
    th, ph = math.radians(35), math.radians(25)
    p = cv.curvature_phase((9, 11), 2e-6, 3e-6, theta_i_rad=th, phi_i_rad=ph,
                           wavelength_m=lam, distance_m=s)
    x = (np.arange(11) - 5) * 2e-6
    y = (np.arange(9) - 4) * 3e-6
    xx, yy = np.meshgrid(x, y)
    om = np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
    k = 2 * math.pi / lam
    exact = k * (np.sqrt((s * om[0] - xx) ** 2 + (s * om[1] - yy) ** 2 + (s * om[2]) ** 2)
                 - s + om[0] * xx + om[1] * yy)
    # the remainder is the cubic term k (Omega'.r)|Omega' x r|^2 / 2 s^2
    rmax = math.hypot(10e-6, 12e-6)
    assert np.abs(p - exact).max() <= k * rmax**3 / (2 * s * s)
    assert np.abs(p - exact).max() < 0.02 * np.abs(exact).max()


def test_auto_applies_only_where_the_phase_and_the_spread_matter():
    kw = dict(size_m=(64e-6, 64e-6), theta_i_rad=TI, phi_i_rad=0.0, wavelength_min_m=WL)
    near = cv.curvature_decision("auto", distance_m=NEAR, source_ratio=0.002, **kw)
    assert near.applied and near.phase_edge_rad > 1.5
    far = cv.curvature_decision("auto", distance_m=100 * NEAR, source_ratio=0.002, **kw)
    assert not far.applied and "below the threshold" in far.reason
    just = cv.curvature_decision("auto", distance_m=19 * NEAR, source_ratio=0.3, **kw)
    assert just.applied and just.phase_edge_rad > cv.AUTO_PHASE_RAD  # 2 rad / 19
    assert cv.curvature_decision("on", distance_m=100 * NEAR, source_ratio=0.3, **kw).applied
    assert not cv.curvature_decision("off", distance_m=NEAR, source_ratio=0.0, **kw).applied
    assert not cv.curvature_decision("auto", distance_m=None, source_ratio=0.0, **kw).applied
    with pytest.raises(Exception, match="source distance"):
        cv.curvature_decision("on", distance_m=None, source_ratio=0.0, **kw)
    with pytest.raises(Exception, match="unknown curvature"):
        cv.curvature_decision("sometimes", distance_m=NEAR, source_ratio=0.0, **kw)


def _lobe(resp, ex, ey, ratio, distance, curvature, method="exact"):
    return evaluate(resp, source_ratio=ratio, wavelengths_m=[WL], directions=(ex, ey), eps=AL,
                    method=method, curvature=curvature, source_distance_m=distance)


def test_near_source_agrees_with_the_radiator_sum_only_with_the_curvature(patch):
    """2 rad at the edge, a near-point source (rho/s 0.002, spread a/s six times the source's
    radius): with the curvature the exact route follows the spherical-wave sum direction by
    direction; without it the lobe is tens of per cent off; a source 100x further (0.02 rad)
    needs none. Neglected by the engine here: the cubic phase term (phi_edge (a/s) sin(theta_i)
    = 8e-3 rad), the ball's depth (phi_edge rho/s = 4e-3 rad) and the 1/R amplitude (4e-3):
    a few per cent on intensities down to 1e-3 of the peak."""
    from scatterkit.regime import lobe_regime

    ex, ey = _cuts(TI)
    ratio = 0.002
    hm = _surface()
    for s, warned in ((NEAR, True), (100 * NEAR, False)):  # what the regime attributes say
        _, notes = lobe_regime(hm, TI, [WL], height_rms_m=15e-9, source_radius_m=ratio * s,
                               source_distance_m=s)
        assert any("far field" in n for n in notes) is warned
    ref = _reference(patch, ex, ey, wavelength=WL, radius=ratio * NEAR, distance=NEAR)
    on = _lobe(patch, ex, ey, ratio, NEAR, "on")
    off = _lobe(patch, ex, ey, ratio, NEAR, "off")
    assert on.diagnostics["curvature_applied"] and not off.diagnostics["curvature_applied"]
    sel = ref > 1e-3 * ref.max()
    err_on = np.abs(on.brdf[0] / ref - 1)[sel]
    err_off = np.abs(off.brdf[0] / ref - 1)[sel]
    assert err_on.max() < 0.03
    assert err_off.max() > 0.3
    # 100x further: 0.02 rad, no far-field warning; the far-field lobe is within a few per
    # cent pointwise (the change scales with the phase, ~1 per rad at 1e-3 of the peak)
    far = 100 * NEAR
    ref = _reference(patch, ex, ey, wavelength=WL, radius=ratio * far, distance=far)
    on = _lobe(patch, ex, ey, ratio, far, "on")
    off = _lobe(patch, ex, ey, ratio, far, "off")
    sel = ref > 1e-3 * ref.max()
    assert np.abs(off.brdf[0] / ref - 1)[sel].max() < 0.04
    assert np.abs(on.brdf[0] / ref - 1)[sel].max() < 0.01


def test_a_far_source_gives_the_far_field_lobe_to_1e_10(patch):
    ex, ey = _cuts(TI, n=9)
    for method in ("exact", "levels"):
        on = _lobe(patch, ex, ey, 0.002, 1e9, "on", method)
        off = _lobe(patch, ex, ey, 0.002, 1e9, "off", method)
        assert on.diagnostics["curvature_applied"]
        np.testing.assert_allclose(on.brdf, off.brdf, rtol=1e-10)
        np.testing.assert_allclose(on.albedo, off.albedo, rtol=1e-10)


def test_the_curvature_redistributes_the_specular_lobe_without_changing_the_albedo(patch):
    """Unit modulus: Parseval keeps the power; only the obliquity factor's variation over the
    spread moves the albedo, at second order in a/s = 0.012 (1.4e-4; measured 1.2e-5)."""
    ex, ey = _cuts(TI, n=5)
    for method in ("exact", "levels"):
        on = _lobe(patch, ex, ey, 0.002, NEAR, "on", method)
        off = _lobe(patch, ex, ey, 0.002, NEAR, "off", method)
        assert on.albedo[0] == pytest.approx(off.albedo[0], rel=(32e-6 / NEAR) ** 2)


@pytest.mark.parametrize("phi_deg", [0.0, 40.0])
def test_the_levels_route_with_the_curvature_matches_the_exact_route(patch, phi_deg):
    """phi_i = 0: separable complex window (pointwise series of the coherent part); 40 deg:
    not separable (the grid and the direct lag sums with a Hermitian window autocorrelation)."""
    hm = _surface()
    resp = FrequencyResponse.compute(hm, theta_i_rad=TI, phi_i_rad=math.radians(phi_deg),
                                     wavelength_range_m=(WL, WL))
    c, s = math.cos(math.radians(phi_deg)), math.sin(math.radians(phi_deg))
    t = np.linspace(-0.08, 0.08, 17)
    ex = np.concatenate([-math.sin(TI) * c + t * c, -math.sin(TI) * c - t * s])
    ey = np.concatenate([-math.sin(TI) * s + t * s, -math.sin(TI) * s + t * c])
    fast = _lobe(resp, ex, ey, 0.002, NEAR, "on", "levels")
    exact = _lobe(resp, ex, ey, 0.002, NEAR, "on", "exact")
    assert fast.diagnostics["curvature_applied"]
    rel = np.abs(fast.brdf[0] / exact.brdf[0] - 1)
    sel = exact.brdf[0] > 1e-6 * exact.brdf[0].max()
    assert rel[sel].max() < 0.01
    # the route's own error estimate covers its error at 95 % of the directions (its
    # documented coverage, docs/brdf-accuracy.md; measured 97 % and 100 %)
    assert np.mean(rel[sel] <= fast.rel_error[0][sel]) >= 0.95
    assert fast.albedo[0] == pytest.approx(exact.albedo[0], rel=2e-3)


def test_the_2d_curvature_is_the_flatland_curvature_for_a_profile(patch):
    """A profile h(x) under a point source, phi_i = 0: the field and the curvature phase are
    separable, so in the plane of incidence the 2-D ratio on/off is flatland's ratio times
    the y factor |sum w_y e^{i k y^2/2s}|^2 / |sum w_y|^2, at every angle."""
    from scatterkit import flatland as fl

    n, pitch = 64, 1e-6
    hx = _surface(n=n, pitch=pitch).heights_m[0]
    hm = HeightMap(np.tile(hx, (n, 1)), pitch, pitch)
    resp = FrequencyResponse.compute(hm, theta_i_rad=TI, wavelength_range_m=(WL, WL))
    to = np.linspace(-TI - 0.1, -TI + 0.1, 21)
    ex, ey = np.sin(to), np.zeros(to.size)
    on = _lobe(resp, ex, ey, 0.0, NEAR, "on").brdf[0]
    off = _lobe(resp, ex, ey, 0.0, NEAR, "off").brdf[0]
    prof = resp.field.heights_m[0]
    kw = dict(pitch_m=pitch, source_radius_m=0.0, source_distance_m=NEAR, method="direct",
              polarization="church")
    f_on = fl.flatland_brdf(prof, TI, to, [WL], AL, curvature=True, **kw)[0]
    f_off = fl.flatland_brdf(prof, TI, to, [WL], AL, curvature=False, **kw)[0]
    wy = resp.field.window_y
    y = (np.arange(n) - 0.5 * (n - 1)) * pitch
    k = 2 * math.pi / WL
    cy = abs(np.sum(wy * np.exp(1j * k * y * y / (2 * NEAR)))) ** 2 / np.sum(wy) ** 2
    assert cy < 0.95  # the y factor is far from 1 here
    np.testing.assert_allclose((on / off) / (f_on / f_off), cy, rtol=1e-8)


def test_direct_coherent_sum_of_a_complex_window_with_missing_points():
    """With missing points the curved window is not even, its autocorrelation is Hermitian
    (not real): the direct lag sum must keep Im(A_w) sin(G.d) to give |F{w e^{i phi}}|^2 (37 %
    off without it here)."""
    from scatterkit.lobe.sums import _coherent_direct

    hm = _surface()
    h = hm.heights_m.copy()
    h[5:20, 40:60] = np.nan
    resp = FrequencyResponse.compute(HeightMap(h, hm.pitch_x_m, hm.pitch_y_m), theta_i_rad=TI,
                                     phi_i_rad=math.radians(40), wavelength_range_m=(WL, WL))
    cr = cv.curved_response(resp, WL, NEAR)
    gx, gy = np.linspace(-3e5, 3e5, 7), np.linspace(-2e5, 2e5, 7)
    fld = cr.field
    rows, cols = fld.heights_m.shape
    x = (np.arange(cols) - 0.5 * (cols - 1)) * fld.pitch_x_m
    y = (np.arange(rows) - 0.5 * (rows - 1)) * fld.pitch_y_m
    ref = np.array([abs(np.sum(fld.weights * np.exp(-1j * (a * x[None, :] + b * y[:, None])))
                        * fld.pitch_x_m * fld.pitch_y_m) ** 2
                    for a, b in zip(gx, gy, strict=True)])
    point, _ = _coherent_direct(cr, None, gx, gy, tensor=False)
    grid, _ = _coherent_direct(cr, None, gx, gy, tensor=True)
    np.testing.assert_allclose(point, ref, rtol=1e-10)
    np.testing.assert_allclose(np.diag(grid), ref, rtol=1e-10)
