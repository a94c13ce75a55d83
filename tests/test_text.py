"""Tests of the ASCII readers: XYZ point lists and height matrices."""

import numpy as np
import pytest

from scatterkit.data_formats import CorruptFileError, FormatError, MissingUnitError, read


def _xyz_lines(nx=5, ny=4, dx=0.5, dy=0.25, missing=()):
    rng = np.random.default_rng(3)
    z = rng.normal(size=(ny, nx))
    lines = []
    for i in range(ny):
        for j in range(nx):
            if (i, j) in missing:
                continue
            lines.append(f"{j * dx:.6f} {i * dy:.6f} {z[i, j]:.9f}")
    rng.shuffle(lines)
    return lines, z


def test_point_list_rebuilds_the_grid_with_pitch_range_over_n_minus_1(tmp_path):
    lines, z = _xyz_lines(missing={(1, 2)})
    path = tmp_path / "p.xyz"
    path.write_text("\n".join(lines))
    hm = read(path, xy_unit="um", z_unit="nm")
    assert hm.shape == (4, 5)
    assert hm.pitch_m == pytest.approx((0.5e-6, 0.25e-6))
    assert hm.missing_points == 1 and np.isnan(hm.heights_m[1, 2])
    ok = np.isfinite(hm.heights_m)
    assert np.allclose(hm.heights_m[ok], z[ok] * 1e-9, atol=1e-18)
    assert hm.pitch_source == "user" and hm.z_unit_source == "user"


def test_csv_header_with_units_states_them(tmp_path):
    lines, z = _xyz_lines()
    path = tmp_path / "p.csv"
    body = "\n".join(line.replace(" ", ",") for line in lines)
    path.write_text("x [mm],y [mm],z [um]\n" + body)
    hm = read(path)
    assert hm.pitch_m == pytest.approx((0.5e-3, 0.25e-3))
    assert hm.heights_m[0, 0] == pytest.approx(z[0, 0] * 1e-6)
    assert hm.z_unit_source == "file" and hm.pitch_source == "file"


def test_point_list_without_units_asks_for_them(tmp_path):
    lines, _ = _xyz_lines()
    path = tmp_path / "p.xyz"
    path.write_text("\n".join(lines))
    with pytest.raises(MissingUnitError, match="xy_unit"):
        read(path, z_unit="nm")
    with pytest.raises(MissingUnitError, match="z_unit"):
        read(path, xy_unit="um")


def test_matrix_needs_pitch_and_unit_and_marks_bad_values(tmp_path):
    path = tmp_path / "m.txt"
    path.write_text("# a comment\n1 2 3 4\n5 BAD 7 8\n9 10 nan 12\n")
    with pytest.raises(MissingUnitError):
        read(path, z_unit="nm")
    hm = read(path, z_unit="nm", pitch="1um,2um")
    assert hm.shape == (3, 4)
    assert hm.missing_points == 2
    assert hm.heights_m[2, 3] == pytest.approx(12e-9)
    assert hm.pitch_m == pytest.approx((1e-6, 2e-6))


def test_duplicate_grid_points_are_refused(tmp_path):
    path = tmp_path / "d.xyz"
    path.write_text("0 0 1\n1 0 2\n0 1 3\n1 1 4\n1 1 5\n")
    with pytest.raises(CorruptFileError, match="twice"):
        read(path, xy_unit="um", z_unit="nm")


@pytest.mark.parametrize("content", ["", "x y z\n", "1 2 3\n4 5\n", "\x00\x01\x02binary"])
def test_malformed_text_is_a_format_error(tmp_path, content):
    path = tmp_path / "bad.txt"
    path.write_bytes(content.encode())
    with pytest.raises(FormatError):
        read(path, z_unit="nm", pitch="1um")


def test_scattered_points_with_an_xy_unit_are_refused_not_read_as_a_matrix(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "s.txt"
    np.savetxt(path, rng.random((50, 3)))
    with pytest.raises(FormatError, match="regular grid"):
        read(path, xy_unit="um", z_unit="nm")
    hdr = tmp_path / "s.csv"
    hdr.write_text("x [um], y [um], z [um]\n" + "\n".join(
        ",".join(f"{v:.6f}" for v in row) for row in rng.random((50, 3))))
    with pytest.raises(FormatError, match="regular grid"):
        read(hdr, pitch=1e-6)  # was silently read as a 50 x 3 height matrix


def test_a_small_xyz_file_is_a_point_list_not_a_matrix(tmp_path):
    path = tmp_path / "p.xyz"
    path.write_text("0 0 1\n1 0 2\n0 1 3\n")  # 2 x 2 grid with one point missing
    hm = read(path, xy_unit="um", z_unit="nm")
    assert hm.format == "ascii-xyz" and hm.shape == (2, 2) and hm.missing_points == 1
    assert hm.pitch_m == pytest.approx((1e-6, 1e-6))
