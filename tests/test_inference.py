"""Tests of scatterkit.inference: the radial-profile forward model, recovery, diagnostics, I/O.

Tolerances: the linear radial binning has a relative error of about 1e-4 at a node spacing of
0.02 coherence radii (physics.md 9.4 states <= 2e-3 for nearest-bin sums at 0.011 d_c); the
statistical tests use fixed seeds and check the truth against stated credible intervals.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from dataclasses import replace

import numpy as np
import pytest
import xarray as xr

from scatterkit import synth
from scatterkit.cli.main import main
from scatterkit.data_formats import write
from scatterkit.data_formats.errors import FormatError
from scatterkit.errors import ScatterkitValueError, ScatterkitWarning
from scatterkit.inference import (
    ConvergenceWarning,
    ForwardModel,
    Measurement,
    Prior,
    fit,
    radial_profiles,
    read_measurement,
    simulate_measurement,
    write_measurement,
)
from scatterkit.lobe import evaluate
from scatterkit.response import FrequencyResponse
from scatterkit.source import coherence_function

LAM = 0.5e-6
THETA = math.radians(20)
EPS_AL = complex(0.958, 6.69) ** 2


@pytest.fixture(scope="module")
def surface():
    return synth.gaussian_random_surface((128, 128), 0.25e-6, 0.03e-6, 3e-6, seed=1)


def _directions(n=7, half=0.12):
    u0 = -math.sin(THETA)
    uu, vv = np.meshgrid(u0 + np.linspace(-half, half, n), np.linspace(-half, half, n))
    return uu.ravel(), vv.ravel()


def _simulated(surface, ratio, *, noise=0.02, seed=0, calibrated=False, n=7):
    u, v = _directions(n)
    base = Measurement(THETA, 0.0, u, v, np.ones(u.size), None, [LAM], [1.0], name="sim")
    model = ForwardModel.build(surface, base, u_max=max(0.05, 2 * ratio))
    clean = Measurement(THETA, 0.0, u, v, model.band([ratio])[0], None, [LAM], [1.0],
                        calibrated=calibrated, name="sim")
    return simulate_measurement(clean, noise=noise, seed=seed)


# -- forward model --------------------------------------------------------------------------
@pytest.mark.parametrize("ratio", [0.005, 0.03, 0.1])
def test_radial_profiles_reproduce_the_exact_engine(surface, ratio):
    resp = FrequencyResponse.compute(surface, theta_i_rad=THETA, wavelength_range_m=(LAM, LAM),
                                     pad=2)
    u, v = _directions(5)
    k = 2 * math.pi / LAM
    d_c = 4.493409457909064 / (k * ratio)
    prof, _ = radial_profiles(resp, wavelengths_m=[LAM], directions=(u, v), eps=[EPS_AL],
                              radial_step_m=0.011 * d_c)
    r = 0.011 * d_c * np.arange(prof.shape[-1])
    ours = prof[:, 0] @ coherence_function(k * ratio * r)
    exact = evaluate(resp, source_ratio=ratio, wavelengths_m=[LAM], directions=(u, v),
                     eps=[EPS_AL], method="exact").brdf[0]
    assert np.max(np.abs(ours - exact)) / np.max(exact) < 2e-3


def test_radial_quadrature_converges_as_the_fourth_power_of_the_node_spacing(surface):
    # the lags are projected on cubic B-splines and mu is replaced by its cubic
    # quasi-interpolant: halving the spacing must divide the error against the unbinned sum
    # by ~16 (a linear hat would give 4), and at a tenth of the coherence radius it is ~1e-4
    resp = FrequencyResponse.compute(surface, theta_i_rad=THETA, wavelength_range_m=(LAM, LAM),
                                     pad=2)
    u, v = _directions(5)
    terms, radius = radial_profiles(resp, wavelengths_m=[LAM], directions=(u, v),
                                    eps=[EPS_AL], radial_step_m=None)
    k = 2 * math.pi / LAM
    for ratio in (0.003, 0.02, 0.2):
        direct = terms[:, 0] @ coherence_function(k * ratio * radius)
        errors = []
        for frac in (0.2, 0.1, 0.05):
            step = frac * 4.4934 / (k * ratio)
            prof, _ = radial_profiles(resp, wavelengths_m=[LAM], directions=(u, v),
                                      eps=[EPS_AL], radial_step_m=step)
            binned = prof[:, 0] @ coherence_function(k * ratio * step * np.arange(prof.shape[-1]))
            errors.append(np.max(np.abs(binned - direct)) / np.max(np.abs(direct)))
        assert errors[1] < 5e-4
        assert 12 < errors[0] / errors[1] < 20 and 12 < errors[1] / errors[2] < 20


def test_coarse_radial_tiers_agree_with_the_finest(surface):
    u, v = _directions(5)
    m = Measurement(THETA, 0.0, u, v, np.ones(u.size), None, [LAM], [1.0])
    model = ForwardModel.build(surface, m, u_max=0.3)
    for ratio in (0.005, 0.02, 0.1):
        auto = model.band([ratio])[0]
        finest = model.band([ratio], tier=0)[0]
        assert model.tier(ratio) > 0 or ratio > 0.05
        assert np.max(np.abs(auto - finest)) / np.max(finest) < 2e-3


def test_forward_model_broadcasts_over_a_batch_of_sources(surface):
    u, v = _directions(4)
    m = Measurement(THETA, 0.0, u, v, np.ones(u.size), None, [450e-9, 550e-9], [1.0, 3.0])
    model = ForwardModel.build(surface, m, u_max=0.05)
    batch = model.band(np.array([0.01, 0.02, 0.04]), tier=0)
    assert batch.shape == (3, u.size)
    one = model.band([0.02], tier=0)[0]
    assert np.allclose(batch[1], one, rtol=1e-12)
    f = model.brdf([0.02], tier=0)[0]
    assert np.allclose(one, 0.25 * f[:, 0] + 0.75 * f[:, 1])


# -- recovery -------------------------------------------------------------------------------
@pytest.mark.slow  # > 10 s on 2 cores (a full fit to N > 50 tau)
def test_fit_recovers_rho_over_s_and_reports_the_ridge(surface):
    data = _simulated(surface, 0.02, seed=3)
    res = fit(data, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", seed=1, max_steps=6000)
    s = res.summary()
    q = s["angular_radius"]
    assert res.converged and s["converged"]
    assert q["q2.5"] < 0.02 < q["q97.5"]
    assert (q["q84"] - q["q16"]) / q["median"] < 0.05
    # rho and s alone span most of their priors: only rho/s is measured
    assert s["source_distance_m"]["q97.5"] / s["source_distance_m"]["q2.5"] > 5
    assert res.degenerate and "only through their priors" in res.identifiability
    assert 0.2 < s["acceptance_fraction"] < 0.8
    assert set(s) >= {"source_radius_m", "source_distance_m", "angular_radius", "tau",
                      "n_steps", "acceptance_fraction", "converged"}


@pytest.mark.slow
def test_two_distance_offsets_recover_rho_and_s_separately(surface):
    rho, s0, delta = 4e-3, 0.2, 0.2
    d0 = _simulated(surface, rho / s0, seed=5, noise=0.01)
    d1 = _simulated(surface, rho / (s0 + delta), seed=6, noise=0.01)
    res = fit([d0, d1], surface, distance_offsets_m=[0.0, delta], prior_rho="1mm:2cm",
              prior_s="5cm:1m", seed=2, max_steps=10000)
    s = res.summary()
    assert s["source_radius_m"]["q2.5"] < rho < s["source_radius_m"]["q97.5"]
    assert s["source_distance_m"]["q2.5"] < s0 < s["source_distance_m"]["q97.5"]
    # far narrower than the prior (a factor 20 in s)
    assert s["source_distance_m"]["q84"] / s["source_distance_m"]["q16"] < 1.5
    assert not res.degenerate and "separately" in res.identifiability


def test_a_deliberately_short_chain_is_reported_too_short(surface):
    data = _simulated(surface, 0.02, seed=3)
    with pytest.warns(ConvergenceWarning, match="too short to trust"):
        res = fit(data, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", seed=1,
                  max_steps=100, check_every=50)
    s = res.summary()
    assert s["converged"] is False and s["n_steps"] == 100
    assert "too short" in s["warning"]


# -- files and CLI ---------------------------------------------------------------------------
def test_measurement_csv_round_trip(tmp_path):
    u, v = _directions(3)
    m = Measurement(THETA, 0.3, u, v, np.linspace(1, 2, u.size), np.full(u.size, 0.1),
                    [450e-9, 550e-9], [1.0, 2.0])
    path = tmp_path / "d.csv"
    write_measurement(path, m)
    back = read_measurement(path)
    assert np.allclose(back.u, u) and np.allclose(back.v, v)
    assert np.allclose(back.value, m.value) and np.allclose(back.sigma, 0.1)
    assert back.theta_i_rad == pytest.approx(THETA) and back.phi_i_rad == pytest.approx(0.3)
    assert np.allclose(back.spectral_weights, [1 / 3, 2 / 3])


@pytest.mark.slow  # > 10 s on 2 cores (a full fit to N > 50 tau)
def test_simulate_and_fit_from_the_command_line(surface, tmp_path, capsys):
    surf = tmp_path / "s.x3p"
    write(surface, surf)
    lobe, csv = tmp_path / "lobe.nc", tmp_path / "data.csv"
    assert main(["brdf", str(surf), "--source-radius", "4mm", "--source-distance", "20cm",
                 "--theta-i", "20", "--wavelength", "500nm", "--resolution", "96", "-o",
                 str(lobe), "-q"]) == 0
    assert main(["simulate-measurement", str(lobe), "--noise", "0.02", "--seed", "1",
                 "--max-points", "120", "-o", str(csv), "-q"]) == 0
    post, summ = tmp_path / "posterior.nc", tmp_path / "summary.json"
    code = main(["fit", str(csv), "--surface", str(surf), "--prior-rho", "1mm:2cm",
                 "--prior-s", "5cm:1m", "--seed", "3", "--max-steps", "4000", "-o", str(post),
                 "--summary-json", str(summ), "--corner", str(tmp_path / "c.png"),
                 "--predictive", str(tmp_path / "p.png")])
    assert code == 0
    assert "rho/s" in capsys.readouterr().out
    s = json.loads(summ.read_text())
    assert s["angular_radius"]["q2.5"] < 0.02 < s["angular_radius"]["q97.5"]
    ds = xr.open_dataset(post, group="posterior", engine="h5netcdf")
    for name in ("source_radius_m", "source_distance_m", "angular_radius"):
        assert name in ds and ds[name].dims[:2] == ("chain", "draw")
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"


def test_importing_scatterkit_does_not_import_emcee_arviz_or_matplotlib():
    code = ("import sys, scatterkit, scatterkit.inference; "
            "print([m for m in ('emcee', 'arviz', 'matplotlib') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


# -- bad input ------------------------------------------------------------------------------
def _csv(tmp_path, rows, header=("# theta_i_deg = 20", "# wavelength_nm = 500")):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join([*header, "theta_o_deg,phi_o_deg,value", *rows]) + "\n")
    return path


def test_bad_measurements_raise_clear_errors(tmp_path):
    good = [f"{20 + i},180,{1 + i}" for i in range(6)]
    with pytest.raises(ScatterkitValueError, match="NaN"):
        read_measurement(_csv(tmp_path, [*good, "25,180,nan"]))
    with pytest.raises(ScatterkitValueError, match="too few"):
        read_measurement(_csv(tmp_path, good[:3]))
    with pytest.raises(ScatterkitValueError, match="hemisphere"):
        read_measurement(_csv(tmp_path, [*good, "95,0,1"]))
    with pytest.raises(FormatError, match="wavelength"):
        read_measurement(_csv(tmp_path, good, header=("# theta_i_deg = 20",)))
    with pytest.raises(FormatError, match="theta_i"):
        read_measurement(_csv(tmp_path, good, header=("# wavelength_nm = 500",)))


def test_priors_that_exclude_everything_and_tiny_patches_are_refused(surface):
    data = _simulated(surface, 0.02, seed=3)
    with pytest.raises(ScatterkitValueError, match="exclude every source"):
        fit(data, surface, prior_rho="1m:2m", prior_s="1cm:10cm")
    tiny = synth.gaussian_random_surface((16, 16), 0.25e-6, 0.03e-6, 1e-6, seed=1)
    with pytest.raises(ScatterkitValueError, match="too small to resolve"):
        fit(data, tiny, prior_rho="0.1mm:1mm", prior_s="1m:10m")
    with pytest.raises(ScatterkitValueError, match="prior"):
        Prior.parse("5cm:1mm")


def test_fit_command_exits_2_on_bad_input(tmp_path, surface):
    surf = tmp_path / "s.x3p"
    write(surface, surf)
    bad = _csv(tmp_path, ["20,180,1", "21,180,nan", "22,180,1", "23,180,1", "24,180,1"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["fit", str(bad), "--surface", str(surf), "-o",
                     str(tmp_path / "p.nc")]) == 2
        assert main(["fit", str(tmp_path / "missing.csv"), "--surface", str(surf), "-o",
                     str(tmp_path / "p.nc")]) == 2


# -- likelihoods, noise models, pool, incidence offset -----------------------------------------
def _clean(surface, ratio, n=7):
    """Noise-free band of a converged model: nodes 4x finer than those of fit (priors
    1mm:2cm, 5cm:1m: u_max = 0.4), finest tier, so its binning error is 1/16 of fit's finest."""
    u, v = _directions(n)
    base = Measurement(THETA, 0.0, u, v, np.ones(u.size), None, [LAM], [1.0], name="sim")
    model = ForwardModel.build(surface, base, u_max=0.4, bin_fraction=0.005, max_nodes=16384)
    return base, model, model.band([ratio], tier=0)[0]


def _fisher_sd_ln_ratio(model, ratio, info_weight):
    """Fisher sd of ln(rho/s) with a free ln scale; info_weight = (dm/dtheta)^2 -> info."""
    h = 1e-4
    m = model.band([ratio], tier=0)[0]
    dm = (model.band([ratio * (1 + h)], tier=0)[0] - model.band([ratio * (1 - h)], tier=0)[0])
    jac = np.stack([dm / (2 * h), m], axis=1)  # d m / d ln u, d m / d ln scale
    info = jac.T @ (info_weight[:, None] * jac)
    return math.sqrt(np.linalg.inv(info)[0, 0])


@pytest.mark.slow  # > 10 s on 2 cores (a full fit to N > 50 tau)
def test_poisson_likelihood_recovers_rho_over_s_from_photon_counts(surface):
    ratio, peak = 0.02, 2e5
    base, model, clean = _clean(surface, ratio)
    lam = clean * (peak / clean.max())
    counts = np.random.default_rng(7).poisson(lam).astype(float)
    data = replace(base, value=counts)
    res = fit(data, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", likelihood="poisson",
              seed=4, max_steps=6000)
    assert res.converged and "ln_noise_0" not in res.names  # Poisson: no noise parameter
    q = res.summary()["angular_radius"]
    assert q["q2.5"] < ratio < q["q97.5"]
    # the posterior width is the Fisher width of Poisson counts (information (dlam)^2 / lam);
    # the sd of a few hundred effective draws is known to ~5 %
    ln_u = np.log(res.samples["angular_radius"].ravel())
    expected = _fisher_sd_ln_ratio(model, ratio, (peak / clean.max()) ** 2 / lam)
    assert ln_u.std() == pytest.approx(expected, rel=0.2)
    # the fitted scale is counts per unit model: peak / max(model) within its own error
    ln_scale = res.samples["ln_scale_0"].ravel()
    assert abs(np.median(ln_scale) - math.log(peak / clean.max())) < 4 * ln_scale.std()


def test_poisson_likelihood_refuses_negative_counts(surface):
    base, _, clean = _clean(surface, 0.02)
    with pytest.raises(ScatterkitValueError, match="Poisson counts must be >= 0"):
        fit(replace(base, value=clean - 2 * clean.max()), surface, prior_rho="1mm:2cm",
            prior_s="5cm:1m", likelihood="poisson", max_steps=10)


@pytest.mark.slow  # > 10 s on 2 cores (a full fit to N > 50 tau)
def test_absolute_noise_model_recovers_the_source_and_the_noise_level(surface):
    ratio, level = 0.02, 0.002  # 0.2 % of the peak (at 0.5 % the wings carry no information
    # and the posterior of rho/s turns non-Gaussian, needing far longer chains)
    base, model, clean = _clean(surface, ratio)
    sigma = level * clean.max()
    value = clean + sigma * np.random.default_rng(11).standard_normal(clean.size)
    data = replace(base, value=value)
    res = fit(data, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", noise="absolute", seed=5,
              max_steps=8000)
    assert res.converged and res.attrs["noise_model"] == "absolute"
    q = res.summary()["angular_radius"]
    assert q["q2.5"] < ratio < q["q97.5"]
    # sigma = f max|data|: the noise posterior covers the true f (relative sd ~ 1/sqrt(2 n))
    f = np.exp(res.samples["ln_noise_0"].ravel()) * np.max(np.abs(value)) / clean.max()
    lo, hi = np.percentile(f, [0.5, 99.5])
    assert lo < level < hi
    # and the rho/s width matches the Fisher width of constant-sigma noise (up to the ~5 %
    # Monte Carlo error of the sd, the ~10 % uncertainty of sigma estimated from 49 points and
    # the realisation's own curvature)
    ln_u = np.log(res.samples["angular_radius"].ravel())
    expected = _fisher_sd_ln_ratio(model, ratio, np.full(clean.size, sigma**-2))
    assert ln_u.std() == pytest.approx(expected, rel=0.25)
    with pytest.raises(ScatterkitValueError, match="noise must be one of"):
        fit(data, surface, noise="sqrt")


@pytest.mark.slow  # > 10 s on 2 cores (a full fit to N > 50 tau)
def test_a_process_pool_gives_the_serial_chain(surface):
    data = _simulated(surface, 0.02, seed=3)
    kw = dict(prior_rho="1mm:2cm", prior_s="5cm:1m", seed=9, max_steps=300, check_every=100)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        serial = fit(data, surface, **kw)
        pooled = fit(data, surface, n_processes=2, **kw)
    # the log posterior of a walker depends on its position alone (not on how the walkers are
    # split into batches), so with the same seed the chains agree to rounding
    for name in ("source_radius_m", "source_distance_m", "angular_radius"):
        assert np.allclose(serial.samples[name], pooled.samples[name], rtol=1e-10, atol=0)
    assert np.allclose(serial.log_prob, pooled.log_prob, rtol=1e-10, atol=1e-9)


def test_brdf_of_a_batch_does_not_depend_on_the_rest_of_the_batch(surface):
    u, v = _directions(4)
    m = Measurement(THETA, 0.0, u, v, np.ones(u.size), None, [LAM], [1.0])
    model = ForwardModel.build(surface, m, u_max=0.4)
    alone = model.band([0.02])[0]
    mixed = model.band([0.02, 0.3, 0.005])
    assert model.tier(0.02) != model.tier(0.3)
    assert np.array_equal(mixed[0], alone)
    assert np.array_equal(mixed[1], model.band([0.3])[0])


def test_fit_chooses_radial_tiers_exact_to_a_tenth_of_the_noise(surface):
    from scatterkit.inference import MODEL_TOLERANCE, model_error

    data = _simulated(surface, 0.02, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # the tiers are set before sampling
        res = fit(data, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", seed=1, max_steps=200)
    assert res.attrs["model_error_sd"][0] <= MODEL_TOLERANCE
    # the estimate of the error (m_t - m_0 + (m_1 - m_0) / 15) bounds the error against a
    # converged model (nodes 4x finer, finest tier: 1/256 of the error of our finest), and by
    # no more than twice its finest-tier term (the part that is an estimate, not a difference),
    # up to round-off of the single-precision autocorrelations (~1e-8 noise sd here)
    base, _, ref = _clean(surface, 0.02)
    fitm = ForwardModel.build(surface, base, u_max=0.4)
    sig = 0.02 * ref
    est = model_error(fitm, 0.02, sig)
    true = [np.linalg.norm((fitm.band([0.02], tier=t)[0] - ref) / sig) for t in range(5)]
    true = np.asarray(true)
    assert np.all(true <= est[:5] + 1e-8) and np.all(est[:5] <= true + 2 * est[0] + 1e-8)
    assert est[4] > 1e3 * est[0]  # the tiers do differ: the estimate is not trivially small


@pytest.mark.parametrize("t", [0.5, -0.7])
def test_incidence_offset_interpolation_matches_a_full_recompute(surface, t):
    u, v = _directions(5)

    def model_at(theta, offset=0.0):
        m = Measurement(theta, 0.0, u, v, np.ones(u.size), None, [LAM], [1.0])
        return ForwardModel.build(surface, m, incidence_offset_rad=offset, u_max=0.05)

    ratio = 0.02
    errors = []
    for deg in (0.5, 0.25):
        delta = math.radians(deg)
        model = model_at(THETA, delta)
        # the interpolation passes through its nodes
        for j in (-1, 1):
            assert np.allclose(model.band([ratio], [j * delta], tier=0)[0],
                               model_at(THETA + j * delta).band([ratio], tier=0)[0],
                               rtol=1e-12)
        interp = model.band([ratio], [t * delta], tier=0)[0]
        direct = model_at(THETA + t * delta).band([ratio], tier=0)[0]
        errors.append(np.max(np.abs(interp - direct)) / np.max(direct))
    # quadratic interpolation errs by t (t^2 - 1) / 6 delta^3 times the third derivative in
    # theta_i: halving the node spacing must divide the error by at least 8, up to the
    # O(delta^4) terms (measured: ~16, the shift of the lobe with theta_i dominates); and at
    # 0.25 deg it is ~1e-4 of the peak
    assert errors[0] / errors[1] > 6
    assert errors[1] < 1e-3


@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_fit_warns_when_the_incidence_interpolation_is_too_coarse_for_the_noise(surface):
    from scatterkit.errors import ScatterkitWarning

    data = _simulated(surface, 0.02, seed=3)
    kw = dict(prior_rho="1mm:2cm", prior_s="5cm:1m", seed=1, max_steps=100, check_every=50)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # 1 deg: the lobe moves by ~its width between the nodes, ~200 noise sd (4 % of the peak)
        fit(data, surface, incidence_offset_deg=1.0, **kw)
        coarse = [str(w.message) for w in caught if "interpolation" in str(w.message)]
        caught.clear()
        # 0.1 deg gives ~0.2 noise sd (falling as delta^3): 0.03 deg is well inside 0.1
        res = fit(data, surface, incidence_offset_deg=0.03, **kw)
        fine = [str(w.message) for w in caught if "interpolation" in str(w.message)]
    assert coarse and "smaller incidence offset" in coarse[0] and not fine
    assert issubclass(ScatterkitWarning, Warning) and "incidence_offset_rad_0" in res.names


@pytest.mark.slow
def test_independent_fits_run_on_the_table_executor_with_identical_results(surface, tmp_path):
    from scatterkit.inference import fit_separately

    data = [_simulated(surface, 0.015, seed=5), _simulated(surface, 0.03, seed=6)]
    kw = dict(prior_rho="1mm:2cm", prior_s="5cm:1m", seed=2, max_steps=3000)
    outputs = [{"posterior": str(tmp_path / f"p{i}.nc"), "corner": None} for i in range(2)]
    serial = fit_separately(data, surface, outputs=outputs, workers=0, **kw)
    pooled = fit_separately(data, surface, workers=2, **kw)
    for truth, a, b in zip((0.015, 0.03), serial, pooled, strict=True):
        q = a["angular_radius"]
        assert q["q2.5"] < truth < q["q97.5"]
        # the same seed on a worker process gives the same chain
        assert b["angular_radius"]["median"] == pytest.approx(q["median"], rel=1e-10)
    assert (tmp_path / "p0.nc").is_file() and (tmp_path / "p1.nc").is_file()


@pytest.mark.slow
def test_fit_command_fits_data_sets_separately(surface, tmp_path, capsys):
    from scatterkit.inference import write_measurement

    surf = tmp_path / "s.x3p"
    write(surface, surf)
    paths = []
    for name, ratio, seed in (("a", 0.015, 5), ("b", 0.03, 6)):
        paths.append(tmp_path / f"{name}.csv")
        write_measurement(paths[-1], _simulated(surface, ratio, seed=seed))
    code = main(["fit", *map(str, paths), "--surface", str(surf), "--separately",
                 "--prior-rho", "1mm:2cm", "--prior-s", "5cm:1m", "--seed", "2",
                 "--max-steps", "3000", "-o", str(tmp_path / "post.nc"),
                 "--summary-json", str(tmp_path / "all.json"), "-q"])
    assert code == 0
    summaries = json.loads((tmp_path / "all.json").read_text())
    assert [s["data"] for s in summaries] == [str(p) for p in paths]
    assert (tmp_path / "post_a.nc").is_file() and (tmp_path / "post_b.nc").is_file()
    assert summaries[0]["angular_radius"]["median"] < summaries[1]["angular_radius"]["median"]
    # joining options make no sense for independent fits
    assert main(["fit", *map(str, paths), "--surface", str(surf), "--separately",
                 "--distance-offsets", "0,10cm", "-o", str(tmp_path / "x.nc"), "-q"]) == 2


# -- model discrepancy, detector noise, calibration --------------------------------------------
def _clean_small(surface, ratio, n=7, **kw):
    u, v = _directions(n)
    base = Measurement(THETA, 0.0, u, v, np.ones(u.size), None, [LAM], [1.0], calibrated=True,
                       name="sim", **kw)
    model = ForwardModel.build(surface, base, u_max=0.4)
    return replace(base, value=model.band([ratio], tier=0)[0])


@pytest.mark.slow  # > 10 s on 2 cores (a full fit to N > 50 tau)
def test_an_engine_error_carried_by_the_data_widens_the_interval_instead_of_biasing_it(surface):
    ratio = 0.02
    clean = _clean_small(surface, ratio)
    # values off by 5 % with random signs (as an engine's interpolation error is), measured to
    # 0.5 %: without knowing that error the posterior is ~10x too narrow and misses the truth;
    # with the error in the likelihood's discrepancy term it covers it
    signs = np.where(np.random.default_rng(4).random(clean.size) < 0.5, -1.0, 1.0)
    off = replace(clean, value=clean.value * (1 + 0.05 * signs))
    noisy = simulate_measurement(off, noise=0.005, seed=8)
    kw = dict(prior_rho="1mm:2cm", prior_s="5cm:1m", seed=3, max_steps=8000)
    told = fit(replace(noisy, rel_error=np.full(clean.size, 0.05)), surface, **kw)
    blind = fit(noisy, surface, **kw)
    q_told, q_blind = told.summary()["angular_radius"], blind.summary()["angular_radius"]
    assert q_told["q2.5"] < ratio < q_told["q97.5"]
    assert not q_blind["q2.5"] < ratio < q_blind["q97.5"]
    # the discrepancy is ~10 noise sd per point, so the interval is ~10 times wider
    disc = told.summary()["model_discrepancy"][0]
    assert 8 < disc["discrepancy_over_noise"]["median"] < 12
    width = (q_told["q84"] - q_told["q16"]) / (q_blind["q84"] - q_blind["q16"])
    assert 5 < width < 20
    # the forward model's own check against the exact route is reported (and is tiny)
    assert disc["forward_model_check"]["max_rel"] < 2e-3


@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_points_without_an_engine_error_take_the_largest_estimate_of_their_data_set(surface):
    ratio = 0.02
    clean = _clean_small(surface, ratio)
    signs = np.where(np.random.default_rng(4).random(clean.size) < 0.5, -1.0, 1.0)
    noisy = simulate_measurement(replace(clean, value=clean.value * (1 + 0.05 * signs)),
                                 noise=0.005, seed=8)
    # half the points carry the engine's 5 % error, the rest none (NaN): taking 0 there would
    # make those points ~10x overconfident; the stand-in is the data set's largest estimate
    rel = np.where(np.arange(clean.size) % 2 == 0, 0.05, np.nan)
    res = fit(replace(noisy, rel_error=rel), surface, prior_rho="1mm:2cm", prior_s="5cm:1m",
              seed=3, max_steps=8000)
    q = res.summary()["angular_radius"]
    assert q["q2.5"] < ratio < q["q97.5"]
    disc = res.summary()["model_discrepancy"][0]
    assert disc["data_rel_error"]["points_not_estimated"] == clean.size // 2
    assert "largest estimate (0.05)" in disc["data_rel_error"]["used"]
    assert 8 < disc["discrepancy_over_noise"]["median"] < 12  # as with every point told


@pytest.mark.filterwarnings("ignore::scatterkit.inference.ConvergenceWarning")
def test_data_with_no_engine_error_at_all_say_so_in_a_warning_and_the_result(surface,
                                                                               tmp_path):
    clean = _clean_small(surface, 0.02)
    note = "not estimated by the geometric route: its error is that of facet optics itself"
    data = replace(simulate_measurement(clean, noise=0.01, seed=2),
                   rel_error=np.full(clean.size, np.nan),
                   metadata={"brdf_rel_error_note": note, "source_method": "geometric"})
    with pytest.warns(ScatterkitWarning, match="carry no numerical error estimate"):
        res = fit(data, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", seed=3, max_steps=300,
                  check_every=100)
    info = res.summary()["model_discrepancy"][0]["data_rel_error"]
    assert info["points_estimated"] == 0 and info["median"] is None
    assert info["used"].startswith("none") and info["note"] == note
    res.to_netcdf(tmp_path / "p.nc")  # the record survives the file (no NaN in JSON attrs)
    attrs = xr.open_dataset(tmp_path / "p.nc", group="posterior", engine="h5netcdf").attrs
    assert "facet optics" in str(attrs["model_discrepancy"])


@pytest.mark.slow
def test_photon_and_read_noise_are_fitted_when_the_detector_is_unknown(surface):
    ratio, peak, read = 0.02, 2e4, 8.0
    clean = _clean_small(surface, ratio, n=9)
    data = simulate_measurement(clean, kind="poisson", peak_counts=peak,
                                read_noise_counts=read, seed=5, with_sigma=False)
    blind = replace(data, gain=None, read_noise=None)
    res = fit(blind, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", noise="counts", seed=6,
              max_steps=10000)
    assert res.converged and {"ln_gain_0", "ln_read_noise_0"} <= set(res.names)
    q = res.summary()["angular_radius"]
    assert q["q2.5"] < ratio < q["q97.5"]
    # the gain (value units per photon, in units of the largest value) is 1 / photons there
    top = float(np.max(np.abs(blind.value)))
    gain = np.exp(res.samples["ln_gain_0"].ravel()) * top
    lo, hi = np.percentile(gain, [0.5, 99.5])
    assert lo < data.gain < hi
    # known gain and read noise: no noise parameters, a narrower or equal interval
    known = fit(data, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", noise="counts", seed=6,
                max_steps=10000)
    assert not any(n.startswith(("ln_gain", "ln_read")) for n in known.names)
    qk = known.summary()["angular_radius"]
    assert qk["q2.5"] < ratio < qk["q97.5"]


@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_an_uncertain_calibration_is_a_nuisance_with_its_prior(surface):
    ratio = 0.02
    clean = _clean_small(surface, ratio)
    off = replace(clean, value=1.04 * clean.value, calibration_sd=0.05)  # 4 % calibration error
    data = simulate_measurement(off, noise=0.01, seed=2)
    res = fit(data, surface, prior_rho="1mm:2cm", prior_s="5cm:1m", seed=4, max_steps=8000)
    assert "ln_scale_0" in res.names
    scale = np.exp(res.samples["ln_scale_0"].ravel())
    lo, hi = np.percentile(scale, [0.5, 99.5])
    assert lo < 1.04 < hi and hi - lo < 0.05  # the data pin the scale better than the prior
    q = res.summary()["angular_radius"]
    assert q["q2.5"] < ratio < q["q97.5"]
    # exact calibration: no scale parameter at all
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        exact = fit(replace(data, calibration_sd=0.0), surface, prior_rho="1mm:2cm",
                    prior_s="5cm:1m", seed=4, max_steps=200, check_every=100)
    assert "ln_scale_0" not in exact.names


def test_the_same_seed_gives_the_same_chain(surface):
    data = _simulated(surface, 0.02, seed=3)
    kw = dict(prior_rho="1mm:2cm", prior_s="5cm:1m", seed=11, max_steps=200, check_every=100)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        a = fit(data, surface, **kw)
        b = fit(data, surface, **kw)
        c = fit(data, surface, **{**kw, "seed": 12})
    assert np.array_equal(a.chain, b.chain) and not np.array_equal(a.chain, c.chain)
