"""Polarimetric output of the lobe (scatterkit.mueller, issue 15 item 5).

Each element of the Mueller-matrix BRDF against NIST SCATMECH's Rayleigh-Rice model (in and
out of the plane of incidence, the frame of a rotated incidence azimuth included), m00 against
SCATMECH's absolute BRDF over realisations, m00 == brdf, the realisability of the matrices, the
Stokes output, the geometric route against SCATMECH's facet model, the files (lobe and table)
through the loader, plot and export, and the refusals.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import xarray as xr

import scatterkit
from scatterkit import synth
from scatterkit.errors import ScatterkitValueError
from scatterkit.mueller import add_polarimetric, check_stokes, realisability_defect
from scatterkit.source import NaturalSource

AL = complex(0.958, 6.69)
GLASS = complex(1.5, 0.0)
LAM = 0.5e-6
SIGMA, ELL = 4e-9, 0.25e-6


def _scatmech(nk: complex, lam_um: float = 0.5, sigma_um: float = 0.004,
              ell_um: float = 0.25):
    brdf = pytest.importorskip("pySCATMECH.brdf")
    model = brdf.BRDF_Model("Microroughness_BRDF_Model", psd="Gaussian_PSD_Function")
    model.setParameters({"lambda": lam_um, "substrate": f"({nk.real},{nk.imag})",
                         "psd.sigma": sigma_um, "psd.length": ell_um})
    return model


def _map_directions(theta_s_deg, phi_s_deg, phi_i_rad):
    """Map-frame direction cosines of (theta_s, phi_s), phi_s from the forward half of the plane
    of incidence: u_hat = -(cos phi_i, sin phi_i), v_hat = z x u_hat (physics.md 1.3)."""
    ts, ps = np.radians(theta_s_deg), np.radians(phi_s_deg)
    u_hat = np.array([-math.cos(phi_i_rad), -math.sin(phi_i_rad)])
    v_hat = np.array([-u_hat[1], u_hat[0]])
    e = np.sin(ts)[:, None] * (np.cos(ps)[:, None] * u_hat + np.sin(ps)[:, None] * v_hat)
    return e[:, 0], e[:, 1]


def _lobe(hm, theta_i_deg, phi_i_deg=0.0, *, material=AL, ratio=0.01, **kw):
    src = NaturalSource(ratio * 1.0, 1.0, theta_i_rad=math.radians(theta_i_deg),
                        phi_i_rad=math.radians(phi_i_deg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return scatterkit.brdf(hm, src, material=material, **kw)


@pytest.fixture(scope="module")
def smooth_map():
    # a smooth Gaussian surface: sigma 4 nm, l 0.25 um (Rayleigh parameter (4 pi sigma /
    # lambda)^2 = 0.01: first-order Rayleigh-Rice holds)
    return synth.gaussian_random_surface((64, 64), 0.125e-6, SIGMA, ELL, seed=1)


# -- every element against SCATMECH, pointwise, in and out of the plane ------------------------
GEOMETRIES = [(ts, ps) for ps in (0.0, 45.0, 90.0, 180.0) for ts in (10.0, 30.0, 50.0, 70.0)]


@pytest.mark.parametrize(("material", "theta_i_deg", "phi_i_deg"), [
    (AL, 30.0, 0.0), (GLASS, 50.0, 0.0), (AL, 60.0, 35.0), (GLASS, 0.0, 20.0)])
def test_every_mueller_element_matches_scatmech_rayleigh_rice_relative_to_m00(
        smooth_map, material, theta_i_deg, phi_i_deg):
    # the lobe at explicit directions given by (theta_s, phi_s) in the frame of the plane of
    # incidence; phi_i != 0 checks the rotation of that frame into the map's; theta_i = 0 the
    # normal-incidence frame (s_i = v_hat set by phi_i). SCATMECH's Mueller BRDF over its own
    # m00 against ours: the criterion is 1 % of m00, the two agree to rounding
    model = _scatmech(material)
    ts, ps = np.array(GEOMETRIES).T
    ex, ey = _map_directions(ts, ps, math.radians(phi_i_deg))
    refs = [np.asarray(model.MuellerBRDF(math.radians(theta_i_deg), math.radians(t),
                                         math.radians(p))) for t, p in GEOMETRIES]
    worst = {}
    for treatment in ("church", "auto"):
        ds = _lobe(smooth_map, theta_i_deg, phi_i_deg, material=material, wavelengths=[LAM],
                   directions=(ex, ey), polarimetric=True, polarization=treatment)
        assert ds.mueller.dims == ("wavelength", "direction", "row", "col")
        ours = ds.mueller.values[0]
        worst[treatment] = max(float(np.abs(ours[n] / ours[n, 0, 0] - ref / ref[0, 0]).max())
                               for n, ref in enumerate(refs))
    # Church's factor is the Rayleigh-Rice one: equal to rounding (measured 1e-15; a wrong frame
    # or sign is off by O(1)); the default treatment weights in the tangent-plane Mueller factor
    # by its share of each value, small on this smooth map: the 1 % of m00
    assert worst["church"] <= 1e-9
    assert worst["auto"] <= 0.01


@pytest.mark.slow  # 9 s on a quiet 2-core machine, 14 s at load 14
def test_m00_matches_scatmech_absolute_brdf_over_realisations():
    # the absolute level: m00 against SCATMECH's m00 (Gaussian PSD, same sigma and l) in four
    # azimuth bins phi_s = 0, 45, 90, 180 deg (+-15 deg, theta_s 45-70 deg: off the specular
    # beam and its window sidelobes), each map against its own rms height (the synthesis fixes
    # only the expected one). Speckle is averaged over 8 maps of 128^2 and 60 directions per
    # bin under a source of angular radius 0.15 (a smear of the PSD of about 1 %); a bin holds
    # only a few independent speckle cells per map, so the measured standard error is 2-7 %
    # per bin (the slow tests of test_lobe.py resolve 5 % per bin with 10 maps of 512^2).
    # Expected exp(-g) = 0.995; tolerance 3 % + 3 standard errors per bin, 2 % + 3 SE over all
    model = _scatmech(AL)
    th = 30.0
    rng = np.random.default_rng(4)
    labels, ts_all, ps_all = [], [], []
    for phi_s in (0.0, 45.0, 90.0, 180.0):
        ts_all.append(rng.uniform(45.0, 70.0, 60))
        ps_all.append(phi_s + rng.uniform(-15.0, 15.0, 60))
        labels.append(phi_s)
    ts, ps = np.concatenate(ts_all), np.concatenate(ps_all)
    ex, ey = _map_directions(ts, ps, 0.0)
    ref = np.array([model.MuellerBRDF(math.radians(th), math.radians(t), math.radians(p))
                    for t, p in zip(ts, ps, strict=True)])
    n_real = 8
    bins = np.zeros((n_real, len(labels)))
    for seed in range(n_real):
        hm = synth.gaussian_random_surface((128, 128), 0.125e-6, SIGMA, ELL, seed=seed)
        ds = _lobe(hm, th, ratio=0.15, wavelengths=[LAM], directions=(ex, ey),
                   polarimetric=True, polarization="church")  # Rayleigh-Rice's own factor
        rms = float(ds.attrs["height_rms_m"])
        m = ds.mueller.values[0]
        ratio = m[:, 0, 0] / (ref[:, 0, 0] * (rms / SIGMA) ** 2)
        bins[seed] = ratio.reshape(len(labels), -1).mean(axis=1)
        # every element follows m00 (pointwise, to rounding): the absolute Mueller matrix
        np.testing.assert_allclose(m / m[:, :1, :1], ref / ref[:, :1, :1], atol=1e-9)
    mean = bins.mean(axis=0)
    se = bins.std(axis=0, ddof=1) / math.sqrt(n_real)
    for n, lab in enumerate(labels):
        assert abs(mean[n] - 0.995) <= 0.03 + 3 * se[n], (lab, mean[n], se[n])
    overall = bins.mean(axis=1)
    se_all = overall.std(ddof=1) / math.sqrt(n_real)
    assert abs(float(overall.mean()) - 0.995) <= 0.02 + 3 * se_all, (overall.mean(), se_all)


# -- m00 is brdf; the energy normalisation scales every element ------------------------------
def test_m00_is_the_scalar_brdf_on_the_grid_and_every_element_takes_the_energy_scale():
    # a rough aluminium map at 75 deg, where the white-furnace normalisation acts (Church's
    # factor beyond its validity): the lobe with and without it differ by one scale per
    # wavelength, and so does every Mueller element
    hm = synth.gaussian_random_surface((128, 128), 0.05e-6, 0.08e-6, 0.4e-6, seed=3)
    kw = {"wavelengths": [0.5e-6, 0.6e-6], "resolution": 24, "polarimetric": True,
          "polarization": "church"}
    on = _lobe(hm, 75.0, ratio=0.02, **kw)
    off = _lobe(hm, 75.0, ratio=0.02, normalise_energy=False, **kw)
    assert on.attrs.get("route", "wave") == "wave"
    scale = np.asarray(on.energy_normalisation.values)
    assert np.all(np.abs(scale - 1.0) > 0.01)  # the case exercises the normalisation
    assert np.array_equal(on.mueller.values[..., 0, 0], on.brdf.values, equal_nan=True)
    assert np.array_equal(off.mueller.values[..., 0, 0], off.brdf.values, equal_nan=True)
    ok = np.isfinite(off.brdf.values) & (off.brdf.values > 0)
    expect = off.mueller.values[ok] / scale[np.nonzero(ok)[0]][:, None, None]
    np.testing.assert_allclose(on.mueller.values[ok], expect, rtol=1e-12,
                               atol=1e-14 * np.abs(expect).max())
    nan = ~np.isfinite(on.brdf.values)
    assert np.all(np.isnan(on.mueller.values[nan]))


@pytest.mark.parametrize("model", ["rr", "paper"])
def test_mueller_matrices_are_physically_realisable(smooth_map, model):
    # deterministic Jones factors (Church's Q, the paper's HQ): |M_0j|, |M_i0| <= M00, the
    # light scattered from any fully polarised beam has a degree of polarisation of 1 (never
    # above), tr(M^T M) = 4 M00^2
    ds = _lobe(smooth_map, 40.0, 15.0, material=GLASS, wavelengths=[0.45e-6, 0.6e-6],
               resolution=24, polarimetric=True, model=model, polarization="church")
    d = realisability_defect(ds.mueller.values)
    assert d["row_excess"] <= 1e-12 and d["column_excess"] <= 1e-12
    assert d["max_dop"] <= 1 + 1e-9
    assert d["trace_defect"] <= 1e-9
    assert np.array_equal(ds.mueller.values[..., 0, 0], ds.brdf.values, equal_nan=True)


# -- the Stokes output -----------------------------------------------------------------------
def test_stokes_output_is_mueller_times_the_normalised_stokes_vector(smooth_map):
    kw = {"wavelengths": [LAM], "resolution": 16}
    s_pol = _lobe(smooth_map, 45.0, polarimetric=True, stokes=(2.0, 2.0, 0.0, 0.0), **kw)
    p_pol = _lobe(smooth_map, 45.0, stokes=(1.0, -1.0, 0.0, 0.0), **kw)
    assert "mueller" not in p_pol  # --stokes alone writes only brdf_stokes
    assert s_pol.brdf_stokes.dims == ("wavelength", "v", "u", "stokes")
    assert s_pol.attrs["incident_stokes"] == [1.0, 1.0, 0.0, 0.0]
    m = s_pol.mueller.values
    np.testing.assert_allclose(s_pol.brdf_stokes.values, m @ np.array([1.0, 1.0, 0.0, 0.0]))
    # natural light is the mean of s and p: their mean intensity is brdf
    mean = 0.5 * (s_pol.brdf_stokes.values[..., 0] + p_pol.brdf_stokes.values[..., 0])
    np.testing.assert_allclose(mean, s_pol.brdf.values, rtol=1e-12)


@pytest.mark.parametrize(("stokes", "match"), [
    ((1, 0.8, 0.8, 0), "degree of polarisation"), ((0, 0, 0, 0), "S0"),
    ((1, 0, 0), "four"), ((1, np.nan, 0, 0), "finite")])
def test_bad_stokes_vectors_are_refused(stokes, match):
    with pytest.raises(ScatterkitValueError, match=match):
        check_stokes(stokes)


# -- the geometric route: Fresnel at the facet -------------------------------------------------
def test_geometric_route_mueller_matches_scatmech_facet_model():
    brdf = pytest.importorskip("pySCATMECH.brdf")
    # a pitch far above the wavelength: the facet (geometric-optics) route, whose factor is
    # Fresnel reflection at the specular facet; its Mueller matrix over m00 against SCATMECH's
    # Facet_BRDF_Model (the slope density and shadowing only scale m00)
    hm = synth.gaussian_random_surface((64, 64), 1e-6, 1e-6, 4e-6, seed=2)
    ts, ps = np.array([(t, p) for p in (0.0, 45.0, 90.0, 180.0) for t in (20.0, 45.0)]).T
    ex, ey = _map_directions(ts, ps, 0.0)
    ds = _lobe(hm, 30.0, method="geometric", wavelengths=[LAM], directions=(ex, ey),
               polarimetric=True)
    assert ds.attrs["route"] == "geometric" and ds.attrs["polarimetric_treatment"] == "kirchhoff"
    model = brdf.BRDF_Model("Facet_BRDF_Model")
    model.setParameters({"lambda": 0.5, "substrate": f"({AL.real},{AL.imag})", "sdf.s": 0.3})
    m = ds.mueller.values[0]
    lit = np.flatnonzero(m[:, 0, 0] > 0)
    assert lit.size >= 7  # the slopes (rms about 0.35) reach nearly all these directions
    for n in lit:
        ref = np.asarray(model.MuellerBRDF(math.radians(30.0), math.radians(ts[n]),
                                           math.radians(ps[n])))
        np.testing.assert_allclose(m[n] / m[n, 0, 0], ref / ref[0, 0], atol=1e-9)


def test_add_polarimetric_refuses_a_mixed_treatment_without_its_split(smooth_map):
    ds = _lobe(smooth_map, 30.0, wavelengths=[LAM], resolution=8)  # the default: "auto"
    assert ds.attrs["polarization_treatment"] == "auto" and "kirchhoff_share" in ds
    with pytest.raises(ScatterkitValueError, match="kirchhoff_share"):
        add_polarimetric(ds.drop_vars("kirchhoff_share"))
    own = add_polarimetric(ds)  # the lobe's own split
    assert np.array_equal(own.mueller.values[..., 0, 0], ds.brdf.values, equal_nan=True)
    assert realisability_defect(own.mueller.values)["row_excess"] <= 1e-12
    share = np.full(ds.brdf.shape, 0.25)
    mixed = add_polarimetric(ds, kirchhoff_share=share)
    assert np.array_equal(mixed.mueller.values[..., 0, 0], ds.brdf.values, equal_nan=True)


# -- files: the lobe through the loader, plot and export; the table ------------------------------
@pytest.fixture(scope="module")
def surface_file(tmp_path_factory):
    from scatterkit.data_formats import write
    from scatterkit.heightmap import HeightMap

    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("m") / "s.x3p"
    write(HeightMap(rng.normal(scale=5e-9, size=(64, 64)), 0.25e-6, 0.25e-6), path)
    return path


def test_cli_polarimetric_lobe_is_read_by_load_plot_and_export(surface_file, tmp_path, capsys):
    from scatterkit.cli.main import main

    out = tmp_path / "lobe.nc"
    code = main(["brdf", str(surface_file), "--source-radius", "8mm", "--source-distance",
                 "30cm", "--theta-i", "30", "--wavelengths", "450nm,600nm", "--ior",
                 "0.96+6.69j", "--resolution", "16", "--polarimetric", "--stokes", "1,0,1,0",
                 "-o", str(out)])
    assert code == 0
    assert "polarimetric: mueller" in capsys.readouterr().out
    ds, kind = scatterkit.load(out)
    assert kind == "lobe"
    assert ds.mueller.dims == ("wavelength", "v", "u", "row", "col")
    assert ds.mueller.attrs["units"] == "1/sr" and "SCATMECH" in ds.mueller.attrs[
        "stokes_convention"]
    assert ds.row.values.tolist() == [0, 1, 2, 3] and ds.col.values.tolist() == [0, 1, 2, 3]
    assert np.array_equal(ds.mueller.values[..., 0, 0], ds.brdf.values, equal_nan=True)
    assert ds.brdf_stokes.dims == ("wavelength", "v", "u", "stokes")
    assert main(["plot", str(out), "-o", str(tmp_path / "p.png")]) == 0
    for fmt, suffix in (("csv", ".csv"), ("zemax", ".bsdf")):
        capsys.readouterr()
        assert main(["export", str(out), "--format", fmt, "-o", str(tmp_path / f"e{suffix}")]
                    ) == 0
        assert "mueller and brdf_stokes (polarimetric) not exported" in capsys.readouterr().out


def test_cli_refuses_a_bad_stokes_vector_with_exit_2(surface_file, tmp_path, capsys):
    from scatterkit.cli.main import main

    with pytest.raises(SystemExit) as info:  # a usage error: the usage line and one line
        main(["brdf", str(surface_file), "--source-radius", "8mm", "--source-distance",
              "30cm", "--resolution", "8", "--stokes", "1,1,1,0", "-o", str(tmp_path / "x.nc")])
    assert info.value.code == 2
    usage, error = capsys.readouterr().err.strip().splitlines()
    assert usage.startswith("usage: scatterkit brdf") and "degree of polarisation 1.414" in error
    assert not (tmp_path / "x.nc").exists()


def test_polarimetric_table_holds_mueller_and_its_entries_read_back(surface_file, tmp_path):
    from scatterkit.products import table_entry
    from scatterkit.tables import brdf_table

    hm = scatterkit.read(surface_file)
    out = tmp_path / "t.nc"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        brdf_table(hm, out, theta_i_rad=np.radians([20.0, 50.0]), source_ratio=[0.01, 0.03],
                   material=AL, wavelengths=[0.45e-6, 0.6e-6], resolution=8, workers=0,
                   polarimetric=True, polarization="church")
    ds, kind = scatterkit.load(out)
    assert kind == "table"
    assert ds.mueller.dims == ("theta_i", "source_ratio", "wavelength", "v", "u", "row", "col")
    assert ds.mueller.dtype == np.float32
    assert np.array_equal(ds.mueller.values[..., 0, 0], ds.brdf.values, equal_nan=True)
    entry = table_entry(ds, theta_i_rad=math.radians(50.0), source_index=1)
    assert entry.mueller.dims == ("wavelength", "v", "u", "row", "col")
    # the entry's matrices are those scatterkit.brdf gives for that lobe (float32 rounding)
    lobe = add_polarimetric(entry.drop_vars("mueller"))
    ok = np.isfinite(lobe.brdf.values) & (lobe.brdf.values > 0)
    np.testing.assert_allclose(entry.mueller.values[ok], lobe.mueller.values[ok], rtol=1e-6,
                               atol=1e-6 * float(np.nanmax(lobe.brdf.values)))
    assert realisability_defect(ds.mueller.values)["max_dop"] <= 1 + 1e-5


def test_table_cli_refuses_a_polarimetric_table_beyond_the_memory(surface_file, tmp_path,
                                                                  capsys, monkeypatch):
    from scatterkit.cli.main import main

    monkeypatch.setenv("SCATTERKIT_MEMORY_LIMIT", "600MiB")
    args = ["table", str(surface_file), "--theta-i", "0:60:7", "--angular-radius", "0.5,1,2",
            "--resolution", "128", "-o", str(tmp_path / "t.nc"), "--workers", "0"]
    code = main([*args, "--polarimetric"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Mueller" in err[0] and "--polarimetric" in err[0]
    assert not (tmp_path / "t.nc").exists()


def test_netcdf_round_trip_keeps_the_mueller_variable(smooth_map, tmp_path):
    ds = _lobe(smooth_map, 30.0, wavelengths=[LAM], resolution=8, polarimetric=True)
    path = tmp_path / "l.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    back = xr.open_dataset(path, engine="h5netcdf")
    np.testing.assert_array_equal(back.mueller.values, ds.mueller.values)
    assert back.mueller.attrs["frames"] == ds.mueller.attrs["frames"]


def test_cli_polarimetric_table_is_read_by_load_plot_and_export(surface_file, tmp_path, capsys):
    from scatterkit.cli.main import main

    out = tmp_path / "t.nc"
    assert main(["table", str(surface_file), "--theta-i", "20,40", "--angular-radius", "1",
                 "--wavelengths", "450nm,600nm", "--resolution", "8", "--workers", "0",
                 "--polarimetric", "--polarization", "church", "-q", "-o", str(out)]) == 0
    ds, kind = scatterkit.load(out)
    assert kind == "table" and ds.mueller.shape == (2, 1, 2, 8, 8, 4, 4)
    assert ds.attrs["polarimetric_treatment"] == "church"
    assert main(["plot", str(out), "--theta-i", "40", "--source-index", "0", "-o",
                 str(tmp_path / "e.png")]) == 0
    capsys.readouterr()
    assert main(["export", str(out), "--format", "zemax", "--source-index", "0", "-o",
                 str(tmp_path / "t.bsdf")]) == 0
    assert "mueller (polarimetric) not exported" in capsys.readouterr().out
