"""Tests of scatterkit.summary.describe, the schema of ``scatterkit info --json``."""

import numpy as np

from scatterkit.heightmap import HeightMap
from scatterkit.roughness import ISO25178_PARAMETERS
from scatterkit.summary import describe


def test_every_iso_key_is_present_even_when_the_map_is_too_small_for_sdq():
    hm = HeightMap(np.array([[1.0, 2.0], [3.0, 5.0]]) * 1e-9, 1e-6, 1e-6)
    report = describe(hm)
    assert tuple(report["iso25178"]) == ISO25178_PARAMETERS
    assert report["iso25178"]["Sdq"] is None  # central differences need 3 points per axis
    assert report["iso25178"]["Sq"] is not None and report["leveled"] is True


def test_an_all_missing_map_reports_none_for_every_parameter():
    hm = HeightMap(np.full((4, 4), np.nan), 1e-6, 1e-6)
    report = describe(hm)
    assert report["iso25178"] == dict.fromkeys(ISO25178_PARAMETERS)
    assert report["missing_points"] == 16 and report["leveled"] is False
    assert report["height_m"] == {"mean": None, "std": None, "min": None, "max": None}
