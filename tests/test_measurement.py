"""Tests of scatterkit.measurement: sensor readings (Def. 7.1), relative XYZ and sRGB."""

from __future__ import annotations

import numpy as np
import pytest

from scatterkit.errors import ScatterkitValueError
from scatterkit.measurement import (
    brdf_luminance,
    brdf_to_srgb,
    brdf_to_xyz,
    radiance_from_brdf,
    responsivity_weights,
    sensor_reading,
    xyz_to_srgb,
)
from scatterkit.polarization import apply_jones, natural_light
from scatterkit.source import solid_angle
from scatterkit.spectra import SpectralSampling, Spectrum

S32 = SpectralSampling.uniform()
WHITE = np.full(S32.size, 1 / np.pi)


def test_d65_white_lambertian_maps_to_srgb_one_one_one():
    rgb = brdf_to_srgb(WHITE, S32, "D65", clip=False)
    np.testing.assert_allclose(rgb, 1.0, atol=1e-3)
    lin = brdf_to_srgb(WHITE, S32, "D65", encode=False, clip=False)
    np.testing.assert_allclose(lin, 1.0, atol=1e-3)


def test_white_lambertian_xyz_is_the_d65_white_point():
    xyz = brdf_to_xyz(WHITE, S32, "D65")
    assert xyz[1] == pytest.approx(1.0, rel=1e-14)
    np.testing.assert_allclose(xyz, [0.95047, 1.0, 1.08883], atol=1e-3)
    fine = SpectralSampling.uniform(360e-9, 780e-9, 420)
    np.testing.assert_allclose(
        brdf_to_xyz(np.full(420, 1 / np.pi), fine, "D65"), [0.95047, 1.0, 1.08883], atol=2e-4
    )


def test_white_under_illuminant_a_has_the_a_white_point():
    xyz = brdf_to_xyz(np.full(420, 1 / np.pi), SpectralSampling.uniform(360e-9, 780e-9, 420), "A")
    np.testing.assert_allclose(xyz, [1.09850, 1.0, 0.35585], atol=2e-3)


def test_xyz_is_linear_and_broadcasts_over_leading_axes():
    rng = np.random.default_rng(1)
    f = rng.uniform(0, 1, (4, 3, S32.size))
    xyz = brdf_to_xyz(f, S32)
    assert xyz.shape == (4, 3, 3)
    np.testing.assert_allclose(brdf_to_xyz(2 * f, S32), 2 * xyz, rtol=1e-14)
    lum = brdf_luminance(f, S32)
    np.testing.assert_allclose(lum, xyz[..., 1] / np.pi)
    assert brdf_luminance(np.full(S32.size, 0.7), S32) == pytest.approx(0.7, rel=1e-14)


def test_nan_in_one_bin_gives_nan_colour_and_wrong_length_raises():
    f = WHITE.copy()
    f[5] = np.nan
    assert np.all(np.isnan(brdf_to_xyz(f, S32)))
    with pytest.raises(ScatterkitValueError, match="32"):
        brdf_to_xyz(np.ones(31), S32)
    with pytest.raises(ScatterkitValueError):
        xyz_to_srgb(np.ones(4))


def test_srgb_encoding_is_the_iec_piecewise_curve():
    x = np.array([0.001, 0.0031308, 0.2, 0.9])
    enc = xyz_to_srgb(np.stack([x, x, x], -1) @ np.linalg.inv(
        np.array([[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415],
                  [0.0557, -0.204, 1.057]])).T, encode=True)
    ref = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    np.testing.assert_allclose(enc, np.stack([ref] * 3, -1), atol=1e-4)


def test_clip_limits_specular_highlights():
    rgb = brdf_to_srgb(50 * WHITE, S32, exposure=1.0, clip=True)
    np.testing.assert_allclose(rgb, 1.0)
    rgb = brdf_to_srgb(50 * WHITE, S32, exposure=1 / 50, clip=False)
    np.testing.assert_allclose(rgb, 1.0, atol=1e-3)


def test_sensor_reading_is_the_responsivity_weighted_trace():
    s = SpectralSampling.uniform(400e-9, 700e-9, 3)
    lm = natural_light(np.array([[1.0, 2.0, 3.0], [4.0, 5.0, np.nan]]))
    w = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(sensor_reading(lm, w)[0], 1.4)
    assert np.isnan(sensor_reading(lm, w)[1])
    # polarisation-blind: a rotation of the basis does not change the reading
    r = np.array([[np.cos(0.3), np.sin(0.3)], [-np.sin(0.3), np.cos(0.3)]])
    np.testing.assert_allclose(sensor_reading(apply_jones(r, lm[:1]), w), 1.4)
    with pytest.raises(ScatterkitValueError):
        sensor_reading(lm, np.ones(2))
    flat = Spectrum.from_arrays([360e-9, 830e-9], [1.0, 1.0])
    np.testing.assert_allclose(responsivity_weights(s, flat), s.widths_m)


def test_radiance_from_brdf_is_f_l_theta_cos():
    th = np.radians([0.0, 60.0])
    sa = solid_angle(6.96e8, 1.495979e11)
    lo = radiance_from_brdf(1 / np.pi, 1.0, sa, th)
    np.testing.assert_allclose(lo, sa * np.cos(th) / np.pi)
    with pytest.raises(ScatterkitValueError):
        radiance_from_brdf(1.0, 1.0, 1.0, -0.1)
