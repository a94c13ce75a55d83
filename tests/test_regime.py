"""Tests of scatterkit.regime: the committed regime map and its lookup."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scatterkit.errors import ScatterkitValueError
from scatterkit.regime import CLASSES, expected_model_error, regime_table


def _rows(**match):
    return [r for r in regime_table() if all(r[k] == v for k, v in match.items())]


def test_map_covers_the_requested_ranges_for_every_treatment():
    for tr in ("auto", "church", "kirchhoff"):
        rows = _rows(material="pec", treatment=tr)
        sig = {float(r["sigma_over_lambda"]) for r in rows}
        ell = {float(r["ell_over_lambda"]) for r in rows}
        th = {float(r["theta_i_deg"]) for r in rows}
        assert min(sig) <= 0.01 and max(sig) >= 1.0
        assert min(ell) <= 0.5 and max(ell) >= 20.0
        assert min(th) == 0.0 and max(th) >= 85.0
        assert {r["state"] for r in rows} == {"s", "p"}
        assert all(r["class"] in CLASSES for r in rows)
    for r in regime_table():  # the error is the largest of its parts (six significant
        # digits in the file: a ratio just above 1 carries +-5e-6)
        parts = (abs(float(r["energy_ratio"]) - 1), float(r["bin_error"]),
                 float(r["diffuse_error"]))
        assert float(r["model_error"]) == pytest.approx(max(parts), rel=1e-5, abs=1e-5)


def test_lookup_on_a_grid_point_returns_the_worse_polarisation():
    row = _rows(material="pec", treatment="auto", theta_i_deg="30")[0]
    s, e = float(row["sigma_over_lambda"]), float(row["ell_over_lambda"])
    both = [float(r["model_error"]) for r in _rows(material="pec", treatment="auto",
                                                  theta_i_deg="30")
            if float(r["sigma_over_lambda"]) == s and float(r["ell_over_lambda"]) == e]
    est = expected_model_error(s, e, 30.0)
    assert est.inside and est.model_error == pytest.approx(max(both), rel=1e-6)
    assert est.rms_slope == pytest.approx(math.sqrt(2) * s / e)
    one = expected_model_error(s, e, 30.0, state=row["state"])
    assert one.model_error == pytest.approx(float(row["model_error"]), rel=1e-6)


def test_lookup_interpolates_between_grid_points_and_flags_extrapolation():
    a = expected_model_error(0.1, 2.0, 30.0)
    b = expected_model_error(0.1, 2.0, 60.0)
    mid = expected_model_error(0.1, 2.0, 45.0)
    assert min(a.model_error, b.model_error) - 1e-12 <= mid.model_error <= max(
        a.model_error, b.model_error) + 1e-12
    out = expected_model_error(5.0, 2.0, 30.0)
    assert not out.inside and np.isfinite(out.model_error)
    edge = expected_model_error(1.0, 2.0, 30.0)
    assert out.model_error == pytest.approx(edge.model_error)


def test_lookup_rejects_bad_input():
    with pytest.raises(ScatterkitValueError):
        expected_model_error(-0.1, 1.0, 30.0)
    with pytest.raises(ScatterkitValueError):
        expected_model_error(0.1, 1.0, 95.0)
    with pytest.raises(ScatterkitValueError):
        expected_model_error(0.1, 1.0, 30.0, treatment="ssa")


# -- diagnostics of a 2-D lobe ------------------------------------------------------------------
def _gauss(sigma_m, ell_m, n=128, pitch=None, seed=3):
    from scatterkit.synth import gaussian_random_surface

    return gaussian_random_surface((n, n), pitch or ell_m / 6, sigma_m, ell_m, seed=seed)


def test_lobe_regime_measures_the_gaussian_parameters():
    from scatterkit.regime import lobe_regime

    hm = _gauss(20e-9, 2e-6, n=256)
    lam = np.array([0.4e-6, 0.7e-6])
    attrs, notes = lobe_regime(hm, math.radians(30), lam, height_rms_m=20e-9,
                               source_radius_m=8e-3, source_distance_m=0.3)
    # the 1/e length of the autocorrelation is the l of sigma^2 exp(-tau^2 / l^2)
    assert attrs["regime_correlation_length_m"] == pytest.approx(2e-6, rel=0.15)
    assert attrs["regime_rayleigh_parameter"] == pytest.approx(
        4 * math.pi * 20e-9 * math.cos(math.radians(30)) / 0.4e-6)
    assert attrs["regime_sigma_over_lambda"] == pytest.approx([20e-9 / 0.7e-6, 20e-9 / 0.4e-6])
    # Sdq, the rms gradient of an isotropic Gaussian surface: 2 sigma / l (sqrt(2) sigma / l
    # per axis, the Gaussian-equivalent slope of the 1-D map)
    assert attrs["regime_rms_slope"] == pytest.approx(2 * 20e-9 / 2e-6, rel=0.2)
    assert attrs["regime_inside_map"] == 1 and attrs["regime_warnings"] == len(notes) == 0


def test_lobe_regime_warns_for_rough_grazing_and_outside_the_map():
    from scatterkit.regime import lobe_regime

    smooth, _ = lobe_regime(_gauss(5e-9, 2e-6), 0.0, [0.5e-6], height_rms_m=5e-9,
                            source_radius_m=8e-3, source_distance_m=0.3)
    rough, notes = lobe_regime(_gauss(0.15e-6, 0.7e-6), math.radians(80), [0.5e-6],
                               height_rms_m=0.15e-6, source_radius_m=8e-3,
                               source_distance_m=0.3)
    assert rough["regime_expected_error"] > 0.20 > smooth["regime_expected_error"]
    assert any("expected error" in n for n in notes)
    out, notes = lobe_regime(_gauss(2e-6, 4e-6), 0.0, [0.5e-6], height_rms_m=2e-6,
                             source_radius_m=8e-3, source_distance_m=0.3)
    assert out["regime_inside_map"] == 0 and any("outside" in n for n in notes)
    assert out["regime_warnings"] == len(notes)


def test_lobe_regime_far_field_check():
    """A 102 um patch 1 cm from a 0.2 mm source: the curvature phase at the edge is
    pi a^2 / (lambda s) = 1.5 rad at 550 nm and the incidence spreads over a/s, a quarter of
    the source's angular radius: warned. At 30 cm it is 0.05 rad: not."""
    from scatterkit import HeightMap
    from scatterkit.regime import lobe_regime

    rng = np.random.default_rng(0)
    hm = HeightMap(rng.normal(0, 5e-9, (64, 64)), 102e-6 / 64, 102e-6 / 64)
    near, notes = lobe_regime(hm, 0.0, [550e-9], height_rms_m=5e-9, source_radius_m=0.2e-3,
                              source_distance_m=0.01)
    assert near["regime_curvature_phase_rad"] == pytest.approx(
        math.pi * 51e-6**2 / (550e-9 * 0.01))
    assert any("far field" in n for n in notes)
    _far, notes = lobe_regime(hm, 0.0, [550e-9], height_rms_m=5e-9, source_radius_m=0.2e-3,
                             source_distance_m=0.3)
    assert not any("far field" in n for n in notes)


# -- energy of the 2-D lobe (white furnace) -----------------------------------------------------
def test_rough_aluminium_at_grazing_incidence_reflects_no_more_than_it_receives():
    """The issue's case (Gaussian aluminium, rms slope 0.3, 80 deg, near-point source): Church's
    factor alone gives an albedo above 1; its white-furnace lobe stays below 1 (within 0.5 %)
    with the correction counted, warned and stored (the default treatment, "auto", in
    tests/test_lobe_treatment.py)."""
    import warnings

    import scatterkit
    from scatterkit.regime import RegimeWarning
    from scatterkit.source import NaturalSource
    from scatterkit.synth import gaussian_random_surface

    hm = gaussian_random_surface((128, 128), 0.1e-6, 0.15e-6, 0.7e-6, seed=2)
    src = NaturalSource(radius_m=1e-4, distance_m=1.0, theta_i_rad=math.radians(80))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = scatterkit.brdf(hm, src, material="aluminium", wavelengths=[550e-9],
                             resolution=16, polarization="church")
    raw = scatterkit.brdf(hm, src, material="aluminium", wavelengths=[550e-9], resolution=16,
                          normalise_energy=False, polarization="church")
    assert float(raw.albedo[0]) > 1.0  # Church's factor beyond its validity
    assert float(ds.albedo[0]) <= 1.005
    assert float(ds.white_albedo[0]) > 1.0 and ds.attrs["energy_normalised_wavelengths"] == 1
    assert float(ds.energy_normalisation[0]) == pytest.approx(
        float(raw.albedo[0]) / float(ds.albedo[0]), rel=1e-9)
    assert ds.attrs["albedo_above_one_count"] == 0
    regime = [w for w in caught if issubclass(w.category, RegimeWarning)]
    assert any("energy" in str(w.message) for w in regime)
    assert ds.attrs["regime_class"] == "fails" and ds.attrs["regime_warnings"] == len(regime)
    from scatterkit.lobe import lobe_summary

    text = lobe_summary(ds)
    assert "energy: Church's factor" in text and "regime: expected model error" in text


def test_flat_mirror_keeps_the_fresnel_reflectance_under_the_normalisation():
    """A flat mirror under a source of angular radius 0.05: Church's factor varies over the
    source image and gives R (1 + 7e-4) (physics.md 5.4(a)), within the engine's accuracy
    target: reported in white_albedo, not corrected. A tiny patch (a few wavelengths, its
    window diffracting over the hemisphere) is corrected to the facet Fresnel energy (Church's
    treatment and its white furnace)."""
    import scatterkit
    from scatterkit import HeightMap
    from scatterkit.materials import Material
    from scatterkit.polarization import fresnel_reflectance
    from scatterkit.regime import ENERGY_TOLERANCE
    from scatterkit.source import NaturalSource

    eps = complex(Material.resolve("aluminium").index(np.array([0.5e-6]))[0]) ** 2
    r = float(fresnel_reflectance(math.radians(40), eps))
    src = NaturalSource(radius_m=5e-3, distance_m=0.1, theta_i_rad=math.radians(40))
    with pytest.warns(Warning):
        ds = scatterkit.brdf(HeightMap(np.zeros((128, 128)), 0.5e-6, 0.5e-6), src,
                             material="aluminium", wavelengths=[0.5e-6], resolution=16,
                             polarization="church")
    assert 1.0 < float(ds.white_albedo[0]) < 1.0 + ENERGY_TOLERANCE
    assert float(ds.energy_normalisation[0]) == 1.0
    assert float(ds.albedo[0]) / r == pytest.approx(1.0007, abs=3e-4)
    tiny = HeightMap(np.zeros((64, 64)), 1.0e-6 / 64, 1.0e-6 / 64)  # 2 wavelengths
    with pytest.warns(Warning):
        ds = scatterkit.brdf(tiny, NaturalSource(8e-3, 0.3, theta_i_rad=0.0),
                             material="aluminium", wavelengths=[0.5e-6], resolution=16,
                             polarization="church")
    r0 = float(fresnel_reflectance(0.0, eps))
    assert float(ds.white_albedo[0]) > 1.0 + ENERGY_TOLERANCE
    assert float(ds.albedo[0]) <= 1.0 and float(ds.albedo[0]) == pytest.approx(r0, rel=0.03)


def test_far_field_warning_says_whether_the_curvature_was_applied():
    from scatterkit import HeightMap
    from scatterkit.regime import lobe_regime

    rng = np.random.default_rng(0)
    hm = HeightMap(rng.normal(0, 5e-9, (64, 64)), 102e-6 / 64, 102e-6 / 64)
    kw = dict(height_rms_m=5e-9, source_radius_m=0.2e-3, source_distance_m=0.01)
    for applied, words in ((True, "the lobe carries it"), (False, "the model neglects it"),
                           (None, "the model neglects it")):
        _, notes = lobe_regime(hm, 0.0, [550e-9], curvature_applied=applied, **kw)
        assert any("far field" in n and words in n for n in notes)
