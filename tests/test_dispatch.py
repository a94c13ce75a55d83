"""Tests of format detection and the read/write dispatcher."""

import numpy as np
import pytest

from scatterkit.data_formats import (
    FORMATS,
    CorruptFileError,
    FormatError,
    UnknownFormatError,
    detect_format,
    read,
    write,
)
from scatterkit.heightmap import HeightMap


def test_detection_uses_magic_bytes_over_a_wrong_suffix(tmp_path):
    hm = HeightMap(np.zeros((3, 3)), 1e-6, 1e-6)
    path = write(hm, tmp_path / "a.tif")
    renamed = tmp_path / "a.dat"
    renamed.write_bytes(path.read_bytes())
    assert detect_format(renamed) == "tiff"


def test_a_suffix_whose_signature_is_absent_is_not_guessed(tmp_path):
    path = tmp_path / "fake.sur"
    path.write_bytes(b"not a digital surf file at all")
    with pytest.raises(UnknownFormatError, match="signature"):
        detect_format(path)


def test_unknown_format_names_the_supported_suffixes(tmp_path):
    path = tmp_path / "x.weird"
    path.write_bytes(b"\x01\x02\x03")
    with pytest.raises(UnknownFormatError, match=r"\.x3p"):
        read(path)


def test_missing_empty_and_directory_paths_are_format_errors(tmp_path):
    with pytest.raises(FormatError, match="no such file"):
        read(tmp_path / "nope.x3p")
    (tmp_path / "e.x3p").write_bytes(b"")
    with pytest.raises(CorruptFileError, match="empty"):
        read(tmp_path / "e.x3p")
    with pytest.raises(FormatError, match="directory"):
        read(tmp_path)


def test_every_registered_writer_round_trips(tmp_path):
    rng = np.random.default_rng(5)
    h = rng.normal(size=(6, 11)) * 1e-8
    h[1, 4] = np.nan
    hm = HeightMap(h, 0.3e-6, 0.7e-6)
    for info in FORMATS.values():
        if not info.writable:
            continue
        path = write(hm, tmp_path / f"rt{info.suffixes[0]}")
        back = read(path)
        assert back.shape == hm.shape, info.name
        assert back.pitch_m == pytest.approx(hm.pitch_m, rel=1e-9), info.name
        assert np.array_equal(np.isnan(back.heights_m), np.isnan(h)), info.name
        ok = np.isfinite(h)
        assert np.allclose(back.heights_m[ok], h[ok], rtol=1e-6, atol=0), info.name


def test_write_refuses_unknown_suffix(tmp_path):
    with pytest.raises(UnknownFormatError, match="writable"):
        write(HeightMap(np.zeros((2, 2)), 1e-6, 1e-6), tmp_path / "a.png")


def test_bad_option_values_become_format_errors(tmp_path):
    hm = HeightMap(np.zeros((2, 2)), 1e-6, 1e-6)
    path = write(hm, tmp_path / "a.npz")
    with pytest.raises(FormatError, match="unit"):
        read(path, z_unit="parsec")


def test_writing_to_a_missing_folder_is_a_format_error_not_a_traceback(tmp_path):
    hm = HeightMap(np.zeros((4, 4)), 1e-6, 1e-6)
    for suffix in (".x3p", ".sdf", ".tif", ".npz"):
        with pytest.raises(FormatError, match="cannot write"):
            write(hm, tmp_path / "no" / "such" / f"folder{suffix}")


@pytest.mark.parametrize("factor", [0, -1e-9, float("nan"), float("inf")])
def test_a_numeric_z_unit_must_be_positive_and_finite(tmp_path, factor):
    path = tmp_path / "a.npy"
    np.save(path, np.ones((4, 4)))
    with pytest.raises(FormatError, match="positive and finite"):
        read(path, z_unit=factor, pitch=1e-6)
    assert read(path, z_unit=1e-9, pitch=1e-6).heights_m[0, 0] == pytest.approx(1e-9)
