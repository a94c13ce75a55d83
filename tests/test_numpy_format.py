"""Tests of the .npy / .npz readers: no pickle, bounded headers, round trips."""

import io
import zipfile

import numpy as np
import pytest

from scatterkit.data_formats import (
    CorruptFileError,
    MissingUnitError,
    SizeLimitError,
    UnsupportedDataError,
    read,
    write,
)
from scatterkit.heightmap import HeightMap


def test_npz_round_trip_is_exact(tmp_path):
    h = np.random.default_rng(0).normal(size=(7, 9)) * 1e-8
    h[2, 2] = np.nan
    hm = HeightMap(h, 1e-7, 2e-7)
    back = read(write(hm, tmp_path / "a.npz"))
    assert np.array_equal(back.heights_m, hm.heights_m, equal_nan=True)
    assert back.pitch_m == hm.pitch_m
    assert back.z_unit_source == "file" and back.pitch_source == "file"


def test_npy_needs_units_and_reads_integers(tmp_path):
    path = tmp_path / "a.npy"
    np.save(path, np.arange(12, dtype=np.int32).reshape(3, 4))
    with pytest.raises(MissingUnitError):
        read(path)
    hm = read(path, z_unit="nm", pitch=1e-6)
    assert hm.heights_m[2, 3] == pytest.approx(11e-9)


def test_fortran_order_arrays_keep_their_layout(tmp_path):
    a = np.asfortranarray(np.arange(6.0).reshape(2, 3))
    np.save(tmp_path / "f.npy", a)
    hm = read(tmp_path / "f.npy", z_unit="m", pitch=1e-6)
    assert np.array_equal(hm.heights_m, a)


def test_object_arrays_are_refused_without_unpickling(tmp_path):
    path = tmp_path / "o.npy"
    np.save(path, np.array([[{"a": 1}]], dtype=object), allow_pickle=True)
    with pytest.raises(UnsupportedDataError, match="pickle"):
        read(path, z_unit="nm", pitch=1e-6)


def test_complex_and_3d_arrays_are_refused(tmp_path):
    np.save(tmp_path / "c.npy", np.zeros((2, 2), complex))
    np.save(tmp_path / "t.npy", np.zeros((2, 2, 2)))
    for name in ("c.npy", "t.npy"):
        with pytest.raises(UnsupportedDataError):
            read(tmp_path / name, z_unit="nm", pitch=1e-6)


def test_header_claiming_a_huge_array_is_refused_before_allocation(tmp_path):
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "<f8", "fortran_order": False, "shape": (10**6, 10**6)})
    path = tmp_path / "huge.npy"
    path.write_bytes(buf.getvalue() + b"\x00" * 64)
    with pytest.raises(SizeLimitError):
        read(path, z_unit="nm", pitch=1e-6)


def test_truncated_data_is_corrupt(tmp_path):
    path = tmp_path / "t.npy"
    np.save(path, np.zeros((100, 100)))
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(CorruptFileError, match="truncated"):
        read(path, z_unit="nm", pitch=1e-6)


def test_npz_with_unknown_members_is_refused(tmp_path):
    path = tmp_path / "m.npz"
    np.savez(path, a=np.zeros((2, 2)), b=np.ones((2, 2)))
    with pytest.raises(UnsupportedDataError, match="heights_m"):
        read(path, z_unit="nm", pitch=1e-6)
    with zipfile.ZipFile(path) as zf:
        assert len(zf.namelist()) == 2
