"""Tests of ``scatterkit brdf``: the file contract, the summary, and bad input (exit 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from scatterkit.cli.main import main
from scatterkit.data_formats import write
from scatterkit.heightmap import HeightMap


@pytest.fixture(scope="module")
def surface(tmp_path_factory):
    rng = np.random.default_rng(0)
    h = rng.normal(scale=5e-9, size=(64, 64))
    path = tmp_path_factory.mktemp("s") / "s.x3p"
    write(HeightMap(h, 0.25e-6, 0.25e-6), path)
    return path


def test_brdf_command_writes_the_lobe_file_and_a_summary(surface, tmp_path, capsys):
    out = tmp_path / "lobe.nc"
    code = main(["brdf", str(surface), "--source-radius", "8mm", "--source-distance", "30cm",
                 "--theta-i", "30", "--wavelengths", "450nm:650nm:3", "--ior", "0.96+6.69j",
                 "--resolution", "32", "-o", str(out), "--plot", str(tmp_path / "lobe.png")])
    assert code == 0
    text = capsys.readouterr().out
    assert "albedo" in text and "coherence radius" in text and "runtime" in text
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.brdf.dims == ("wavelength", "v", "u") and ds.brdf.shape == (3, 32, 32)
    assert ds.attrs["theta_i_rad"] == pytest.approx(np.radians(30))
    assert ds.attrs["source_radius_m"] == pytest.approx(8e-3)
    assert ds.attrs["source_distance_m"] == pytest.approx(0.3)
    assert len(ds.attrs["surface_sha256"]) == 64
    assert np.allclose(ds.n.values, 0.96) and np.allclose(ds.kappa.values, 6.69)
    assert (tmp_path / "lobe.png").read_bytes()[:4] == b"\x89PNG"


def test_single_wavelength_and_named_material(surface, tmp_path):
    out = tmp_path / "l.nc"
    assert main(["brdf", str(surface), "--source-radius", "1mm", "--source-distance", "1m",
                 "--wavelength", "550nm", "--material", "gold", "--resolution", "16",
                 "-q", "-o", str(out)]) == 0
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.wavelength.values == pytest.approx([550e-9])
    assert ds.attrs["material"].lower().startswith("gold")


@pytest.mark.parametrize(("extra", "message"), [
    (["--source-radius", "40cm", "--source-distance", "30cm"], "radius"),
    (["--source-radius", "8mm", "--source-distance", "30cm", "--material", "unobtainium"],
     "unobtainium"),
])
def test_bad_arguments_exit_2_with_one_line(surface, tmp_path, capsys, extra, message):
    code = main(["brdf", str(surface), *extra, "--resolution", "8", "-o", str(tmp_path / "x.nc")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0].lower()


def test_an_angle_out_of_range_is_a_usage_error_in_degrees(surface, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["brdf", str(surface), "--source-radius", "8mm", "--source-distance", "30cm",
              "--theta-i", "90", "--resolution", "8", "-o", str(tmp_path / "x.nc")])
    assert info.value.code == 2
    usage, error = capsys.readouterr().err.strip().splitlines()  # two lines, no dump
    assert usage.startswith("usage: scatterkit brdf SURFACE")
    assert "--theta-i: must lie in [0, 90) degrees, got 90" in error


def test_missing_source_options_are_a_usage_error(surface, capsys):
    with pytest.raises(SystemExit) as info:
        main(["brdf", str(surface), "-o", "x.nc"])
    assert info.value.code == 2
    assert "--source-radius" in capsys.readouterr().err


def test_curvature_option_reaches_the_engine_and_the_summary(surface, tmp_path, capsys):
    out = tmp_path / "curved.nc"
    code = main(["brdf", str(surface), "--source-radius", "8mm", "--source-distance", "30cm",
                 "--wavelength", "550nm", "--resolution", "16", "--curvature", "on",
                 "-o", str(out)])
    assert code == 0
    assert "curvature: applied (curvature='on')" in capsys.readouterr().out
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.attrs["curvature"] == "on" and int(ds.attrs["curvature_applied"]) == 1
    # 16 um patch at 30 cm, 550 nm: pi (8 um)^2 / (lambda s) = 1.2e-3 rad
    assert ds.attrs["curvature_phase_edge_rad"] == pytest.approx(
        math.pi * 8e-6**2 / (550e-9 * 0.3), rel=1e-9)


def test_default_curvature_is_applied_for_a_near_source(surface, tmp_path, capsys):
    """16 um patch 2 mm from a 0.05 mm source: pi (8 um)^2 / (550 nm x 2 mm) = 0.18 rad at the
    edge, above auto's 0.1 rad."""
    out = tmp_path / "near.nc"
    code = main(["brdf", str(surface), "--source-radius", "0.05mm", "--source-distance", "2mm",
                 "--wavelength", "550nm", "--resolution", "16", "-o", str(out)])
    assert code == 0
    assert "curvature: applied (auto)" in capsys.readouterr().out
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.attrs["curvature"] == "auto" and int(ds.attrs["curvature_applied"]) == 1
