"""Tests of the BRDF tables and executors (scatterkit.tables, ``scatterkit table``).

The tables must agree with :func:`scatterkit.brdf` entry by entry (the same code on the same
frequency response: bit for bit), whatever runs them (in-process, local processes, a Dask
LocalCluster on loopback), and survive interruptions, full disks and lost workers.
"""

from __future__ import annotations

import errno
import functools
import math
import os
import socket
import subprocess
import sys
import warnings

import numpy as np
import pytest

import scatterkit
from scatterkit import synth, tables
from scatterkit.errors import SamplingWarning, ScatterkitError, ScatterkitValueError
from scatterkit.heightmap import HeightMap
from scatterkit.source import NaturalSource

THETAS = np.radians([0.0, 35.0])
RATIOS = [0.02, 0.2]
WL = "450nm:650nm:2"
RES = 16


@pytest.fixture(scope="module")
def surface():
    # 6.4 um patch, pitch 0.2 um (resolves the whole hemisphere from 400 nm), rms 30 nm
    return synth.gaussian_random_surface(32, 0.2e-6, 30e-9, 1e-6, seed=7)


def _table(surface, path, **kw):
    args = dict(theta_i_rad=THETAS, source_ratio=RATIOS, wavelengths=WL, resolution=RES,
                workers=0)
    args.update(kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SamplingWarning)
        return tables.brdf_table(surface, path, **args)


def _load(path):
    import xarray as xr

    return xr.load_dataset(path, engine="h5netcdf")


@pytest.fixture(scope="module")
def reference(surface, tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "table.nc"
    _table(surface, path)
    return _load(path)


def _same(a, b):
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(np.nan_to_num(a), np.nan_to_num(b), rtol=1e-12, atol=0)


# -- grids -----------------------------------------------------------------------------------
def test_parse_grid_reads_linear_log_lists_and_lengths():
    from scatterkit.units import parse_length

    np.testing.assert_allclose(tables.parse_grid("0:80:9"), np.arange(0, 81, 10.0))
    np.testing.assert_allclose(tables.parse_grid("1cm:10m:4:log", parse=parse_length),
                               [0.01, 0.1, 1.0, 10.0])
    np.testing.assert_allclose(tables.parse_grid("1,2.5,4"), [1, 2.5, 4])
    assert tables.parse_grid("30").tolist() == [30.0]


@pytest.mark.parametrize("bad", ["0:80", "0:80:0", "0:80:3:cubic", "0:10:3:log", "a:b:3", ""])
def test_parse_grid_rejects_malformed_grids(bad):
    with pytest.raises(ScatterkitValueError):
        tables.parse_grid(bad)


# -- the table against the one-lobe API ---------------------------------------------------------
def test_table_entry_equals_scatterkit_brdf_bit_for_bit(surface, reference):
    ds = reference
    assert ds.brdf.dims == ("theta_i", "source_ratio", "wavelength", "v", "u")
    assert ds.brdf.dtype == np.float32 and ds.brdf.attrs["units"] == "1/sr"
    for i, j in [(0, 0), (1, 1)]:
        src = NaturalSource(RATIOS[j], 1.0, theta_i_rad=float(THETAS[i]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SamplingWarning)
            lobe = scatterkit.brdf(surface, src, wavelengths=WL, resolution=RES)
        _same(ds.brdf.values[i, j], lobe.brdf.values.astype(np.float32))
        np.testing.assert_allclose(ds.albedo.values[i, j], lobe.albedo.values, rtol=1e-12)
        np.testing.assert_allclose(ds.albedo_specular.values[i], lobe.albedo_specular.values,
                                   rtol=1e-12)
        np.testing.assert_allclose(ds.brdf_luminance.values[i, j],
                                   lobe.brdf_luminance.values, rtol=1e-5, equal_nan=True)


def test_one_frequency_response_per_incidence(surface, tmp_path, monkeypatch):
    from scatterkit.response import FrequencyResponse

    calls = []
    original = FrequencyResponse.compute.__func__

    def counting(cls, hm, **kw):
        calls.append(kw["theta_i_rad"])
        return original(cls, hm, **kw)

    monkeypatch.setattr(FrequencyResponse, "compute", classmethod(counting))
    tables.chunks._RESPONSES.clear()
    _table(surface, tmp_path / "t.nc", source_ratio=[0.0, 0.01, 0.1, 0.5])
    assert sorted(calls) == sorted(THETAS.tolist())  # one per incidence, not per source


def test_table_records_distances_and_angular_radii(surface, tmp_path):
    res = _table(surface, tmp_path / "d.nc", source_ratio=None, source_radius_m=1e-3,
                 source_distance_m=[0.01, 0.1])
    ds = _load(res.path)
    np.testing.assert_allclose(ds.source_distance.values, [0.01, 0.1])
    np.testing.assert_allclose(ds.source_ratio.values, [0.1, 0.01])
    np.testing.assert_allclose(np.sin(ds.angular_radius.values), [0.1, 0.01], rtol=1e-14)
    assert ds.attrs["source_axis"] == "distance" and ds.attrs["source_radius_m"] == 1e-3


# -- executors -------------------------------------------------------------------------------
def test_make_executor_shares_objects_once_in_process_and_locally():
    with tables.make_executor(workers=0) as ex:
        assert ex.kind == "serial"
        handle = ex.share(np.arange(4))
        assert ex.submit(np.sum, handle).result() == 6
    with tables.make_executor(workers=1) as ex:
        handle = ex.share(np.arange(5))
        assert ex.kind == "local" and ex.submit(np.sum, handle).result() == 10
    with pytest.raises(ScatterkitValueError):
        tables.make_executor(workers=-1)


def test_two_local_workers_give_the_serial_table(surface, reference, tmp_path):
    res = _table(surface, tmp_path / "p.nc", workers=2)
    assert res.computed == 2 and len(res.workers) >= 1
    _same(_load(res.path).brdf.values, reference.brdf.values)


def test_dask_local_cluster_gives_the_local_table_with_the_map_scattered_once(
        surface, reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    cluster_kw = dict(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                      host="127.0.0.1", dashboard_address=None)
    with distributed.LocalCluster(**cluster_kw) as cluster, distributed.Client(cluster) as client:
        ex = tables.make_executor(cluster.scheduler_address, timeout_s=10)
        shared = []
        original = ex.share
        ex.share = lambda obj: shared.append(type(obj).__name__) or original(obj)
        try:
            res = _table(surface, tmp_path / "dask.nc", executor=ex, sources_per_chunk=1)
        finally:
            ex.shutdown()
        assert shared == ["SurfacePayload"]  # once for four tasks
        assert res.computed == 4
        assert client.scheduler_info()["workers"]
    ds = _load(res.path)
    _same(ds.brdf.values, reference.brdf.values)
    np.testing.assert_allclose(ds.albedo.values, reference.albedo.values, rtol=1e-12)


def test_unreachable_scheduler_raises_a_clear_error():
    pytest.importorskip("distributed")
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(tables.ExecutorError, match="cannot reach the Dask scheduler"):
        tables.make_executor(f"tcp://127.0.0.1:{port}", timeout_s=1)


def _killer(hm, spec, i_theta, sources, *, marker):
    """Task that kills its worker process the first time it runs incidence 1."""
    if i_theta == 1 and not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)
    return tables.compute_chunk(hm, spec, i_theta, sources)


def test_lost_local_worker_is_replaced_and_the_sweep_finishes(surface, reference, tmp_path):
    task = functools.partial(_killer, marker=str(tmp_path / "killed"))
    res = _table(surface, tmp_path / "k.nc", workers=2, _task=task)
    assert (tmp_path / "killed").exists() and res.retries >= 1
    _same(_load(res.path).brdf.values, reference.brdf.values)


# -- faults: resume, full disk, interruption, unresolvable grids ----------------------------
def _failing_at(index):
    def task(hm, spec, i_theta, sources):
        if i_theta == index:
            raise ScatterkitValueError("simulated failure")
        return tables.compute_chunk(hm, spec, i_theta, sources)

    return task


def test_failed_sweep_keeps_finished_chunks_and_a_rerun_resumes(surface, reference, tmp_path):
    out = tmp_path / "r.nc"
    with pytest.raises(tables.SweepError, match="1 of 2 chunks are saved"):
        _table(surface, out, _task=_failing_at(1))
    assert not out.exists()
    assert len(list((tmp_path / "r.nc.parts").glob("chunk_*.npz"))) == 1
    res = _table(surface, out)
    assert (res.computed, res.skipped) == (1, 1)
    assert not (tmp_path / "r.nc.parts").exists()
    _same(_load(out).brdf.values, reference.brdf.values)
    again = _table(surface, out)  # a finished table is recognised and not recomputed
    assert (again.computed, again.skipped) == (0, 2)


def test_full_disk_gives_a_clear_error_no_corrupt_file_and_resumes(surface, reference,
                                                                   tmp_path, monkeypatch):
    out = tmp_path / "f.nc"
    original = tables.chunks.write_bytes
    calls = {"n": 0}

    def filling(fh, data):
        calls["n"] += 1
        if calls["n"] == 3:  # manifest, first chunk, then the disk is full
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        original(fh, data)

    # the manifest (tables.sweep) and the chunks (tables.chunks) are written through it
    for mod in (tables.sweep, tables.chunks):
        monkeypatch.setattr(mod, "write_bytes", filling)
    with pytest.raises(tables.SweepError, match=r"No space left on device.*rerun"):
        _table(surface, out)
    parts = tmp_path / "f.nc.parts"
    assert not out.exists()
    assert not list(parts.glob(".*.tmp")) and not list(tmp_path.glob(".*.tmp"))
    for chunk in parts.glob("chunk_*.npz"):  # what is there is complete
        np.load(chunk)["brdf"]
    for mod in (tables.sweep, tables.chunks):
        monkeypatch.setattr(mod, "write_bytes", original)
    res = _table(surface, out)
    assert res.skipped == 1 and res.computed == 1
    _same(_load(out).brdf.values, reference.brdf.values)


def test_interrupted_assembly_leaves_no_table_and_the_rerun_reuses_every_chunk(
        surface, tmp_path, monkeypatch):
    import xarray as xr

    out = tmp_path / "i.nc"

    def interrupted(self, path, **kw):
        with open(path, "wb") as fh:
            fh.write(b"half a file")
        raise KeyboardInterrupt

    monkeypatch.setattr(xr.Dataset, "to_netcdf", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _table(surface, out)
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))
    monkeypatch.undo()
    res = _table(surface, out)
    assert (res.computed, res.skipped) == (0, 2)


def test_parts_of_another_sweep_are_refused(surface, tmp_path):
    out = tmp_path / "o.nc"
    with pytest.raises(tables.SweepError):
        _table(surface, out, _task=_failing_at(1))
    with pytest.raises(ScatterkitValueError, match="different sweep"):
        _table(surface, out, resolution=RES * 2)


def test_grid_the_surface_cannot_resolve_is_refused_before_any_work(tmp_path):
    coarse = HeightMap(np.random.default_rng(0).normal(0, 1e-9, (16, 16)), 20e-6, 20e-6)
    with pytest.raises(ScatterkitValueError, match="cannot resolve this grid"):
        _table(coarse, tmp_path / "c.nc")
    assert not (tmp_path / "c.nc.parts").exists()
    fine = synth.gaussian_random_surface(16, 0.2e-6, 5e-9, 1e-6, seed=1)
    with pytest.raises(ScatterkitValueError, match=r"\[0, 90\)"):
        _table(fine, tmp_path / "c.nc", theta_i_rad=[0.0, math.radians(90)])
    with pytest.raises(ScatterkitValueError, match="enclose"):
        _table(fine, tmp_path / "c.nc", source_ratio=None, source_radius_m=1e-2,
               source_distance_m=[5e-3, 1.0])
    steep = HeightMap(np.tile([0.0, 50e-6], (16, 8)), 0.2e-6, 0.2e-6)
    with pytest.raises(ScatterkitValueError, match="too steep"):
        _table(steep, tmp_path / "c.nc")


def test_speckle_sources_are_reported(surface, tmp_path):
    with pytest.warns(SamplingWarning, match="coherence radius"):
        tables.brdf_table(surface, tmp_path / "w.nc", theta_i_rad=[0.0], source_ratio=[1e-3],
                          wavelengths=WL, resolution=RES, workers=0)


# -- packaging and command line ----------------------------------------------------------------
def test_importing_scatterkit_and_tables_does_not_import_dask():
    code = ("import sys, scatterkit, scatterkit.tables, scatterkit.exchange; "
            "print('dask' in sys.modules or 'distributed' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_cli_table_then_export(surface, tmp_path, capsys):
    from scatterkit.cli.main import main
    from scatterkit.data_formats import write

    src = tmp_path / "s.npz"
    write(surface, src)
    out = tmp_path / "t.nc"
    argv = ["table", str(src), "--theta-i", "0:30:2", "--phi-i", "0", "--source-radius", "1mm",
            "--source-distance", "1cm:10cm:2:log", "--wavelengths", WL, "--resolution",
            str(RES), "--workers", "0", "-o", str(out), "--json"]
    assert main(argv) == 0
    assert '"computed": 2' in capsys.readouterr().out
    ds = _load(out)
    assert ds.brdf.shape == (2, 2, 2, RES, RES)
    assert main(["export", str(out), "--format", "zemax", "--source-index", "1",
                 "-o", str(tmp_path / "t.bsdf"), "-q"]) == 0
    assert main(["export", str(out), "--format", "csv", "-o", str(tmp_path / "t.csv"),
                 "-q"]) == 0
    bad = [*argv[:3], "0:95:2", *argv[4:]]
    with pytest.raises(SystemExit) as exc:  # a usage error, in degrees
        main(bad)
    assert exc.value.code == 2
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    pytest.importorskip("distributed")
    assert main([*argv[:-3], "-o", str(tmp_path / "u.nc"),
                 "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "1"]) == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err


def test_errors_are_scatterkit_errors():
    assert issubclass(tables.SweepError, ScatterkitError)
    assert issubclass(tables.ExecutorError, ScatterkitError)


def test_a_failed_first_chunk_still_saves_the_others(surface, tmp_path):
    # all futures of the in-process executor finish at once: whatever order the set of done
    # futures has, the successful chunk is saved before the failure is reported
    out = tmp_path / "first.nc"
    with pytest.raises(tables.SweepError, match="1 of 2 chunks are saved"):
        _table(surface, out, _task=_failing_at(0))
    assert len(list((tmp_path / "first.nc.parts").glob("chunk_*.npz"))) == 1
