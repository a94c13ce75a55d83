"""Tests of scatterkit.units: lengths with units are parsed exactly, bare numbers refused."""

import math

import pytest

from scatterkit.errors import ScatterkitValueError
from scatterkit.units import length_unit_factor, parse_length, parse_length_pair


@pytest.mark.parametrize(
    ("text", "metres"),
    [
        ("0.25um", 0.25e-6),
        ("250nm", 250e-9),
        ("8mm", 8e-3),
        ("30cm", 0.3),
        ("1.5 µm", 1.5e-6),
        ("1.5μm", 1.5e-6),
        ("2e-3m", 2e-3),
        ("10A", 1e-9),
        ("1in", 0.0254),
        ("-3nm", -3e-9),
    ],
)
def test_parse_length_converts_to_metres(text, metres):
    assert math.isclose(parse_length(text), metres, rel_tol=1e-12)


@pytest.mark.parametrize("text", ["0.25", "1e3", "abc", "um", "1.2.3um", "5 furlongs", ""])
def test_parse_length_refuses_missing_or_unknown_units(text):
    with pytest.raises(ScatterkitValueError):
        parse_length(text)


def test_bare_number_needs_an_explicit_default_unit():
    with pytest.raises(ScatterkitValueError, match="no unit"):
        parse_length(0.25)
    assert parse_length(0.25, default_unit="um") == pytest.approx(0.25e-6)
    assert parse_length("3", default_unit="nm") == pytest.approx(3e-9)


def test_length_pair_accepts_one_or_two_values():
    assert parse_length_pair("0.25um") == pytest.approx((0.25e-6, 0.25e-6))
    assert parse_length_pair("0.25um,0.5um") == pytest.approx((0.25e-6, 0.5e-6))
    with pytest.raises(ScatterkitValueError):
        parse_length_pair("1um,2um,3um")


def test_unit_factor_is_case_insensitive_for_names():
    assert length_unit_factor("NM") == 1e-9
    assert length_unit_factor("Micrometre") == 1e-6
    with pytest.raises(ScatterkitValueError, match="unknown length unit"):
        length_unit_factor("parsec")
