"""Tests of the Gwyddion .gwy reader (data_formats/gwy.py), on files written with gwyfile."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

gwyfile = pytest.importorskip("gwyfile")
from gwyfile.objects import GwyContainer, GwyDataField  # noqa: E402

from scatterkit.data_formats import (  # noqa: E402
    CorruptFileError,
    FormatError,
    MissingUnitError,
    read,
)


def write_gwy(path: Path, channels: list[dict]) -> Path:
    """Write a .gwy container; each channel: data (rows, cols), xreal, yreal, units, mask."""
    container = GwyContainer()
    for i, ch in enumerate(channels):
        container[f"/{i}/data"] = GwyDataField(
            np.ascontiguousarray(ch["data"], dtype=np.float64),
            xreal=ch.get("xreal", 1.0), yreal=ch.get("yreal", 1.0),
            si_unit_xy=ch.get("xy", "m"), si_unit_z=ch.get("z", "m"),
        )
        container[f"/{i}/data/title"] = ch.get("title", f"ch{i}")
        if "mask" in ch:
            container[f"/{i}/mask"] = GwyDataField(
                ch["mask"].astype(np.float64), xreal=ch.get("xreal", 1.0),
                yreal=ch.get("yreal", 1.0),
            )
    container.tofile(str(path))
    return path


@pytest.fixture
def heights() -> np.ndarray:
    return np.random.default_rng(1).normal(0, 1e-8, size=(4, 6))


def test_values_pitch_and_orientation_round_trip(tmp_path: Path, heights: np.ndarray) -> None:
    p = write_gwy(tmp_path / "a.gwy", [dict(data=heights, xreal=6e-6, yreal=2e-6,
                                            title="Topography")])
    hm = read(p)
    assert hm.shape == (4, 6)  # rows = yres, cols = xres
    np.testing.assert_array_equal(hm.heights_m, heights)
    assert hm.pitch_m == pytest.approx((1e-6, 0.5e-6))  # xreal / xres, yreal / yres
    assert (hm.channel, hm.format, hm.z_unit_source, hm.pitch_source) == (
        "Topography", "gwy", "file", "file")


def test_mask_becomes_nan(tmp_path: Path, heights: np.ndarray) -> None:
    mask = np.zeros(heights.shape)
    mask[1, 2] = mask[3, 0] = 1.0
    hm = read(write_gwy(tmp_path / "m.gwy", [dict(data=heights, mask=mask)]))
    assert hm.missing_points == 2 and np.isnan(hm.heights_m[1, 2])
    assert hm.metadata["masked_points"] == 2


def test_default_is_first_length_channel(tmp_path: Path, heights: np.ndarray) -> None:
    p = write_gwy(tmp_path / "c.gwy", [
        dict(data=heights * 1e8, z="V", title="Amplitude"),
        dict(data=heights, z="m", title="Height"),
        dict(data=heights * 2, z="m", title="Height retrace"),
    ])
    assert read(p).channel == "Height"
    assert read(p, channel=2).channel == "Height retrace"
    assert read(p, channel="height retrace").channel == "Height retrace"
    with pytest.raises(FormatError, match=r"'Amplitude'.*'Height'.*'Height retrace'"):
        read(p, channel="Phase")
    with pytest.raises(MissingUnitError):  # a non-length channel needs z_unit
        read(p, channel="Amplitude")
    assert read(p, channel="Amplitude", z_unit="nm").z_unit_source == "user"


def test_prefixed_units_are_converted(tmp_path: Path, heights: np.ndarray) -> None:
    p = write_gwy(tmp_path / "u.gwy", [dict(data=heights, xreal=6.0, yreal=4.0, xy="um",
                                            z="nm")])
    hm = read(p)
    np.testing.assert_allclose(hm.heights_m, heights * 1e-9)
    assert hm.pitch_m == pytest.approx((1e-6, 1e-6))


def test_absent_z_unit_requires_z_unit(tmp_path: Path, heights: np.ndarray) -> None:
    p = write_gwy(tmp_path / "n.gwy", [dict(data=heights, z="")])
    with pytest.raises(MissingUnitError, match="z_unit"):
        read(p)
    np.testing.assert_allclose(read(p, z_unit="um").heights_m, heights * 1e-6)


def test_corrupt_files_are_refused(tmp_path: Path, heights: np.ndarray) -> None:
    good = write_gwy(tmp_path / "g.gwy", [dict(data=heights)]).read_bytes()
    for cut in (4, 20, len(good) // 2, len(good) - 5):
        p = tmp_path / "t.gwy"
        p.write_bytes(good[:cut])
        with pytest.raises(CorruptFileError):
            read(p)
    p = tmp_path / "x.gwy"
    p.write_bytes(b"GWYPnot a container at all")
    with pytest.raises(CorruptFileError):
        read(p)


def test_inconsistent_field_size_is_corrupt(tmp_path: Path, heights: np.ndarray) -> None:
    container = GwyContainer()
    field = GwyDataField(heights, xreal=1.0, yreal=1.0, si_unit_xy="m", si_unit_z="m")
    field["xres"] = 7  # claims more points than it holds
    container["/0/data"] = field
    container["/0/data/title"] = "bad"
    p = tmp_path / "b.gwy"
    container.tofile(str(p))
    with pytest.raises(CorruptFileError, match="holds 24"):
        read(p)
