"""Property-based fuzzing of the TIFF, NumPy and text readers with mutated files.

Whatever the bytes, :func:`scatterkit.data_formats.read` returns a HeightMap or raises a
FormatError: never another exception, never a hang.
"""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scatterkit.data_formats import FormatError, read, write
from scatterkit.heightmap import HeightMap

_SETTINGS = settings(max_examples=120, deadline=2000,
                     suppress_health_check=[HealthCheck.function_scoped_fixture])


@functools.lru_cache(maxsize=1)
def _seeds() -> dict[str, bytes]:
    """Valid files of each kind, written once (as bytes, so failures print compactly)."""
    d = Path(tempfile.mkdtemp(prefix="scatterkit-fuzz-"))
    h = np.random.default_rng(0).normal(size=(12, 17)) * 1e-8
    h[2, 3] = np.nan
    hm = HeightMap(h, 1e-6, 2e-6)
    files = {
        "tiff": write(hm, d / "a.tif").read_bytes(),
        "npz": write(hm, d / "a.npz").read_bytes(),
    }
    np.save(d / "a.npy", h)
    files["npy"] = (d / "a.npy").read_bytes()
    lines = "\n".join(f"{j} {i} {h[i, j]}" for i in range(12) for j in range(17))
    files["xyz"] = ("x [um] y [um] z [m]\n" + lines).encode()
    return files


_SUFFIX = {"tiff": ".tif", "npz": ".npz", "npy": ".npy", "xyz": ".xyz"}


def _check(tmp_path, kind, data):
    path = tmp_path / f"fuzz{_SUFFIX[kind]}"
    path.write_bytes(data)
    try:
        hm = read(path, z_unit="nm", pitch="1um") if kind == "npy" else read(path)
    except FormatError:
        return
    assert isinstance(hm, HeightMap)
    assert hm.heights_m.ndim == 2


@pytest.mark.parametrize("kind", sorted(_SUFFIX))
@_SETTINGS
@given(data=st.data())
def test_mutated_files_read_or_raise_format_error(tmp_path, kind, data):
    raw = bytearray(_seeds()[kind])
    n_flips = data.draw(st.integers(1, 8))
    for _ in range(n_flips):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    _check(tmp_path, kind, bytes(raw))


@pytest.mark.parametrize("kind", sorted(_SUFFIX))
@_SETTINGS
@given(fraction=st.floats(0.0, 0.999))
def test_truncated_files_read_or_raise_format_error(tmp_path, kind, fraction):
    raw = _seeds()[kind]
    _check(tmp_path, kind, raw[: max(1, int(len(raw) * fraction))])
