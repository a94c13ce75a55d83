"""Tests of the HeightMap object and its pre-processing functions."""

import numpy as np
import pytest

from scatterkit.errors import ScatterkitValueError
from scatterkit.heightmap import (
    HeightMap,
    crop,
    despike,
    fill_missing,
    level,
    resample,
    steep_steps,
    taper,
    window_2d,
)


def _plane(rows=40, cols=60, dx=1e-6, dy=2e-6, a=0.01, b=-0.02, c=3e-7):
    y, x = np.mgrid[0:rows, 0:cols]
    return HeightMap(c + a * x * dx + b * y * dy, dx, dy)


def test_heights_are_read_only_float64_and_inf_becomes_nan():
    h = np.array([[1.0, 2.0], [np.inf, 4.0]])
    hm = HeightMap(h, 1e-6, 1e-6)
    assert hm.heights_m.dtype == np.float64
    assert np.isnan(hm.heights_m[1, 0])
    assert hm.missing_points == 1
    with pytest.raises(ValueError):
        hm.heights_m[0, 0] = 5.0
    assert h[1, 0] == np.inf  # the caller's array is not modified


def test_geometry_follows_columns_x_rows_y():
    hm = HeightMap(np.zeros((3, 5)), 1e-6, 2e-6)
    assert hm.shape == (3, 5)
    assert hm.size_m == pytest.approx((5e-6, 6e-6))
    assert hm.x_m[-1] == pytest.approx(4e-6)
    assert hm.y_m[-1] == pytest.approx(4e-6)


def test_a_profile_is_a_one_row_map():
    hm = HeightMap(np.arange(10.0) * 1e-9, 1e-6, 1e-6)
    assert hm.shape == (1, 10) and hm.is_profile


@pytest.mark.parametrize(
    ("heights", "dx", "dy"),
    [
        (np.zeros((0, 3)), 1e-6, 1e-6),
        (np.zeros((2, 2, 2)), 1e-6, 1e-6),
        (np.zeros((2, 2)) + 1j, 1e-6, 1e-6),
        (np.zeros((2, 2)), 0.0, 1e-6),
        (np.zeros((2, 2)), 1e-6, -1.0),
        (np.zeros((2, 2)), np.nan, 1e-6),
    ],
)
def test_invalid_construction_raises_a_value_error(heights, dx, dy):
    with pytest.raises(ScatterkitValueError):
        HeightMap(heights, dx, dy)


def test_unknown_unit_source_is_refused():
    with pytest.raises(ScatterkitValueError):
        HeightMap(np.zeros((2, 2)), 1e-6, 1e-6, z_unit_source="guessed")


def test_level_removes_a_plane_exactly_with_anisotropic_pitch():
    hm = level(_plane())
    assert np.max(np.abs(hm.heights_m)) < 1e-18


def test_level_ignores_missing_points_and_keeps_them_missing():
    base = _plane()
    h = base.heights_m.copy()
    h[5:9, 10:20] = np.nan
    h[0, 0] = 1.0  # an outlier must not survive a weight of zero
    w = np.ones(h.shape)
    w[0, 0] = 0.0
    out = level(base.with_heights(h), weights=w)
    assert np.isnan(out.heights_m[5:9, 10:20]).all()
    rest = np.isfinite(out.heights_m)
    rest[0, 0] = False
    assert np.max(np.abs(out.heights_m[rest])) < 1e-15


def test_level_degree_two_removes_a_quadric_but_degree_one_does_not():
    y, x = np.mgrid[0:30, 0:30] * 1e-6
    hm = HeightMap(2e3 * (x - 1.5e-5) ** 2 + 1e3 * x * y, 1e-6, 1e-6)
    assert np.max(np.abs(level(hm, degree=2).heights_m)) < 1e-18
    assert np.max(np.abs(level(hm, degree=1).heights_m)) > 1e-8


def test_level_of_a_profile_removes_a_line():
    hm = HeightMap(np.linspace(0, 1e-6, 50) + 1e-7, 1e-6, 1e-6)
    assert np.max(np.abs(level(hm).heights_m)) < 1e-20


def test_level_refuses_bad_degree_and_all_nan():
    with pytest.raises(ScatterkitValueError):
        level(_plane(), degree=9)
    with pytest.raises(ScatterkitValueError, match="all NaN"):
        level(HeightMap(np.full((4, 4), np.nan), 1e-6, 1e-6))


def test_biharmonic_fill_reproduces_a_smooth_surface():
    y, x = np.mgrid[0:64, 0:64] * 1e-6
    truth = 1e-7 * np.sin(2 * np.pi * x / 40e-6) * np.cos(2 * np.pi * y / 50e-6)
    h = truth.copy()
    h[20:24, 30:35] = np.nan
    filled = fill_missing(HeightMap(h, 1e-6, 1e-6))
    assert filled.missing_points == 0
    assert filled.metadata["filled_points"] == 20
    err = np.max(np.abs(filled.heights_m - truth))
    # the biharmonic interpolant matches the surface to third order across the hole: the
    # remainder is about (k w)^4 / 4! of the amplitude for a hole of width w = 5 px and
    # k = 2 pi / 40 px, i.e. 1.6 %; a nearest-neighbour fill is first order, about k w / 2 = 40 %
    assert err < 0.016 * 1e-7
    nearest = fill_missing(HeightMap(h, 1e-6, 1e-6), method="nearest")
    assert np.max(np.abs(nearest.heights_m - truth)) > 10 * err


@pytest.mark.parametrize("method", ["nearest", "mean"])
def test_simple_fills_leave_no_nan(method):
    h = np.arange(25.0).reshape(5, 5) * 1e-9
    h[2, 2] = np.nan
    out = fill_missing(HeightMap(h, 1e-6, 1e-6), method=method)
    assert out.missing_points == 0
    assert np.array_equal(out.heights_m[np.isfinite(h)], h[np.isfinite(h)])


def test_crop_keeps_the_pixels_asked_for_and_refuses_empty_windows():
    hm = HeightMap(np.arange(50.0).reshape(5, 10), 1e-6, 1e-6)
    out = crop(hm, rows=(1, 3), cols=(2, 6))
    assert out.shape == (2, 4)
    assert out.heights_m[0, 0] == 12.0
    with pytest.raises(ScatterkitValueError):
        crop(hm, rows=(4, 4))


def test_crop_drops_missing_borders():
    h = np.full((6, 6), np.nan)
    h[2:4, 1:5] = 1.0
    out = crop(HeightMap(h, 1e-6, 1e-6), drop_missing_border=True)
    assert out.shape == (2, 4) and out.missing_points == 0


def test_resample_keeps_extent_and_a_well_sampled_sinusoid():
    x = np.arange(256) * 0.1e-6
    h = 1e-8 * np.sin(2 * np.pi * x / 5e-6)
    hm = HeightMap(np.tile(h, (8, 1)), 0.1e-6, 0.1e-6)
    out = resample(hm, pitch_x_m=0.2e-6, pitch_y_m=0.1e-6)
    assert out.shape == (8, 128)
    assert out.size_m == pytest.approx(hm.size_m)
    xs = (np.arange(128) + 0.5) * 0.2e-6 - 0.05e-6  # centres of the coarse pixels
    expect = 1e-8 * np.sin(2 * np.pi * xs / 5e-6)
    # the anti-alias filter attenuates a 5 um period by about 1 % at this factor
    assert np.max(np.abs(out.heights_m[4, 10:-10] - expect[10:-10])) < 0.03e-8


def test_resample_anti_aliases_detail_finer_than_the_new_nyquist():
    x = np.arange(512) * 0.1e-6
    h = 1e-8 * np.sin(2 * np.pi * x / 0.35e-6)  # beyond the Nyquist limit of 0.4 um pitch
    hm = HeightMap(np.tile(h, (4, 1)), 0.1e-6, 0.1e-6)
    out = resample(hm, pitch_x_m=0.4e-6)
    assert np.std(out.heights_m) < 0.1 * np.std(h)


def test_resample_refuses_missing_points():
    h = np.zeros((4, 4))
    h[1, 1] = np.nan
    with pytest.raises(ScatterkitValueError, match="fill"):
        resample(HeightMap(h, 1e-6, 1e-6), pitch_x_m=2e-6)


@pytest.mark.parametrize("kind", ["hann", "tukey", "blackman-harris", "rectangular"])
def test_windows_are_separable_and_bounded(kind):
    w = window_2d((16, 24), kind)
    assert w.shape == (16, 24)
    assert np.all((w >= 0) & (w <= 1 + 1e-12))
    _u, s, _vt = np.linalg.svd(w)
    assert s[1] < 1e-12 * s[0]  # rank one: an outer product


def test_tukey_alpha_limits_are_rectangular_and_hann():
    assert np.allclose(window_2d((8, 8), "tukey", alpha=0.0), 1.0)
    assert np.allclose(window_2d((8, 8), "tukey", alpha=1.0), window_2d((8, 8), "hann"))
    with pytest.raises(ScatterkitValueError):
        window_2d((8, 8), "kaiser")


def test_taper_keeps_missing_points():
    h = np.ones((8, 8))
    h[3, 3] = np.nan
    out = taper(HeightMap(h, 1e-6, 1e-6), "hann")
    assert np.isnan(out.heights_m[3, 3])
    assert out.heights_m[0, 0] == 0.0


def test_height_maps_pickle_for_process_pools():
    import pickle

    h = np.arange(12.0).reshape(3, 4) * 1e-9
    h[1, 1] = np.nan
    hm = HeightMap(h, 1e-6, 2e-6, source="a.x3p", format="x3p", metadata={"k": 1})
    back = pickle.loads(pickle.dumps(hm))
    assert np.array_equal(back.heights_m, hm.heights_m, equal_nan=True)
    assert back.pitch_m == hm.pitch_m and back.metadata["k"] == 1 and back.format == "x3p"
    assert not back.heights_m.flags.writeable


# -- despike ------------------------------------------------------------------------------------
def _rough(rows=96, cols=128, sigma=2e-9, seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((rows, cols)) * sigma


def test_despike_removes_spikes_pairs_and_small_blobs_at_their_positions():
    h = _rough()
    spikes = [(10, 20), (50, 90), (80, 5)]
    for i, j in spikes:
        h[i, j] += 3e-7
    h[30, 40] -= 4e-7  # a pair of dropouts
    h[30, 41] -= 4e-7
    h[60:63, 100:103] -= 5e-7  # a 3 x 3 pit
    out = despike(HeightMap(h, 1e-6, 1e-6))
    gone = np.argwhere(np.isnan(out.heights_m))
    expected = {*spikes, (30, 40), (30, 41), *((i, j) for i in range(60, 63)
                                               for j in range(100, 103))}
    assert {tuple(x) for x in gone} == expected
    assert out.metadata["despiked_points"] == len(expected)
    assert out.metadata["despike_threshold_m"] == pytest.approx(6 * 2e-9 * 1.3, rel=0.3)


def test_despike_keeps_lines_terraces_slopes_and_larger_pits():
    x = np.mgrid[0:96, 0:128][1]
    h = _rough() + 0.3 * x * 1e-6  # a steep smooth slope (0.3)
    h[:, 64:] += 2e-6  # a terrace (a sharp step)
    h[40, :] -= 3e-7  # a scratch one pixel wide along x
    h[np.arange(10, 90), np.arange(10, 90)] += 3e-7  # a diagonal ridge one pixel wide
    h[70:75, 20:25] -= 5e-7  # a 5 x 5 pit (larger than max_blob)
    out = despike(HeightMap(h, 1e-6, 1e-6))
    assert out.metadata["despiked_points"] == 0
    # max_blob=0 keeps even the 3 x 3 pit
    h2 = _rough()
    h2[60:63, 100:103] -= 5e-7
    assert despike(HeightMap(h2, 1e-6, 1e-6), max_blob=0).metadata["despiked_points"] == 0


def test_despike_has_no_false_alarms_on_gaussian_roughness():
    hm = HeightMap(_rough(256, 256, seed=4), 1e-7, 1e-7)
    assert despike(hm).metadata["despiked_points"] == 0
    # a lower threshold finds more, and a subset of it at a higher one
    low = despike(hm, threshold=3.0)
    high = despike(hm, threshold=4.0)
    assert low.metadata["despiked_points"] >= high.metadata["despiked_points"] > 0
    assert np.all(np.isnan(low.heights_m)[np.isnan(high.heights_m)])


def test_despike_keeps_missing_points_counts_and_refuses_bad_arguments():
    h = _rough()
    h[5:8, 5:8] = np.nan
    h[50, 50] = 1e-6
    hm = HeightMap(h, 1e-6, 1e-6, metadata={"despiked_points": 2})
    out = despike(hm)
    assert np.isnan(out.heights_m[5:8, 5:8]).all() and np.isnan(out.heights_m[50, 50])
    assert out.metadata["despiked_points"] == 3
    assert out.missing_points == 10
    assert despike(out).metadata["despiked_points"] == 3  # nothing more to find
    for bad in ({"threshold": 0}, {"threshold": float("nan")}, {"max_blob": 6}):
        with pytest.raises(ScatterkitValueError):
            despike(hm, **bad)


def test_steep_steps_locates_the_steps_above_a_limit():
    h = np.zeros((6, 7))
    h[2, 3] = 1.0
    h[4, 1] = np.nan
    found = steep_steps(h, 0.5)
    assert found.count == 4 and found.rows == (1, 2) and found.cols == (2, 3)
    assert {(i, j, a) for i, j, a, _ in found.worst} <= {(2, 2, "x"), (2, 3, "x"),
                                                        (1, 3, "y"), (2, 3, "y")}
    # steps to a missing point are not steps
    assert found.total == 6 * 6 + 5 * 7 - 4
    assert steep_steps(h, 2.0).count == 0


def test_source_sha256_is_the_digest_of_the_file_and_empty_without_one(tmp_path):
    import hashlib

    from scatterkit.heightmap import source_sha256

    path = tmp_path / "map.bin"
    path.write_bytes(bytes(range(256)) * 5000)  # spans more than one 1 MiB read
    hm = HeightMap(np.zeros((2, 2)), 1e-6, 1e-6, source=str(path))
    assert source_sha256(hm) == hashlib.sha256(path.read_bytes()).hexdigest()
    assert source_sha256(HeightMap(np.zeros((2, 2)), 1e-6, 1e-6)) == ""
    path.unlink()
    assert source_sha256(hm) == ""
