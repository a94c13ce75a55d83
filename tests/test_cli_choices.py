"""The command line's method choices are the library's registries, not retyped lists."""

from __future__ import annotations

import argparse

import pytest

from scatterkit import curvature, flatland, heightmap, lobe, source, synth, treatment
from scatterkit.cli.main import build_parser


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:  # argparse has no public walk of its sub-parsers
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise AssertionError("no sub-commands")


def _choices(command: str, option: str) -> list[str]:
    sub = _subparsers(build_parser())[command]
    for action in sub._actions:
        if option in action.option_strings or action.dest == option:
            return list(action.choices)
    raise AssertionError(f"{command} has no {option}")


@pytest.mark.parametrize(("command", "option", "names"), [
    ("brdf", "--window", list(heightmap.WINDOW_METHODS)),
    ("table", "--window", list(heightmap.WINDOW_METHODS)),
    ("flatland", "--window", list(heightmap.WINDOW_METHODS)),
    ("brdf", "--fill", list(heightmap.FILL_METHODS)),
    ("brdf", "--taper", [k for k in heightmap.WINDOW_METHODS if k != "rectangular"]),
    ("brdf", "--kernel", list(source.KERNELS)),
    ("table", "--kernel", list(source.KERNELS)),
    ("brdf", "--model", list(lobe.MODELS)),
    ("table", "--model", list(lobe.MODELS)),
    ("brdf", "--method", [*lobe.BRDF_METHODS, "geometric"]),
    ("brdf", "--curvature", list(curvature.CURVATURE_MODES)),
    ("brdf", "--polarization", list(treatment.TREATMENTS)),
    ("table", "--polarization", list(treatment.TREATMENTS)),
    ("synth", "kind", list(synth.SYNTH_METHODS)),
    ("flatland", "--source-mapping", list(flatland.SOURCE_MAPPINGS)),
])
def test_cli_choices_are_the_library_registry(command, option, names):
    assert _choices(command, option) == names


def test_a_fill_method_added_to_the_registry_is_accepted_by_the_command_line(monkeypatch):
    monkeypatch.setitem(heightmap.FILL_METHODS, "zero", lambda h, missing: h * 0)
    args = build_parser().parse_args(["brdf", "s.x3p", "--source-radius", "8mm",
                                      "--source-distance", "30cm", "-o", "l.nc",
                                      "--fill", "zero"])
    assert args.fill == "zero"


def test_fill_missing_dispatches_by_name_and_lists_the_names_when_unknown():
    import numpy as np

    h = np.arange(16.0).reshape(4, 4) * 1e-9
    h[1, 2] = np.nan
    hm = heightmap.HeightMap(h, 1e-6, 1e-6)
    mean = heightmap.fill_missing(hm, method="mean")
    assert mean.heights_m[1, 2] == pytest.approx(np.nanmean(h))
    nearest = heightmap.fill_missing(hm, method="nearest")
    assert nearest.heights_m[1, 2] in {h[0, 2], h[2, 2], h[1, 1], h[1, 3]}
    with pytest.raises(ValueError, match="biharmonic, nearest, mean"):
        heightmap.fill_missing(hm, method="spline")
