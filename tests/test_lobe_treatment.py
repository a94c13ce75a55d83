"""Polarisation treatments of the 2-D engine (issue 15): church, kirchhoff and their bridge.

Each test names the property it checks: Church's factor is the engine's unchanged; the
tangent-plane treatment reduces to Fresnel for a mirror and keeps a rough conductor's energy;
in the plane of incidence the 2-D factors are flatland's; rough aluminium at grazing incidence
reflects no more than it receives with the default treatment; the levels route agrees with the
brute-force one for every treatment.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import scatterkit
from scatterkit import synth, treatment
from scatterkit.errors import SamplingWarning, ScatterkitValueError
from scatterkit.heightmap import HeightMap, window_2d
from scatterkit.lobe import evaluate
from scatterkit.lobe.grid import _frame, _obliquity_factor
from scatterkit.polarization import (
    azimuthal_correlation,
    fresnel_reflectance,
    shadowing_masking,
    smith_lambda,
)
from scatterkit.regime import PEC_EPS
from scatterkit.response import FrequencyResponse
from scatterkit.source import NaturalSource

AL = complex(0.958, 6.69)
EPS_AL = AL**2


def _response(hm, theta_deg, wl=(0.55e-6, 0.55e-6), **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SamplingWarning)
        return FrequencyResponse.compute(hm, theta_i_rad=math.radians(theta_deg),
                                         wavelength_range_m=wl, **kw)


def _hemisphere(n=64, r_max=0.995):
    c = -1.0 + (np.arange(n) + 0.5) * 2.0 / n
    uu, vv = np.meshgrid(c, c)
    keep = uu**2 + vv**2 < r_max**2
    return uu[keep], vv[keep]


# -- (a) Church's factor is the engine's --------------------------------------------------------
def test_church_factor_of_the_registry_is_the_engines_obliquity_factor():
    ex, ey = _hemisphere(48)
    for theta_deg, phi_deg in ((0.0, 0.0), (35.0, 20.0), (80.0, -110.0)):
        ti, pi_ = math.radians(theta_deg), math.radians(phi_deg)
        _, u_hat, v_hat = _frame(ti, pi_)
        theta_o, phi_o = treatment.outgoing_angles(ex, ey, u_hat, v_hat)
        for eps in (EPS_AL, PEC_EPS, 2.25 + 0j):
            church, _ = treatment.factors_3d(ti, theta_o, phi_o, eps)
            engine = _obliquity_factor("rr", ti, ex, ey, eps, u_hat, v_hat)
            np.testing.assert_allclose(church, engine, rtol=1e-12, atol=0)


def test_church_treatment_is_the_default_of_evaluate_bit_for_bit():
    hm = synth.gaussian_random_surface((64, 64), 0.1e-6, 0.05e-6, 0.5e-6, seed=4)
    resp = _response(hm, 30)
    ex, ey = _hemisphere(24)
    kw = dict(source_ratio=0.01, wavelengths_m=[0.55e-6], directions=(ex, ey), eps=EPS_AL)
    a = evaluate(resp, **kw)
    b = evaluate(resp, polarization="church", **kw)
    assert np.array_equal(a.brdf, b.brdf, equal_nan=True)
    assert np.array_equal(a.albedo, b.albedo)


def test_unknown_treatment_is_one_clear_error_listing_the_valid_ones():
    hm = HeightMap(np.zeros((32, 32)), 0.5e-6, 0.5e-6)
    resp = _response(hm, 30)
    with pytest.raises(ScatterkitValueError, match="auto, church, kirchhoff"):
        evaluate(resp, source_ratio=0.0, wavelengths_m=[0.55e-6],
                 directions=(np.zeros(1), np.zeros(1)), eps=EPS_AL, polarization="fresnel")
    src = NaturalSource(radius_m=1e-4, distance_m=1.0, theta_i_rad=0.5)
    with pytest.raises(ScatterkitValueError, match="auto, church, kirchhoff"):
        scatterkit.brdf(hm, src, wavelengths=[0.55e-6], resolution=8, polarization="mie")


# -- (b) Kirchhoff: the mirror limit and a rough conductor's energy -------------------------------
@pytest.mark.parametrize("polarization", ["kirchhoff", "auto"])
def test_flat_mirror_albedo_is_fresnel_for_every_treatment(polarization):
    hm = HeightMap(np.zeros((256, 256)), 0.5e-6, 0.5e-6)
    resp = _response(hm, 40, wl=(0.5e-6, 0.5e-6))
    r = float(fresnel_reflectance(math.radians(40), EPS_AL))
    u = np.linspace(-math.sin(math.radians(40)) - 0.1, -math.sin(math.radians(40)) + 0.1, 41)
    uu, vv = np.meshgrid(u, u + math.sin(math.radians(40)))
    lobe = evaluate(resp, source_ratio=0.0, wavelengths_m=[0.5e-6],
                    directions=(uu.ravel(), vv.ravel()), eps=EPS_AL, polarization=polarization)
    # Hann window: the coherent specular lobe integrates to R to the window's leakage, 1e-4;
    # the facet of every direction of the beam is within 0.2 deg of the mean plane
    assert lobe.albedo[0] / r == pytest.approx(1.0, abs=2e-4)
    church = evaluate(resp, source_ratio=0.0, wavelengths_m=[0.5e-6],
                      directions=(uu.ravel(), vv.ravel()), eps=EPS_AL)
    # at the peak the three factors are R(theta_i) (K = 1, G = 1 on a flat surface)
    peak = int(np.nanargmax(church.brdf[0]))
    assert lobe.brdf[0, peak] == pytest.approx(church.brdf[0, peak], rel=1e-6)


def test_rough_perfect_conductor_keeps_its_energy_with_the_tangent_plane_factor():
    # Gaussian, sigma 0.15 um, l 0.7 um (rms slope 0.3), 30 deg, 550 nm, near-point source
    hm = synth.gaussian_random_surface((128, 128), 0.1e-6, 0.15e-6, 0.7e-6, seed=2)
    resp = _response(hm, 30)
    ex, ey = _hemisphere(16)
    kw = dict(source_ratio=1e-4, wavelengths_m=[0.55e-6], directions=(ex, ey), eps=PEC_EPS)
    raw = evaluate(resp, polarization="kirchhoff", **kw)
    # single tangent-plane scattering with shadowing: light on shadowed facets and facets
    # aimed below the horizon is missing (measured 0.92 at rms slope 0.3, 30 deg), none added
    assert 0.85 < float(raw.albedo[0]) <= 1.0
    comp = evaluate(resp, polarization="kirchhoff", normalise_energy=True, **kw)
    assert float(comp.albedo[0]) == pytest.approx(1.0, abs=1e-9)
    assert float(comp.diagnostics["energy_compensation"][0]) == pytest.approx(
        1.0 / float(raw.albedo[0]), rel=1e-9)


# -- (c) in the plane of incidence the 2-D factors are flatland's --------------------------------
def _corrugated(nx=256, ny=8, seed=5):
    prof = synth.gaussian_random_surface((8, nx), 0.1e-6, 0.2e-6, 0.7e-6, seed=seed)
    h = np.repeat(prof.heights_m[:1], ny, axis=0)
    return h, 0.1e-6


def test_in_plane_factors_and_shadowing_agree_with_flatland():
    h, dx = _corrugated()
    w = window_2d(h.shape, "hann")
    wx = window_2d((1, h.shape[1]), "hann")[0]
    shadow = treatment.SurfaceShadowing(h, w, dx, dx, azimuth0_rad=0.0)
    slopes = np.gradient(h[0], dx)
    to = np.radians(np.linspace(-89.0, 89.0, 357))  # signed, flatland's convention
    ex, ey = np.sin(to), np.zeros_like(to)
    for theta_deg in (0.0, 30.0, 60.0, 80.0):
        ti = math.radians(theta_deg)
        # factors: the 2-D ones at phi_o = 0 / pi are the natural mean of flatland's s and p
        _, u_hat, v_hat = _frame(ti, 0.0)
        theta_o, phi_o = treatment.outgoing_angles(ex, ey, u_hat, v_hat)
        for eps in (EPS_AL, PEC_EPS):
            church, kirch = treatment.factors_3d(ti, theta_o, phi_o, eps)
            fc, fk = treatment.in_plane_factors(ti, to, eps, "natural")
            np.testing.assert_allclose(church, fc, rtol=1e-12)
            np.testing.assert_allclose(kirch, fk, rtol=1e-12)
        # shadowing: Lambda from the same slopes; on the source's side the correlation is
        # flatland's (0); opposite it van Ginneken's 2-D value (0.93) instead of the 1-D 1
        g2 = shadow.factor(ti, 0.0, ex, ey)
        with np.errstate(divide="ignore"):
            lam_i = smith_lambda(1.0 / math.tan(ti) if ti else np.inf, slopes, wx * wx)
            mu_o = 1.0 / np.tan(np.abs(to))
        lam_o = np.where(to > 0, smith_lambda(mu_o, slopes, wx * wx),
                         smith_lambda(mu_o, -slopes, wx * wx))
        ref = shadowing_masking(lam_i, lam_o, np.where(to > 0, 0.0, azimuthal_correlation(np.pi)))
        # the table interpolates E[(m - mu)+] linearly in theta (steps of pi/4096)
        np.testing.assert_allclose(g2, ref, rtol=2e-5)
        flat = treatment.in_plane_shadowing(ti, to, slopes, wx * wx)
        np.testing.assert_allclose(g2[to > 0], flat[to > 0], rtol=2e-5)


def test_broken_shadowing_table_is_detected_by_the_in_plane_check():
    """The in-plane check above fails for a table built from the wrong slopes (sign flipped)."""
    h, dx = _corrugated()
    w = window_2d(h.shape, "hann")
    wx = window_2d((1, h.shape[1]), "hann")[0]
    wrong = treatment.SurfaceShadowing(2.0 * h, w, dx, dx)
    slopes = np.gradient(h[0], dx)
    to = np.radians(np.linspace(5.0, 89.0, 50))
    flat = treatment.in_plane_shadowing(math.radians(60), to, slopes, wx * wx)
    assert not np.allclose(wrong.factor(math.radians(60), 0.0, np.sin(to), 0 * to), flat,
                           rtol=1e-3)


# -- (d) rough aluminium at grazing incidence ------------------------------------------------------
@pytest.mark.parametrize("theta_deg", [75.0, 80.0, 85.0])
def test_rough_aluminium_at_grazing_incidence_reflects_no_more_than_it_receives(theta_deg):
    hm = synth.gaussian_random_surface((128, 128), 0.1e-6, 0.15e-6, 0.7e-6, seed=2)
    src = NaturalSource(radius_m=1e-4, distance_m=1.0, theta_i_rad=math.radians(theta_deg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = scatterkit.brdf(hm, src, material="aluminium", wavelengths=[550e-9],
                             resolution=16)
    assert ds.attrs["polarization_treatment"] == "auto"
    assert float(ds.albedo[0]) <= 1.005
    assert "energy_compensation" in ds and ds.attrs["albedo_above_one_count"] == 0
    from scatterkit.lobe import lobe_summary

    assert "polarisation treatment auto" in lobe_summary(ds)


# -- the two routes agree for every treatment ---------------------------------------------------
@pytest.mark.parametrize("polarization", ["auto", "kirchhoff"])
def test_levels_route_matches_the_exact_route_for_the_treatment(polarization):
    hm = synth.gaussian_random_surface((32, 32), 0.1e-6, 0.08e-6, 0.4e-6, seed=1)
    resp = _response(hm, 40, rtol=1e-3)
    rng = np.random.default_rng(3)
    ex, ey = rng.uniform(-0.7, 0.7, 60), rng.uniform(-0.7, 0.7, 60)
    kw = dict(source_ratio=0.02, wavelengths_m=[0.55e-6], directions=(ex, ey), eps=EPS_AL)
    lobes = {(tr, m): evaluate(resp, method=m, polarization=tr, **kw)
             for tr in (polarization, "church") for m in ("levels", "exact")}
    fast, exact = lobes[(polarization, "levels")], lobes[(polarization, "exact")]
    ok = np.isfinite(exact.brdf[0]) & (exact.brdf[0] > 1e-6 * np.nanmax(exact.brdf[0]))
    rel = np.abs(fast.brdf[0][ok] / exact.brdf[0][ok] - 1.0)
    # the levels route's accuracy target (rtol 1e-3 here) with its safety margin
    assert np.percentile(rel, 95) < 5e-3
    # the hemispherical integrals: the routes' quadratures differ in the last bins before the
    # horizon, where a perfect conductor's p factor grows like 1/cos(theta_o); Church's white
    # albedo measures that difference on this 64 x 64 grid (about 2 %), and the treatment's
    # albedo and energy compensation (which divides by the conductor's lobe) inherit it
    disc = abs(lobes[("church", "levels")].diagnostics["white_albedo"][0]
               / lobes[("church", "exact")].diagnostics["white_albedo"][0] - 1.0)
    assert float(fast.albedo[0]) == pytest.approx(float(exact.albedo[0]), rel=1e-3 + disc)
    both = [evaluate(resp, method=m, polarization=polarization, normalise_energy=True, **kw)
            for m in ("levels", "exact")]
    nu = [float(b.diagnostics["energy_compensation_nu"][0]) for b in both]
    assert nu[0] == pytest.approx(nu[1], rel=1e-3 + 1.5 * disc)


def test_auto_reduces_to_church_for_a_smooth_surface():
    """g = (gamma sigma)^2 ~ 2e-3: the Kirchhoff share is 1 - exp(-g); the lobe is Church's to
    about g times the difference of the factors (Rayleigh-Rice)."""
    hm = synth.gaussian_random_surface((128, 128), 0.125e-6, 4e-9, 0.25e-6, seed=7)
    resp = _response(hm, 30, wl=(0.5e-6, 0.5e-6))
    ex, ey = _hemisphere(32, r_max=math.sin(math.radians(80)))
    kw = dict(source_ratio=0.0, wavelengths_m=[0.5e-6], directions=(ex, ey), eps=EPS_AL)
    church = evaluate(resp, **kw)
    auto = evaluate(resp, polarization="auto", **kw)
    ratio = auto.brdf[0] / church.brdf[0]
    assert np.nanmedian(np.abs(ratio - 1.0)) < 5e-3
    assert float(auto.albedo[0]) == pytest.approx(float(church.albedo[0]), rel=2e-3)


@pytest.mark.slow  # 12 realisations of 256 x 256: about 15 s on the shared 2 cores
def test_smooth_gaussian_surfaces_reduce_to_rayleigh_rice_with_the_default_treatment():
    """tests/test_lobe.py's Rayleigh-Rice check with the "auto" treatment (same surfaces,
    directions and bounds: its factor is Church's on the first-order part, and the Kirchhoff
    share of the rest is 1 - exp(-g) = 2e-3)."""
    from test_lobe import _rr_closed_form

    lam, sigma, ell, th = 0.5e-6, 4e-9, 0.25e-6, math.radians(30)
    rng = np.random.default_rng(7)
    ex = rng.uniform(-0.95, 0.95, 3000)
    ey = rng.uniform(-0.95, 0.95, 3000)
    keep = (ex**2 + ey**2 < math.sin(math.radians(80)) ** 2) & (
        (ex + math.sin(th)) ** 2 + ey**2 > math.sin(math.radians(5)) ** 2)
    ex, ey = ex[keep], ey[keep]
    ratios = []
    for seed in range(12):
        hm = synth.gaussian_random_surface((256, 256), 0.125e-6, sigma, ell, seed=seed)
        resp = _response(hm, 30, wl=(lam, lam))
        lobe = evaluate(resp, source_ratio=0.0, wavelengths_m=[lam], directions=(ex, ey),
                        eps=EPS_AL, polarization="auto", normalise_energy=True)
        ratios.append(lobe.brdf[0] / _rr_closed_form(th, ex, ey, lam, sigma, ell, EPS_AL))
    # expected exp(-g) = 0.991..0.997 and the speckle of 12 realisations (test_lobe.py)
    assert 0.975 < float(np.mean(ratios)) < 1.01


def test_flat_mirror_keeps_the_fresnel_reflectance_with_the_default_treatment():
    """Under a source of angular radius 0.05 Church's factor varies over the source image and a
    flat mirror reflects R (1 + 7e-4) (physics.md 5.4(a)); the default treatment's energy
    compensation gives the perfect conductor's lobe albedo 1, so the mirror keeps R."""
    src = NaturalSource(radius_m=5e-3, distance_m=0.1, theta_i_rad=math.radians(40))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = scatterkit.brdf(HeightMap(np.zeros((128, 128)), 0.5e-6, 0.5e-6), src,
                             material="aluminium", wavelengths=[0.5e-6], resolution=16)
    from scatterkit.materials import Material

    eps = complex(Material.resolve("aluminium").index(np.array([0.5e-6]))[0]) ** 2
    r = float(fresnel_reflectance(math.radians(40), eps))
    assert float(ds.white_albedo[0]) == pytest.approx(1.0007, abs=3e-4)
    assert float(ds.albedo[0]) / r == pytest.approx(1.0, abs=2e-4)
    # compensated per incident state (s, p): each state's conductor lobe has about the same
    # source-image excess (7e-4), so the factor is 1 / white to a fraction of that excess
    assert float(ds.energy_compensation[0]) == pytest.approx(1.0 / float(ds.white_albedo[0]),
                                                             rel=1e-4)


def test_compensation_at_its_bound_is_counted_and_the_tangent_plane_treatment_takes_over():
    """Rough perfect conductor at 85 deg with "auto": the rest of its lobe would need a factor
    below the compensation's bound 0.5 (Church's share, whose p factor grows like
    1/cos(theta_i), dominates near grazing): the bridge's split has failed there, the bound is
    counted and that wavelength takes the tangent-plane treatment, which keeps the conductor's
    energy."""
    hm = synth.gaussian_random_surface((128, 128), 0.1e-6, 0.15e-6, 0.7e-6, seed=2)
    resp = _response(hm, 85)
    ex, ey = _hemisphere(16)
    kw = {"source_ratio": 1e-4, "wavelengths_m": [0.55e-6], "directions": (ex, ey),
          "eps": PEC_EPS, "normalise_energy": True}
    lobe = evaluate(resp, polarization="auto", **kw)
    d = lobe.diagnostics
    assert bool(d["energy_compensation_clipped"][0])
    assert d["treatment_fallback_wavelengths"] == 1 and bool(d["treatment_fallback"][0])
    kirch = evaluate(resp, polarization="kirchhoff", **kw)
    np.testing.assert_array_equal(lobe.brdf, kirch.brdf)
    assert float(lobe.albedo[0]) == pytest.approx(1.0, abs=2e-3)
    # without the energy rule nothing is swapped: the bridge as it is
    raw = evaluate(resp, polarization="auto", **{**kw, "normalise_energy": False})
    assert "treatment_fallback" not in raw.diagnostics


def test_a_patch_a_few_points_across_takes_the_default_treatment():
    """The shipped 4 x 7 SDF excerpt under the Hann window has no weighted point whose four
    neighbours are weighted (the window is zero on the border): the shadowing table takes the
    weighted points' own gradients instead of refusing, and the lobe has the tangent-plane
    limit's energy bound (albedo <= 1)."""
    from _corpus import SHIPPED

    hm = scatterkit.read(SHIPPED / "sdf1.sdf")
    w = window_2d(hm.shape, "hann")
    sh = treatment.SurfaceShadowing(hm.heights_m, w, hm.pitch_x_m, hm.pitch_y_m)
    assert sh.samples == int(np.count_nonzero(w > 0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = scatterkit.brdf(hm, NaturalSource(5e-3, 0.3, theta_i_rad=0.5),
                             wavelengths=[500e-9, 600e-9], resolution=8)
    assert ds.attrs["polarization_treatment"] == "auto"
    assert np.all(ds.albedo.values <= 1.0 + 1e-9)


def test_auto_compensates_s_and_p_light_separately_near_grazing_incidence():
    """Rough Gaussian patch (rms slope 0.3) at 80 deg: Church's factor for p light of a
    perfect conductor grows like 1/cos(theta_i) and carries the conductor's excess, so the
    "auto" compensation is made per incident state, as flatland's (nu_p < nu_s). The conductor
    keeps its energy; aluminium, whose p reflectance does not grow so, loses less than with
    one natural-light factor, and lands within 4 % of the exact flatland albedos of rough
    aluminium at 75-85 deg (0.85-0.88, docs/regime-map.md 2b)."""
    hm = synth.gaussian_random_surface((128, 128), 0.1e-6, 0.15e-6, 0.7e-6, seed=2)
    resp = _response(hm, 80)
    ex, ey = _hemisphere(16)
    # the state factors average to the natural-light ones (both models, both materials)
    from scatterkit.lobe.treatments import _Treatment

    _, u_hat, v_hat = _frame(resp.theta_i_rad, resp.phi_i_rad)
    for model in ("rr", "paper"):
        treat = _Treatment(resp, "auto", model, u_hat, v_hat)
        for eps in (EPS_AL, PEC_EPS):
            nat, states = treat.factors(ex, ey, eps), treat.state_factors(ex, ey, eps)
            for a, b in zip(nat, states, strict=True):
                np.testing.assert_allclose(b.mean(axis=0), a, rtol=1e-12, atol=0)
    kw = {"source_ratio": 1e-4, "wavelengths_m": [0.55e-6], "directions": (ex, ey),
          "polarization": "auto"}
    pec = evaluate(resp, eps=PEC_EPS, normalise_energy=True, **kw)
    d = pec.diagnostics
    assert not bool(d["energy_compensation_clipped"][0])
    assert float(pec.albedo[0]) == pytest.approx(1.0, abs=1e-9)
    assert float(d["energy_compensation_nu_p"][0]) < float(d["energy_compensation_nu_s"][0])
    al = evaluate(resp, eps=EPS_AL, normalise_energy=True, **kw)
    raw = evaluate(resp, eps=EPS_AL, normalise_energy=False, **kw)
    kirch = evaluate(resp, eps=EPS_AL, normalise_energy=True,
                     **{**kw, "polarization": "kirchhoff"})
    # what one natural-light factor nu = (1 - A1) / E (the conductor's, inside its bounds)
    # would have given: the rest of the raw albedo times nu
    a1 = float(al.diagnostics["first_order_albedo"][0])
    single = a1 + float(al.diagnostics["energy_compensation_nu"][0]) * (float(raw.albedo[0])
                                                                        - a1)
    per_state = float(al.albedo[0])
    assert single < per_state <= 1.0
    assert abs(per_state - float(kirch.albedo[0])) < abs(single - float(kirch.albedo[0]))
    assert 0.85 * (1 - 0.04) < per_state < 0.88 * (1 + 0.04)
    share = al.diagnostics["kirchhoff_share"]
    assert np.all((share >= 0) & (share <= 1)) and float(share.max()) > 0.1
