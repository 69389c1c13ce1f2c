"""energy_model.checks: one way to write an error's location, one way to check a number."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_array_equal
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from energy_model.checks import (
    finite_array,
    finite_number,
    first_error,
    format_location,
    parse_location,
)
from energy_model.vehicle import Battery, Vehicle

# A location part: a field name (no dot nor brackets, not empty) or a list index.
NAMES = st.text(
    alphabet=st.characters(blacklist_characters=".[]", blacklist_categories=("Cs",)),
    min_size=1,
    max_size=12,
)
PARTS = st.one_of(NAMES, st.integers(min_value=0, max_value=10**6))


@pytest.mark.parametrize(
    ("loc", "prefix", "text"),
    [
        (("edges", 3, "terrain"), "", "edges[3].terrain"),
        (("Kt", "farm_track"), "vehicle", "vehicle.Kt.farm_track"),
        ((), "vehicle", "vehicle"),
        ((), "", ""),
        ((0, "x_m"), "", "[0].x_m"),
        ((2,), "nodes", "nodes[2]"),
        (("curve", 1, 0), "chargers[4]", "chargers[4].curve[1][0]"),
    ],
)
def test_format_and_parse_location(loc, prefix, text):
    assert format_location(loc, prefix) == text
    assert parse_location(text) == parse_location(prefix) + list(loc)


def test_parse_location_of_nothing():
    assert parse_location("") == []
    assert parse_location(None) == []


@given(loc=st.lists(PARTS, max_size=8))
def test_location_round_trip(loc):
    text = format_location(loc)
    assert parse_location(text) == loc
    assert format_location(parse_location(text)) == text


@given(prefix=st.lists(NAMES, min_size=1, max_size=3), loc=st.lists(PARTS, max_size=6))
def test_location_round_trip_with_prefix(prefix, loc):
    head = format_location(prefix)
    assert parse_location(format_location(loc, head)) == prefix + loc


class _Edge(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    terrain: str = Field(min_length=1)
    length_m: float = Field(gt=0)


class _Network(BaseModel):
    edges: list[_Edge]


def _error(model, data) -> ValidationError:
    with pytest.raises(ValidationError) as info:
        model.model_validate(data)
    return info.value


def test_first_error_locates_the_field_in_its_document():
    good = {"terrain": "road", "length_m": 10.0}
    err = _error(_Network, {"edges": [good, good, good, {"terrain": "", "length_m": 5.0}]})
    location, message = first_error(err)
    assert location == "edges[3].terrain"
    assert "at least 1 character" in message and "more problem" not in message
    assert first_error(err, "network") == ("network.edges[3].terrain", message)
    assert parse_location(location) == list(err.errors()[0]["loc"])


def test_first_error_counts_the_others():
    err = _error(_Network, {"edges": [{"terrain": "", "length_m": -1.0, "colour": 1}]})
    location, message = first_error(err, "network")
    assert location == "network.edges[0].terrain"
    assert message.endswith(" (and 2 more problems)")
    err = _error(_Network, {"edges": [{"terrain": "", "length_m": -1.0}]})
    assert first_error(err)[1].endswith(" (and 1 more problem)")


def test_first_error_of_a_vehicle():
    bad = {"Km": 1e-4, "Kv": 0.4, "mass_kg": 100.0, "drivetrain_efficiency": 0.9}
    err = _error(Vehicle, {**bad, "Kt": {"yard": float("nan")}})
    location, message = first_error(err, "vehicle")
    assert location == "vehicle.Kt.yard" and "finite" in message
    err = _error(Vehicle, {**bad, "Kt": {"yard": -3.0}})
    assert first_error(err, "vehicle") == (
        "vehicle.Kt.yard",
        "Input should be greater than or equal to 0",
    )
    # A validator's message comes without pydantic's "Value error, " prefix.
    err = _error(Vehicle, {**bad, "Kt": {"": 3.0}})
    assert first_error(err, "vehicle") == (
        "vehicle.Kt",
        "terrain labels must have 1 to 100 characters, got ''",
    )
    err = _error(Battery, {"capacity_wh": 1000.0, "soc_initial": 0.5, "soc_min": 0.6,
                           "soc_max": 0.4})  # fmt: skip
    assert first_error(err, "battery") == (
        "battery",
        "soc_min must not exceed soc_max (0.6 > 0.4)",
    )


@pytest.mark.parametrize(
    ("value", "options", "problem"),
    [
        (True, {}, "must be a real number, got True"),
        ("fast", {}, "must be a real number, got 'fast'"),
        (None, {}, "must be a real number, got None"),
        ([1.0], {}, "must be a real number"),
        (float("nan"), {}, "must be finite, got nan"),
        (float("inf"), {}, "must be finite, got inf"),
        ("-inf", {}, "must be finite"),
        (0.0, {"positive": True}, "must be positive, got 0.0"),
        (-1e-300, {"nonnegative": True}, "must be non-negative"),
        (0.5, {"lower": 1.0}, "must be at least 1, got 0.5"),
        (1e308, {"upper": 1e7}, "must be at most 1e+07, got 1e+308"),
    ],
)
def test_finite_number_errors_name_the_field(value, options, problem):
    with pytest.raises(ValueError) as info:
        finite_number("payload_kg", value, **options)
    assert str(info.value).startswith("payload_kg ")
    assert problem in str(info.value)


def test_finite_number_accepts():
    assert finite_number("x", 3) == 3.0 and isinstance(finite_number("x", 3), float)
    assert finite_number("x", "2.5") == 2.5
    assert finite_number("x", np.float32(0.25)) == 0.25
    assert finite_number("x", 0.0, nonnegative=True, upper=0.0) == 0.0
    assert finite_number("x", 1.0, lower=1.0, upper=1.0, positive=True) == 1.0
    assert finite_number("x", -1e308) == -1e308


def test_finite_array():
    arr = finite_array("speed_mps", [1, 2.5, 3])
    assert arr.dtype == float
    assert_array_equal(arr, [1.0, 2.5, 3.0])
    assert finite_array("x", [[1.0, 2.0]], ndim=2, shape=(1, 2)).shape == (1, 2)
    with pytest.raises(ValueError, match=r"^speed_mps contains NaN or infinite values "
                                         r"\(first at index 2\)$"):  # fmt: skip
        finite_array("speed_mps", [0.0, 1.0, math.nan, math.inf])
    with pytest.raises(ValueError, match=r"first at index 3"):
        finite_array("z", [[0.0, 1.0], [2.0, -math.inf]])
    with pytest.raises(ValueError, match=r"^speed_mps must be 1-D, got shape \(2, 2\)$"):
        finite_array("speed_mps", [[1.0, 2.0], [3.0, 4.0]], ndim=1)
    with pytest.raises(ValueError, match=r"^t must have shape \(3,\), got \(2,\)$"):
        finite_array("t", [1.0, 2.0], shape=(3,))
    with pytest.raises(ValueError, match=r"^t must be an array of real numbers$"):
        finite_array("t", ["a", "b"])
