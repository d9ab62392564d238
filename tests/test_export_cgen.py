"""The C text helpers: identifier checks and literals that round-trip exactly."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import csched.export.cgen as cgen
from csched.errors import ConfigError
from csched.export.cgen import c_array, c_float, check_prefix


def test_doctests_pass():
    assert doctest.testmod(cgen).failed == 0


@pytest.mark.parametrize("name", ["csched_policy", "p", "_p", "ctrl2", "My_Policy_01"])
def test_valid_prefixes_accepted(name):
    assert check_prefix(name) == name


@pytest.mark.parametrize(
    ("name", "why"),
    [
        ("2fast", "not a C identifier"),
        ("my-policy", "not a C identifier"),
        ("", "not a C identifier"),
        ("pölicy", "not a C identifier"),
        ("int", "reserved word"),
        ("class", "reserved word"),
        ("static", "reserved word"),
        ("__x", "reserved for the implementation"),
        ("_Policy", "reserved for the implementation"),
        ("a" * 22, "too long"),
    ],
)
def test_bad_prefixes_rejected_with_reason(name, why):
    with pytest.raises(ConfigError, match=why):
        check_prefix(name)


def test_float_literals_round_trip_exactly():
    values = np.random.default_rng(0).standard_normal(2000).astype(np.float32) * 10.0 ** (
        np.random.default_rng(1).integers(-8, 4, 2000)
    ).astype(np.float32)
    for v in [*values, np.float32(0), np.float32(-0.0), np.float32(1e-40), np.float32(3e38)]:
        text = c_float(v)
        assert text.endswith("f") and ("." in text or "e" in text)
        assert np.float32(float(text[:-1])) == v


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_refused(bad):
    with pytest.raises(ConfigError, match="non-finite"):
        c_float(bad)


def test_array_shape_must_match():
    with pytest.raises(ConfigError, match="do not fill"):
        c_array("static const float", "w", [1.0, 2.0, 3.0], (2, 2))
    text = c_array("static const float", "w", np.arange(6.0), (2, 3))
    assert text.startswith("static const float w[2][3] = {") and text.count("{") == 3
