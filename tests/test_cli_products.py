"""plot, view, export and simulate-measurement read every result kind (issues 14 and 19).

A table entry is chosen with ``--theta-i`` and ``--source-index``; a flatland result is a curve
(plot, view) or a CSV (export); ``view`` never fails because the patch cannot be drawn.
"""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
import xarray as xr

from scatterkit.cli.main import main
from scatterkit.heightmap import HeightMap


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    import tifffile

    d = tmp_path_factory.mktemp("results")
    rng = np.random.default_rng(0)
    # a float TIFF without units, as the README's `brdf surface.tif --z-unit nm --pitch 0.1um`
    tifffile.imwrite(d / "surface.tif", (rng.normal(size=(48, 48)) * 5).astype(np.float32))
    argv = ["--z-unit", "nm", "--pitch", "0.25um", "--source-radius", "2mm",
            "--source-distance", "30cm", "--theta-i", "20", "--wavelengths", "500nm:600nm:2",
            "-q"]
    assert main(["brdf", str(d / "surface.tif"), *argv, "--resolution", "24",
                 "-o", str(d / "lobe.nc")]) == 0
    assert main(["table", str(d / "surface.tif"), *argv[:4], "--theta-i", "0,20",
                 "--source-radius", "1mm", "--source-distance", "10cm,1m", "--wavelengths",
                 "500nm:600nm:2", "--resolution", "24", "--workers", "0", "-q",
                 "-o", str(d / "table.nc")]) == 0
    np.savetxt(d / "profile.csv", 20 * np.sin(np.arange(512) * 0.25))
    assert main(["flatland", str(d / "profile.csv"), "--z-unit", "nm", "--pitch", "0.25um",
                 "--angles", "128", "--wavelengths", "500nm,550nm,600nm", "-q",
                 "-o", str(d / "flat.nc")]) == 0
    return d


@pytest.fixture(scope="module")
def offscreen():
    from scatterkit.viz import lobe3d

    lobe3d.configure_offscreen()
    pytest.importorskip("pyvista", reason="pyvista not installed (pip install .[viz])")
    code = ("from scatterkit.viz import lobe3d; lobe3d.configure_offscreen(); import pyvista as "
            "pv; p = pv.Plotter(off_screen=True, window_size=(16, 16)); p.add_mesh(pv.Sphere());"
            " p.screenshot(return_img=True)")
    probe = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=120)
    if probe.returncode != 0:
        pytest.skip("no off-screen OpenGL (Debian: libegl1 libgl1-mesa-dri, or libosmesa6)")


def _err_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


# -- plot -------------------------------------------------------------------------------------
@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
def test_plot_draws_one_entry_of_a_table(files, tmp_path):
    out = tmp_path / "t.png"
    assert main(["plot", str(files / "table.nc"), "--theta-i", "20", "--source-index", "1",
                 "-o", str(out), "-q"]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(("extra", "words"), [
    ([], "holds 2 incidences (0, 20 deg); choose one with --theta-i"),
    (["--theta-i", "20"], "choose one with --source-index (0..1)"),
    (["--theta-i", "25", "--source-index", "0"], "no incidence at theta_i = 25 deg"),
])
def test_plot_of_a_table_says_which_entry_to_choose(files, tmp_path, capsys, extra, words):
    assert main(["plot", str(files / "table.nc"), *extra, "-o", str(tmp_path / "t.png")]) == 2
    assert words in _err_line(capsys)
    assert not (tmp_path / "t.png").exists()


def test_plot_draws_a_flatland_curve(files, tmp_path):
    for extra in ([], ["--wavelength", "550nm", "--linear"]):
        out = tmp_path / "f.png"
        assert main(["plot", str(files / "flat.nc"), *extra, "-o", str(out), "-q"]) == 0
        assert out.read_bytes()[:4] == b"\x89PNG"


def test_flatland_curve_figure_marks_the_mirror_and_plots_the_file(files):
    from scatterkit.viz.flatland_curve import flatland_curve_figure

    with xr.open_dataset(files / "flat.nc", engine="h5netcdf") as ds:
        ds = ds.load()
    fig = flatland_curve_figure(ds, wavelength_m=550e-9)
    ax = fig.axes[0]
    _, y = ax.lines[0].get_data()
    assert np.allclose(y, ds["brdf"].sel(wavelength=550e-9, method="nearest").values)
    mirror = [ln for ln in ax.lines[1:] if np.ptp(ln.get_xdata()) == 0]
    assert mirror
    assert mirror[0].get_xdata()[0] == pytest.approx(-math.degrees(ds.attrs["theta_i_rad"]))


@pytest.mark.parametrize(("name", "kind", "words"), [
    ("flat.nc", "cuts", "--kind cuts is for a lobe; "),
    ("lobe.nc", "curve", "--kind curve is for a flatland result; "),
])
def test_plot_kind_must_fit_the_result(files, tmp_path, capsys, name, kind, words):
    assert main(["plot", str(files / name), "--kind", kind, "-o", str(tmp_path / "x.png")]) == 2
    assert words in _err_line(capsys)


# -- export -----------------------------------------------------------------------------------
def test_export_writes_a_flatland_curve_as_csv(files, tmp_path):
    from scatterkit.exchange import read_csv

    assert main(["export", str(files / "flat.nc"), "--format", "csv", "-q",
                 "-o", str(tmp_path / "f.csv")]) == 0
    table = read_csv(tmp_path / "f.csv")
    with xr.open_dataset(files / "flat.nc", engine="h5netcdf") as ds:
        assert table["brdf_per_rad"].size == ds["brdf"].size
        back = table["brdf_per_rad"].reshape(ds["brdf"].shape)
        assert np.allclose(back, ds["brdf"].values, rtol=1e-8)
        assert np.allclose(table["theta_o_deg"][: ds.sizes["theta_o"]],
                           np.degrees(ds["theta_o"].values))
    assert table["meta"]["theta_i_deg"] == pytest.approx(30.0)


def test_export_of_a_flatland_result_to_zemax_says_why_not(files, tmp_path, capsys):
    assert main(["export", str(files / "flat.nc"), "--format", "zemax",
                 "-o", str(tmp_path / "f.bsdf")]) == 2
    assert "export it with --format csv" in _err_line(capsys)


def test_export_one_table_entry_equals_the_table_values(files, tmp_path):
    from scatterkit.exchange import read_csv

    assert main(["export", str(files / "table.nc"), "--format", "csv", "--theta-i", "20",
                 "--source-index", "1", "-q", "-o", str(tmp_path / "e.csv")]) == 0
    entry = read_csv(tmp_path / "e.csv")
    with xr.open_dataset(files / "table.nc", engine="h5netcdf") as ds:
        values = ds["brdf"].isel(theta_i=1, source_ratio=1).values
        u, v = np.meshgrid(ds.u.values, ds.v.values)
        inside = u * u + v * v < 1
        want = np.concatenate([values[k][inside] for k in range(values.shape[0])])
    assert np.allclose(entry["brdf_per_sr"], want, equal_nan=True, rtol=1e-6)
    assert main(["export", str(files / "table.nc"), "--format", "zemax", "--theta-i", "20",
                 "--source-index", "1", "-q", "-o", str(tmp_path / "e.bsdf")]) == 0
    assert "AngleOfIncidence  1" in (tmp_path / "e.bsdf").read_text()


def test_simulate_measurement_reads_a_table_entry(files, tmp_path):
    assert main(["simulate-measurement", str(files / "table.nc"), "--theta-i", "20",
                 "--source-index", "0", "--seed", "1", "-q",
                 "-o", str(tmp_path / "d.csv")]) == 0
    assert "theta_i_deg = 20" in (tmp_path / "d.csv").read_text()


# -- view -------------------------------------------------------------------------------------
def _png(path):
    import matplotlib.image as mpimg

    return mpimg.imread(path)


def test_view_of_a_lobe_from_a_unitless_tiff_draws_its_patch(files, tmp_path, offscreen,
                                                            capsys):
    # issue 14: the README's view step stopped at "the tiff file does not state the height
    # unit"; the lobe now keeps what is needed to draw its patch
    with_patch, without = tmp_path / "a.png", tmp_path / "b.png"
    args = ["--size", "160x120", "-q"]
    assert main(["view", str(files / "lobe.nc"), *args, "--screenshot", str(with_patch)]) == 0
    assert main(["view", str(files / "lobe.nc"), *args, "--no-surface",
                 "--screenshot", str(without)]) == 0
    assert capsys.readouterr().err == ""
    assert not np.allclose(_png(with_patch), _png(without))  # the patch is drawn


def test_view_warns_and_draws_the_lobe_when_the_patch_cannot_be_read(files, tmp_path,
                                                                    offscreen, capsys):
    with xr.open_dataset(files / "lobe.nc", engine="h5netcdf") as ds:
        old = ds.drop_vars("surface_preview").load()  # a lobe file from before the preview
    old.to_netcdf(tmp_path / "old.nc", engine="h5netcdf")
    png = tmp_path / "v.png"
    assert main(["view", str(tmp_path / "old.nc"), "--size", "96x96",
                 "--screenshot", str(png)]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "cannot draw the patch" in err and "--z-unit" in err
    assert png.read_bytes()[:4] == b"\x89PNG"
    # with the units on the command line the surface file is drawn
    assert main(["view", str(tmp_path / "old.nc"), "--surface", str(files / "surface.tif"),
                 "--z-unit", "nm", "--pitch", "0.25um", "--size", "96x96", "-q",
                 "--screenshot", str(png)]) == 0
    assert capsys.readouterr().err == ""


def test_view_shows_a_table_entry_and_a_flatland_curve(files, tmp_path, offscreen):
    for argv in (["view", str(files / "table.nc"), "--theta-i", "0", "--source-index", "1"],
                 ["view", str(files / "flat.nc")]):
        png = tmp_path / "v.png"
        assert main([*argv, "--size", "96x96", "-q", "--screenshot", str(png)]) == 0
        img = _png(png)
        assert img.shape[:2] == (96, 96) and np.ptp(img) > 0


def test_view_refuses_to_mix_lobes_and_curves(files, capsys):
    pytest.importorskip("pyvista")
    assert main(["view", str(files / "lobe.nc"), str(files / "flat.nc"),
                 "--screenshot", "x.png"]) == 2
    assert "not both at once" in _err_line(capsys)


def test_brdf_records_its_command_line_and_patch(files):
    import scatterkit

    ds, kind = scatterkit.load(files / "lobe.nc")
    assert kind == "lobe" and "--z-unit nm" in ds.attrs["command_line"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # reading the preview needs no unit
        from scatterkit.products import patch_from_lobe

        patch = patch_from_lobe(ds)
    assert isinstance(patch, HeightMap) and patch.shape == (48, 48)
    assert patch.pitch_x_m == pytest.approx(0.25e-6)
    assert np.nanstd(patch.heights_m) == pytest.approx(5e-9, rel=0.1)  # nm as given
