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

import numpy as np
import pytest
import xarray as xr

from scatterkit import synth
from scatterkit.cli.main import main
from scatterkit.data_formats import write
from scatterkit.data_formats.errors import FormatError
from scatterkit.errors import ScatterkitValueError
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


def test_linear_binning_error_is_below_2e_3_at_0_02_coherence_radii(surface):
    resp = FrequencyResponse.compute(surface, theta_i_rad=THETA, wavelength_range_m=(LAM, LAM),
                                     pad=2)
    u, v = _directions(5)
    terms, radius = radial_profiles(resp, wavelengths_m=[LAM], directions=(u, v),
                                    eps=[EPS_AL], radial_step_m=None)
    k = 2 * math.pi / LAM
    for ratio in (0.003, 0.02, 0.2):
        direct = terms[:, 0] @ coherence_function(k * ratio * radius)
        step = 0.02 * 4.4934 / (k * ratio)
        prof, _ = radial_profiles(resp, wavelengths_m=[LAM], directions=(u, v),
                                  eps=[EPS_AL], radial_step_m=step)
        binned = prof[:, 0] @ coherence_function(k * ratio * step * np.arange(prof.shape[-1]))
        assert np.max(np.abs(binned - direct)) / np.max(np.abs(direct)) < 2e-3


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
