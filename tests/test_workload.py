"""Tests of scatterkit.workload: estimates against the engine's own allocations and plan."""

from __future__ import annotations

import math
import tracemalloc
import warnings

import numpy as np
import pytest

import scatterkit
from scatterkit.heightmap import HeightMap
from scatterkit.response import FrequencyResponse
from scatterkit.source import NaturalSource
from scatterkit.workload import (
    Estimate,
    WorkTooLarge,
    available_memory_bytes,
    brdf_estimate,
    check_memory,
    export_estimate,
    fft_plan,
)


def _meminfo_available() -> float:
    with open("/proc/meminfo") as fh:
        for line in fh:
            if line.startswith("MemAvailable:"):
                return float(line.split()[1]) * 1024
    raise AssertionError("no MemAvailable")


@pytest.mark.skipif(not __import__("os").path.exists("/proc/meminfo"), reason="Linux only")
def test_available_memory_is_at_most_what_the_kernel_reports():
    assert 0 < available_memory_bytes() <= 1.05 * _meminfo_available()


@pytest.mark.parametrize(("text", "value"), [("8GiB", 8 * 2**30), ("500MB", 500 * 2**20),
                                             ("2e9", 2e9), ("64k", 65536.0)])
def test_the_memory_limit_can_be_set_for_this_process(monkeypatch, text, value):
    monkeypatch.setenv("SCATTERKIT_MEMORY_LIMIT", text)
    assert available_memory_bytes() == pytest.approx(min(value, available_memory_bytes()))
    assert available_memory_bytes() <= value


def test_a_bad_memory_limit_is_an_error(monkeypatch):
    monkeypatch.setenv("SCATTERKIT_MEMORY_LIMIT", "lots")
    with pytest.raises(scatterkit.ScatterkitValueError, match="SCATTERKIT_MEMORY_LIMIT"):
        available_memory_bytes()


def test_refusal_gives_the_figure_the_part_and_the_remedy():
    est = Estimate("BRDF", 80 * 2**30, parts={"the outgoing directions": 79 * 2**30})
    with pytest.raises(WorkTooLarge) as info:
        check_memory(est, remedy="lower --resolution", available=16 * 2**30)
    text = str(info.value)
    assert "80 GiB" in text and "16 GiB" in text and "outgoing directions" in text
    assert text.endswith("lower --resolution")
    check_memory(est, remedy="", available=16 * 2**30, force=True)  # --force


@pytest.mark.parametrize(("shape", "rms", "pitch"), [((64, 48), 5e-9, 0.25e-6),
                                                     ((40, 40), 80e-9, 1e-6),  # upsampled
                                                     ((96, 32), 1e-9, 0.1e-6)])
def test_fft_plan_matches_what_the_engine_allocates(shape, rms, pitch):
    rng = np.random.default_rng(1)
    hm = HeightMap(rng.normal(scale=rms, size=shape), pitch, pitch)
    kw = dict(theta_i_rad=0.4, wavelength_range_m=(400e-9, 700e-9))
    plan = fft_plan(hm, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        resp = FrequencyResponse.compute(hm, precompute=False, **kw)
    assert plan.fft_shape == resp.fft_shape
    assert plan.upsampling == resp.field.upsampling
    # levels: the plan uses the raw heights' fourth moment, the engine the levelled, windowed
    # one; they agree to a few levels
    assert abs(plan.n_levels - resp.n_levels) <= max(2, 0.2 * resp.n_levels)


@pytest.mark.slow  # over 4 CPU-s (fast tier: pytest -m "not slow")
@pytest.mark.parametrize(("n", "res", "wl", "pitch"), [(32, 320, "500nm:600nm:2", 0.25e-6),
                                                       (32, 160, "400nm:700nm:16", 0.25e-6),
                                                       (192, 40, "400nm:700nm:4", 0.25e-6),
                                                       (256, 40, "400nm:700nm:4", 0.1e-6)])
def test_brdf_memory_estimate_covers_the_measured_peak_within_a_factor_of_1_5(n, res, wl,
                                                                             pitch):
    rng = np.random.default_rng(0)
    hm = HeightMap(rng.normal(scale=5e-9, size=(n, n)), pitch, pitch)
    src = NaturalSource(8e-3, 0.3, theta_i_rad=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scatterkit.brdf(hm, src, wavelengths=wl, resolution=8)  # imports and kernels first
        tracemalloc.start()
        try:
            ds = scatterkit.brdf(hm, src, wavelengths=wl, resolution=res)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    est = brdf_estimate(hm, wavelengths_m=ds.wavelength.values, theta_i_rad=0.5,
                        n_directions=res**2, source_ratio=8e-3 / 0.3)
    from scatterkit.workload import _BASE_BYTES

    work = est.memory_bytes - _BASE_BYTES  # the imports are not in the traced peak
    assert peak <= work <= 1.5 * peak, (peak, work)
    assert est.disk_bytes == pytest.approx(8 * res**2 * ds.sizes["wavelength"] + 56 * res**2)


def test_csv_export_estimate_is_close_to_the_file_written(tmp_path):
    from scatterkit import exchange

    rng = np.random.default_rng(2)
    hm = HeightMap(rng.normal(scale=5e-9, size=(32, 32)), 0.25e-6, 0.25e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = scatterkit.brdf(hm, NaturalSource(1e-3, 0.3, theta_i_rad=0.3),
                             wavelengths="500nm:600nm:3", resolution=40)
    exchange.write_csv(ds, tmp_path / "l.csv")
    size = (tmp_path / "l.csv").stat().st_size
    est = export_estimate(ds, "lobe", "csv")
    assert 0.7 * size <= est.disk_bytes <= 1.5 * size
    assert math.isfinite(est.seconds)
