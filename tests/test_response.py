"""Tests of the source-independent frequency response (scatterkit.response, scatterkit._kernels)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scatterkit import _fft, _kernels, synth
from scatterkit.errors import ScatterkitValueError
from scatterkit.heightmap import HeightMap
from scatterkit.response import FrequencyResponse, phase_step_for, prepare_field


def _resp(hm, **kw):
    args = {"theta_i_rad": math.radians(30), "wavelength_range_m": (0.4e-6, 0.7e-6)} | kw
    return FrequencyResponse.compute(hm, **args)


def test_transmission_spectrum_is_the_sampled_fourier_transform():
    hm = synth.gaussian_random_surface((20, 28), (0.1e-6, 0.15e-6), 30e-9, 0.5e-6, seed=3)
    resp = _resp(hm)
    fld = resp.field
    gamma = 2.0e7
    spec = resp.transmission_spectrum(gamma)
    my, mx = resp.fft_shape
    p, q = 3, my - 2  # a positive x and a negative y frequency
    fx = _fft.fftfreq(mx, fld.pitch_x_m)[p]
    fy = _fft.fftfreq(my, fld.pitch_y_m)[q]
    rows, cols = fld.heights_m.shape
    y, x = np.mgrid[0:rows, 0:cols]
    t = fld.weights * np.exp(-1j * gamma * fld.heights_m)
    direct = np.sum(t * np.exp(-2j * math.pi * (fx * x * fld.pitch_x_m + fy * y * fld.pitch_y_m)))
    direct *= fld.pitch_x_m * fld.pitch_y_m
    # complex128: round-off ~1e-16 of the largest term (float32 would give ~1e-7 and fail)
    assert complex(spec[q, p]) == pytest.approx(direct, rel=1e-10,
                                                abs=1e-13 * float(abs(spec).max()))


def test_autocorrelation_at_zero_lag_is_the_window_energy():
    hm = synth.gaussian_random_surface((32, 32), 0.1e-6, 20e-9, 0.5e-6, seed=1)
    resp = _resp(hm)
    fld = resp.field
    a0 = resp.autocorrelation(0)[0, 0]
    # A(0) = sum |t|^2 dx^2 dy^2 (Parseval), independent of gamma: A_w times the cell area
    expect = fld.area_w_m2 * fld.pitch_x_m * fld.pitch_y_m
    assert a0.real == pytest.approx(expect, rel=1e-12)
    assert abs(a0.imag) < 1e-13 * expect


def test_hermitian_fft_of_the_half_plane_returns_the_power_spectrum():
    hm = synth.gaussian_random_surface((24, 24), 0.1e-6, 40e-9, 0.5e-6, seed=2)
    resp = _resp(hm)
    j = 2
    spec = resp.transmission_spectrum(float(resp.gamma_levels_per_m[j]))
    power = np.abs(spec) ** 2
    back = _fft.hfft2(resp.autocorrelation(j), s=resp.fft_shape)
    assert np.allclose(back, power, rtol=0, atol=1e-13 * power.max())


def test_levels_cover_the_gamma_range_with_a_full_cubic_stencil():
    hm = synth.gaussian_random_surface((32, 32), 0.1e-6, 50e-9, 0.5e-6, seed=0)
    resp = _resp(hm)
    lv = resp.gamma_levels_per_m
    gmin = 2 * math.pi / 0.7e-6 * math.cos(math.radians(30))
    gmax = 2 * math.pi / 0.4e-6 * (1 + math.cos(math.radians(30)))
    assert lv[1] == pytest.approx(gmin)
    assert lv[-3] >= gmax * (1 - 1e-12)
    assert np.allclose(np.diff(lv), resp.gamma_step_per_m)
    assert resp.gamma_step_per_m * resp.field.sigma4_m <= phase_step_for(0.01) * (1 + 1e-12)


def test_phase_step_shrinks_with_the_tolerance():
    assert phase_step_for(0.01) == pytest.approx(0.18)
    assert phase_step_for(0.0001) == pytest.approx(0.18 * 0.1**0.5)
    with pytest.raises(ScatterkitValueError):
        phase_step_for(0.0)


def test_coherent_mean_of_gaussian_heights_is_the_characteristic_function():
    hm = synth.gaussian_random_surface((256, 256), 0.25e-6, 20e-9, 1e-6, seed=5)
    resp = _resp(hm)
    sigma = resp.field.sigma_m
    for gamma in (5e6, 2e7):
        c = resp.coherent_mean(gamma)
        # |<exp(-i gamma h)>| = exp(-gamma^2 sigma^2 / 2) for Gaussian heights (sample sigma)
        assert abs(c) == pytest.approx(math.exp(-0.5 * (gamma * sigma) ** 2), rel=2e-3)


def test_lag_radius_foreshortens_along_the_plane_of_incidence():
    hm = HeightMap(np.zeros((8, 8)), 1e-6, 1e-6)
    resp = FrequencyResponse.compute(hm, theta_i_rad=math.radians(60),
                                     phi_i_rad=0.0, wavelength_range_m=(0.5e-6, 0.5e-6))
    rad = resp.lag_radius()
    assert rad[0, 1] == pytest.approx(0.5e-6, rel=1e-6)  # x lag of 1 um seen at 60 deg
    assert rad[1, 0] == pytest.approx(1e-6, rel=1e-6)  # y lag, across the plane
    rot = FrequencyResponse.compute(hm, theta_i_rad=math.radians(60), phi_i_rad=math.pi / 2,
                                    wavelength_range_m=(0.5e-6, 0.5e-6)).lag_radius()
    assert rot[0, 1] == pytest.approx(1e-6, rel=1e-6)
    assert rot[1, 0] == pytest.approx(0.5e-6, rel=1e-6)


def test_prepared_field_is_levelled_centred_and_weighted():
    _y, x = np.mgrid[0:32, 0:32] * 0.1e-6
    h = 0.02 * x + 1e-6 + 5e-9 * np.sin(2 * np.pi * x / 0.8e-6)
    h[3, 4] = np.nan
    fld = prepare_field(HeightMap(h, 0.1e-6, 0.1e-6), gamma_max_per_m=3e7)
    assert fld.weights[3, 4] == 0.0
    on = fld.weights > 0
    assert fld.heights_m[on].max() == pytest.approx(-fld.heights_m[on].min(), rel=1e-9)
    assert fld.half_range_m < 8e-9  # the tilt and the offset are gone
    assert fld.area_w_m2 == pytest.approx(0.01e-12 * np.sum(fld.weights**2))


def test_memory_limit_switches_to_recomputing_levels():
    hm = synth.gaussian_random_surface((32, 32), 0.1e-6, 50e-9, 0.5e-6, seed=0)
    resp = _resp(hm, memory_limit_bytes=1.0)
    assert not resp.keep and resp.level_nbytes == 0
    a = resp.autocorrelation(1)
    b = _resp(hm).autocorrelation(1)
    assert np.array_equal(a, b) and resp.level_nbytes == 0


@pytest.mark.skipif(not _kernels.HAVE_NUMBA,
                    reason="numba absent or SCATTERKIT_NO_NUMBA set: no compiled kernel to compare")
def test_compiled_kernels_match_their_numpy_twins():
    rng = np.random.default_rng(0)
    my, mx = 12, 10
    smooth = rng.random((my, mx)).astype(np.float32)
    rows = np.array([9, 10, 11, 0, 1])
    cols = np.array([8, 9, 0, 1])
    j1 = rng.integers(0, 5, (5, 4)).astype(np.int32)
    lw = rng.random((4, 5, 4)).astype(np.float32)
    a = np.zeros((5, 4), np.float32)
    b = np.zeros((5, 4), np.float32)
    for level in range(7):
        _kernels.accumulate_level(a, smooth, rows, cols, j1, lw, level)
        _kernels._accumulate_numpy(b, smooth, rows, cols, j1, lw, level)
    assert np.allclose(a, b, rtol=1e-6)
    smooth64 = smooth.astype(float)
    lw64 = lw.astype(float)
    j1 = np.clip(j1, 1, 4).astype(np.int32)
    a, b = np.zeros((5, 4)), np.zeros((5, 4))
    da, db = np.zeros((5, 4)), np.zeros((5, 4))
    for level in range(8):
        _kernels.accumulate_level_with_error(a, da, smooth64, rows, cols, j1, lw64, level)
        _kernels._accumulate_err_numpy(b, db, smooth64, rows, cols, j1, lw64, level)
    assert np.allclose(a, b, rtol=1e-12) and np.allclose(da, db, rtol=1e-12)
    # the fourth difference of a cubic in the level index vanishes
    cubic = np.zeros((8, my, mx))
    for level in range(8):
        cubic[level] = 0.3 * level**3 - level**2 + 2.0
    d4 = np.zeros((5, 4))
    for level in range(8):
        _kernels.accumulate_level_with_error(np.zeros((5, 4)), d4, cubic[level], rows, cols, j1,
                                             lw64, level)
    assert np.allclose(d4, 0.0, atol=1e-9)
    acorr = (rng.random((4, 3)) + 1j * rng.random((4, 3))).astype(np.complex64)
    mu = rng.random((4, 3)).astype(np.float32)
    assert np.allclose(_kernels.scale_by_coherence(acorr, mu, np.empty_like(acorr)), acorr * mu)
    table = np.linspace(0, 1, 11, dtype=np.float32) ** 2
    radius = np.array([[0.0, 0.25], [0.5, 0.95]], dtype=np.float32)
    got = _kernels.tabulated(radius, 1.0, table, 0.1)
    assert np.allclose(got, np.interp(radius, np.linspace(0, 1, 11), table), atol=1e-6)


def test_compiled_float64_kernels_match_their_closed_forms():
    from scatterkit.source import _mu_ball

    rng = np.random.default_rng(1)
    # the coherence function on both sides of the series limit (b = 0.1) and far out
    radius = np.concatenate([[0.0, 0.0999, 0.1, 0.1001], rng.uniform(0, 40, 60)]).reshape(8, 8)
    assert np.allclose(_kernels.mu_ball(radius, 1.0), _mu_ball(radius), rtol=1e-14, atol=1e-16)
    # the residual power 2 Re(conj(c W) D) + |D|^2 and its sum of squares
    d = rng.normal(size=(6, 5)) + 1j * rng.normal(size=(6, 5))
    w = rng.normal(size=(6, 5)) + 1j * rng.normal(size=(6, 5))
    c = 0.3 - 0.7j
    power, ss = _kernels.residual_power(d, w, c)
    expected = np.abs(c * w + d) ** 2 - np.abs(c * w) ** 2
    assert np.allclose(power, expected, rtol=1e-13, atol=1e-13)
    assert ss == pytest.approx(float(np.sum(expected**2)), rel=1e-13)
    # the coherent sums sum_n w2_n exp(-i gamma h_n)
    h, w2 = rng.normal(size=(7, 9)) * 1e-7, rng.random((7, 9))
    g = np.array([0.0, 1e7, 3.3e7])
    want = np.array([np.sum(w2 * np.exp(-1j * gi * h)) for gi in g])
    assert np.allclose(_kernels.coherent_sums(h, w2, g), want, rtol=1e-13)


def test_padded_fft_and_pruned_row_transform_equal_the_full_transforms():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(30, 20)) + 1j * rng.normal(size=(30, 20))
    assert np.allclose(_fft.fft2_padded(x, (64, 48)), np.fft.fft2(x, s=(64, 48)),
                       rtol=0, atol=1e-12 * np.abs(x).sum())
    # a half plane whose columns beyond the first 9 are zero, given with only those 9
    half = np.zeros((80, 33), complex)
    half[:, :9] = rng.normal(size=(80, 9)) + 1j * rng.normal(size=(80, 9))
    rows = np.array([3, 40, 79])
    got = _fft.hfft2_rows(half[:, :9], (80, 64), rows)
    assert np.allclose(got, _fft.hfft2(half, (80, 64))[rows], rtol=0, atol=1e-12)
    # in place on a scratch copy (the route's buffers): the same values bit for bit
    scratch = np.ascontiguousarray(half[:, :9])
    assert np.array_equal(_fft.hfft2_rows(scratch, (80, 64), rows, overwrite_x=True), got)


def test_coherent_part_and_residual_add_up_to_the_full_autocorrelation():
    hm = synth.gaussian_random_surface((24, 24), 0.1e-6, 20e-9, 0.5e-6, seed=4)
    resp = _resp(hm)
    j = 3
    gamma = float(resp.gamma_levels_per_m[j])
    spec = resp.transmission_spectrum(gamma)
    full = _fft.ihfft2(np.abs(spec) ** 2)
    c = complex(resp.coherent_mean(gamma))
    sum_parts = resp.residual_autocorrelation(j) + abs(c) ** 2 * resp.window_autocorrelation()
    assert np.allclose(sum_parts, full, rtol=0, atol=1e-13 * np.abs(full).max())
    # the residual field is orthogonal to the window: no power at zero lag from the cross term
    w = resp.window_spectrum()
    d = spec - c * w
    assert abs(np.vdot(w, d)) < 1e-12 * np.vdot(w, w).real


def test_coherent_mean_table_matches_the_direct_sum_within_its_bound():
    for rms in (5e-9, 0.2e-6):
        hm = synth.gaussian_random_surface((64, 64), 0.1e-6, rms, 1e-6, seed=1)
        resp = _resp(hm)
        g = np.linspace(resp.gamma_levels_per_m[1], resp.gamma_levels_per_m[-3], 41)
        c, bound = resp.coherent_mean_at(g)
        direct = resp.coherent_mean(g)
        assert np.max(np.abs(c - direct)) <= bound < 1e-6
