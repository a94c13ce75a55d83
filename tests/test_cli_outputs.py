"""Every command against output trouble: read-only folders, unknown suffixes, files held open,
Ctrl-C, missing optional packages, jobs too large for the machine (issue 14).

What each command must do: refuse a bad output before computing (one line, exit 2), write
through a temporary file renamed on success (so a file another program holds open is replaced,
not corrupted, and Ctrl-C leaves nothing partial: exit 130), and never lose a finished result
to an output problem.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from _folders import read_only_folder

from scatterkit.cli.main import main
from scatterkit.data_formats import write
from scatterkit.heightmap import HeightMap

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "examples" / "render" / "classic.toml"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Small inputs of every kind, made by the commands themselves."""
    d = tmp_path_factory.mktemp("inputs")
    rng = np.random.default_rng(0)
    write(HeightMap(rng.normal(scale=5e-9, size=(48, 48)), 0.25e-6, 0.25e-6), d / "s.x3p")
    np.savetxt(d / "profile.csv", 1e3 * np.sin(np.arange(256) * 0.2))  # nm
    common = ["--source-radius", "2mm", "--source-distance", "30cm", "--theta-i", "20",
              "--wavelengths", "500nm:600nm:2", "-q"]
    assert main(["brdf", str(d / "s.x3p"), *common, "--resolution", "24",
                 "-o", str(d / "lobe.nc")]) == 0
    assert main(["table", str(d / "s.x3p"), "--theta-i", "0,20", "--source-radius", "1mm",
                 "--source-distance", "10cm,1m", "--wavelengths", "500nm:600nm:2",
                 "--resolution", "16", "--workers", "0", "-q", "-o", str(d / "table.nc")]) == 0
    assert main(["flatland", str(d / "profile.csv"), "--z-unit", "nm", "--pitch", "0.25um",
                 "--angles", "64", "--wavelengths", "500nm,600nm", "-q",
                 "-o", str(d / "flat.nc")]) == 0
    (d / "data.csv").write_text("# theta_i_deg = 20\n# wavelength_nm = 550\n"
                                + "".join(f"{t},0,{1 + t},0.1\n" for t in range(-30, -10, 2)))
    return d


def _argv(command: str, d: Path, out: Path) -> list[str]:
    """A quick invocation of ``command`` that writes ``out`` (named with the right suffix)."""
    s, lobe = str(d / "s.x3p"), str(d / "lobe.nc")
    return {
        "convert": ["convert", s, str(out.with_suffix(".x3p")), "-q"],
        "synth": ["synth", "gaussian", "--shape", "16", "--rms", "5nm", "--corr-length", "1um",
                  "-o", str(out.with_suffix(".x3p")), "-q"],
        "brdf": ["brdf", s, "--source-radius", "2mm", "--source-distance", "30cm",
                 "--wavelength", "550nm", "--resolution", "16", "-q",
                 "-o", str(out.with_suffix(".nc"))],
        "validate": ["validate", "flatland", str(d / "profile.csv"), "--z-unit", "nm",
                     "--pitch", "0.25um", "--angles", "32", "--wavelengths", "550nm,600nm",
                     "-q", "-o", str(out.parent / (out.stem + "_report"))],
        "flatland": ["flatland", str(d / "profile.csv"), "--z-unit", "nm", "--pitch", "0.25um",
                     "--angles", "32", "--wavelengths", "550nm,600nm", "-q",
                     "-o", str(out.with_suffix(".nc"))],
        "table": ["table", s, "--theta-i", "0", "--angular-radius", "0.1", "--resolution", "8",
                  "--wavelengths", "550nm,600nm", "--workers", "0", "-q",
                  "-o", str(out.with_suffix(".nc"))],
        "export": ["export", lobe, "--format", "csv", "-q", "-o", str(out.with_suffix(".csv"))],
        "view": ["view", lobe, "-q", "--screenshot", str(out.with_suffix(".png")),
                 "--size", "64x64"],
        "plot": ["plot", lobe, "-q", "-o", str(out.with_suffix(".png"))],
        "fit": ["fit", str(d / "data.csv"), "--surface", s, "--max-steps", "10", "-q",
                "-o", str(out.with_suffix(".nc"))],
        "simulate-measurement": ["simulate-measurement", lobe, "-q",
                                 "-o", str(out.with_suffix(".csv"))],
        "render": ["render", str(SCENE), "--spp", "0.01", "-q",
                   "-o", str(out.with_suffix(".nc"))],
    }[command]


WRITERS = ("convert", "synth", "brdf", "validate", "flatland", "table", "export", "view",
           "plot", "fit", "simulate-measurement", "render")


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, lines
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("command", WRITERS)
def test_read_only_output_folder_is_refused_before_computing(inputs, tmp_path, capsys, command,
                                                             monkeypatch):
    if command == "view":
        pytest.importorskip("pyvista")
    if command == "fit":
        pytest.importorskip("emcee")
        pytest.importorskip("arviz")
    # nothing may be computed: the engines fail the test if they are reached
    import scatterkit.flatland.datasets
    import scatterkit.lobe.dataset
    import scatterkit.tables

    def reached(*a, **k):
        raise AssertionError("computed before checking the output")

    # patched where the commands look them up (the modules that call them)
    for mod, name in ((scatterkit.lobe.dataset, "evaluate"), (scatterkit.tables, "brdf_table"),
                      (scatterkit.flatland.datasets, "flatland_brdf")):
        monkeypatch.setattr(mod, name, reached)
    with read_only_folder(tmp_path) as ro:
        if ro is None:
            pytest.skip("no way to make a read-only folder on this machine")
        before = sorted(os.listdir(ro))
        t0 = time.perf_counter()
        assert main(_argv(command, inputs, ro / "out")) == 2
        line = _one_error_line(capsys.readouterr().err)
        assert "cannot write into" in line, line
        assert sorted(os.listdir(ro)) == before
        assert time.perf_counter() - t0 < 60


@pytest.mark.parametrize("command", [c for c in WRITERS if c != "validate"])
def test_unknown_output_suffix_is_refused_naming_the_right_one(inputs, tmp_path, capsys,
                                                               command):
    if command == "view":
        pytest.importorskip("pyvista")
    argv = _argv(command, inputs, tmp_path / "out")
    i = next(k for k, a in enumerate(argv) if a.startswith(str(tmp_path)))
    argv[i] = str(Path(argv[i]).with_suffix(".txt"))
    assert main(argv) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "'.txt'" in line or ".txt" in line
    assert not any(tmp_path.iterdir())


def test_brdf_into_a_folder_under_a_regular_file_is_one_line(inputs, tmp_path, capsys):
    (tmp_path / "plain").write_text("x")
    assert main(_argv("brdf", inputs, tmp_path / "plain" / "out")) == 2
    assert "is a file, not a folder" in _one_error_line(capsys.readouterr().err)


def test_plot_into_a_read_only_folder_leaves_no_lobe_behind(inputs, tmp_path, capsys):
    # issue 14: `brdf ... --plot ro/lobe.png` used to write the .nc and then crash
    with read_only_folder(tmp_path) as ro:
        if ro is None:
            pytest.skip("no way to make a read-only folder on this machine")
        argv = [*_argv("brdf", inputs, tmp_path / "lobe"), "--plot", str(ro / "lobe.png")]
        assert main(argv) == 2
        assert "--plot" in _one_error_line(capsys.readouterr().err)
        assert not (tmp_path / "lobe.nc").exists()


_HOLD = textwrap.dedent("""
    import sys, h5py
    f = h5py.File(sys.argv[1], "r")
    print("open", flush=True)
    sys.stdin.readline()
""")


@pytest.mark.parametrize("command", ["brdf", "flatland", "table"])
def test_output_held_open_by_another_program_is_replaced(inputs, tmp_path, command):
    argv = _argv(command, inputs, tmp_path / "out")
    out = Path(argv[argv.index("-o") + 1])
    xr.Dataset({"old": ("x", np.arange(3))}).to_netcdf(out, engine="h5netcdf")
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        assert main(argv) == 0
        with xr.open_dataset(out, engine="h5netcdf") as ds:
            assert "old" not in ds and "brdf" in ds
        assert holder.poll() is None  # the other program is unaffected
    finally:
        holder.communicate("\n", timeout=30)
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]


def test_a_failed_final_write_saves_the_lobe_elsewhere(inputs, tmp_path, capsys, monkeypatch):
    import errno

    from scatterkit import output

    def busy(src, dst):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(output, "_move", busy)  # the folder turned read-only mid-run
    argv = _argv("brdf", inputs, tmp_path / "lobe")
    assert main(argv) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "read-only file system" in line and "saved to" in line
    rescued = Path(line.split("saved to ")[1].split(" instead")[0])
    with xr.open_dataset(rescued, engine="h5netcdf") as ds:
        assert ds["brdf"].shape == (1, 16, 16)


def test_interrupt_while_writing_leaves_no_partial_file(inputs, tmp_path, capsys, monkeypatch):
    real = xr.Dataset.to_netcdf

    def half_then_interrupt(self, path, *a, **k):
        real(self, path, *a, **k)
        Path(path).write_bytes(Path(path).read_bytes()[:100])
        raise KeyboardInterrupt

    monkeypatch.setattr(xr.Dataset, "to_netcdf", half_then_interrupt)
    assert main(_argv("brdf", inputs, tmp_path / "lobe")) == 130
    assert "interrupted" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


_SLOW_BRDF = ["brdf", "{s}", "--source-radius", "2mm", "--source-distance", "30cm",
              "--wavelengths", "400nm:700nm:64", "--resolution", "1024", "-o", "{out}"]


@pytest.mark.parametrize("command", ["brdf", "table", "table-workers"])
def test_ctrl_c_exits_130_and_leaves_no_partial_file(inputs, tmp_path, command):
    s = str(inputs / "s.x3p")
    if command == "brdf":
        argv = [a.format(s=s, out=tmp_path / "lobe.nc") for a in _SLOW_BRDF]
    else:
        argv = ["table", s, "--theta-i", "0:60:7", "--angular-radius", "0.01:1:8:log",
                "--resolution", "256", "-o", str(tmp_path / "t.nc")]
        argv += ["--workers", "0"] if command == "table" else ["--workers", "2"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # a process group of its own, signalled as a terminal's Ctrl-C signals the foreground group
    proc = subprocess.Popen([sys.executable, "-m", "scatterkit.cli.main", *argv],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
                            cwd=tmp_path, start_new_session=True)
    time.sleep(6.0 if command == "table-workers" else 4.0)  # well into the computation
    assert proc.poll() is None, proc.communicate()
    t0 = time.perf_counter()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert time.perf_counter() - t0 < 30  # busy workers are stopped, not waited for
    lines = [ln for ln in err.strip().splitlines() if "rough estimate" not in ln]
    assert lines == ["scatterkit: interrupted"], err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("module", "argv", "extra"), [
    ("pyvista", ["view", "{lobe}", "--screenshot", "{tmp}/v.png"], "scatterkit[viz]"),
    ("emcee", ["fit", "{d}/data.csv", "--surface", "{d}/s.x3p", "-o", "{tmp}/p.nc"],
     "scatterkit[fit]"),
    ("distributed", ["table", "{d}/s.x3p", "--theta-i", "0", "--angular-radius", "1",
                     "--scheduler", "tcp://127.0.0.1:1", "-o", "{tmp}/t.nc"],
     "scatterkit[distributed]"),
    ("OpenEXR", ["render", str(SCENE), "-o", "{tmp}/r.exr"], "OpenEXR"),
])
def test_missing_optional_package_is_one_line_naming_the_extra(inputs, tmp_path, capsys,
                                                               monkeypatch, module, argv, extra):
    for name in list(sys.modules):
        if name == module or name.startswith(module + "."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, module, None)  # `import module` now fails
    argv = [a.format(lobe=inputs / "lobe.nc", d=inputs, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert extra in line and "pip install" in line and "not installed" in line
    assert not any(tmp_path.iterdir())


def test_a_brdf_too_large_for_memory_is_refused_at_once_with_the_estimate(inputs, tmp_path,
                                                                          capsys, monkeypatch):
    import scatterkit.lobe.dataset

    monkeypatch.setenv("SCATTERKIT_MEMORY_LIMIT", "2GiB")
    monkeypatch.setattr(scatterkit.lobe.dataset, "evaluate",
                        lambda *a, **k: pytest.fail("computed"))
    argv = _argv("brdf", inputs, tmp_path / "lobe")
    argv[argv.index("--resolution") + 1] = "100000"
    t0 = time.perf_counter()
    assert main(argv) == 2
    assert time.perf_counter() - t0 < 1.0  # not timed for speed: no surface is even read
    line = _one_error_line(capsys.readouterr().err)
    assert "TiB of memory" in line and "2 GiB available" in line
    assert "--resolution 100000" in line and "--force" in line
    fits = int(line.split("(about ")[1].split(" fits")[0])
    assert 1000 < fits < 3000  # 2 GiB / (330 + 10) B per direction at one wavelength


@pytest.mark.parametrize("command", ["table", "export"])
def test_other_jobs_too_large_for_memory_are_refused(inputs, tmp_path, capsys, monkeypatch,
                                                     command):
    monkeypatch.setenv("SCATTERKIT_MEMORY_LIMIT", "1MiB")
    assert main(_argv(command, inputs, tmp_path / "out")) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "of memory" in line and "available" in line and "--force" in line


def test_force_runs_a_job_the_estimate_refuses(inputs, tmp_path, monkeypatch):
    monkeypatch.setenv("SCATTERKIT_MEMORY_LIMIT", "1MiB")
    assert main([*_argv("export", inputs, tmp_path / "out"), "--force"]) == 0
    assert (tmp_path / "out.csv").stat().st_size > 0


def test_a_large_export_prints_its_estimate_first(inputs, tmp_path, capsys, monkeypatch):
    from scatterkit.cli import _output

    monkeypatch.setattr(_output, "LARGE_OUTPUT_BYTES", 1e3)
    argv = _argv("export", inputs, tmp_path / "out")
    argv.remove("-q")
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "this export needs about" in err and "writing" in err
