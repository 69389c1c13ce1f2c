"""The planner's models read numbers as the vehicle and the battery do: a string or a boolean is
never a number (``true`` is not a 1 W charger), an integer is; and an edge's length is never
clearly shorter than the straight line between its positioned nodes."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from pydantic import ValidationError

import planner
from planner import NetworkFormatError, load_network
from planner.models import EDGE_LENGTH_ATOL_M, EDGE_LENGTH_RTOL, NetworkSpec, Query

from .reference import unit_vehicle

NET = {
    "nodes": [
        {"id": "a", "x_m": 0, "y_m": 0, "elevation_m": 0},
        {"id": "b", "x_m": 800, "y_m": 0, "elevation_m": 4},
    ],
    "edges": [
        {"source": "a", "target": "b", "length_m": 800, "terrain": "t", "speed_mps": 5},
        {"source": "b", "target": "a", "terrain": "t"},
    ],
    "chargers": [{"node": "a", "power_w": 22000, "curve": [[0, 22000], [1, 5000]]}],
}
VEHICLE = unit_vehicle(battery={"capacity_wh": 5000.0, "soc_initial": 0.8, "soc_min": 0.1})


def _set(path: tuple, value) -> dict:
    net = copy.deepcopy(NET)
    target = net
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return net


@pytest.mark.parametrize(
    "path",
    [
        ("chargers", 0, "power_w"),
        ("chargers", 0, "curve", 1, 1),
        ("edges", 0, "length_m"),
        ("edges", 0, "speed_mps"),
        ("nodes", 1, "x_m"),
        ("nodes", 1, "elevation_m"),
    ],
)
@pytest.mark.parametrize("value", [True, False, "5", "nan"])
def test_network_numbers_are_numbers(path, value):
    net = _set(path, value)
    if path[-2:] == (1, 1):  # a curve point is a pair
        net["chargers"][0]["curve"][1] = [1, value]
    with pytest.raises(ValidationError) as err:
        NetworkSpec.model_validate(net)
    e = err.value.errors()[0]
    assert e["msg"] == "Input should be a valid number"
    assert e["loc"][0] == path[0]
    with pytest.raises(NetworkFormatError, match="Input should be a valid number"):
        load_network(net)


def test_integers_and_numpy_floats_are_numbers():
    net = load_network(NET)
    assert net.length_m[0] == 800.0 and net.chargers["a"].power_w == 22000.0
    q = {"network": NET, "vehicle": VEHICLE, "origin": "a", "destination": "b"}
    ans = planner.plan({**q, "payload_kg": np.float64(100.0), "via": ["b"], "dwell_s": [60]})
    assert ans.feasible and ans.dwell_time_s == 60.0


@pytest.mark.parametrize(
    ("extra", "loc"),
    [
        ({"payload_kg": "500"}, ("payload_kg",)),
        ({"payload_kg": True}, ("payload_kg",)),
        ({"via": ["b"], "dwell_s": [True]}, ("dwell_s", 0)),
    ],
)
def test_query_numbers_are_numbers(extra, loc):
    q = {"network": NET, "vehicle": VEHICLE, "origin": "a", "destination": "b", **extra}
    with pytest.raises(ValidationError) as err:
        Query.model_validate(q)
    assert err.value.errors()[0]["loc"] == loc
    with pytest.raises(NetworkFormatError, match="valid number"):
        planner.plan(q)


# --------------------------------------------------------------------------------------------
# edge lengths
# --------------------------------------------------------------------------------------------
def _short(length) -> dict:
    return _set(("edges", 0, "length_m"), length)


@pytest.mark.parametrize("length", [1e-300, 1e-3, 4.0, 700.0, 719.4])
def test_an_edge_shorter_than_its_nodes_distance_is_refused(length):
    with pytest.raises(ValidationError) as err:
        NetworkSpec.model_validate(_short(length))
    (e,) = err.value.errors()
    assert e["loc"] == ("edges", 0, "length_m")
    assert "shorter than the horizontal distance 800.000 m" in e["msg"]
    assert "'a' and 'b'" in e["msg"]
    with pytest.raises(NetworkFormatError) as err:
        load_network(_short(length))
    assert err.value.field == "edges[0].length_m"


def test_the_tolerance_is_relative_plus_absolute():
    floor = 800.0 * (1 - EDGE_LENGTH_RTOL) - EDGE_LENGTH_ATOL_M
    assert load_network(_short(floor + 1e-9)).length_m[0] == pytest.approx(floor)
    with pytest.raises(NetworkFormatError):
        load_network(_short(floor - 1e-6))


def test_every_short_edge_is_named():
    net = copy.deepcopy(NET)
    net["edges"][1]["length_m"] = 10.0
    net["edges"][0]["length_m"] = 20.0
    with pytest.raises(ValidationError) as err:
        NetworkSpec.model_validate(net)
    assert [e["loc"] for e in err.value.errors()] == [
        ("edges", 0, "length_m"),
        ("edges", 1, "length_m"),
    ]


def test_coincident_nodes_take_any_length():
    net = _set(("nodes", 1, "x_m"), 0)  # b above a: only the elevation change bounds it
    net["edges"][0]["length_m"] = 4.0
    assert load_network(net).length_m[0] == 4.0


def test_geodetic_lengths_are_checked_against_the_geodesic():
    from pyproj import Geod

    nodes = [
        {"id": "a", "lat_deg": -31.645, "lon_deg": 117.221},
        {"id": "b", "lat_deg": -31.6, "lon_deg": 117.3},
    ]
    dist = Geod(ellps="WGS84").inv(117.221, -31.645, 117.3, -31.6)[2]
    edges = [{"source": "a", "target": "b", "terrain": "t", "length_m": dist}]
    assert math.isclose(load_network({"nodes": nodes, "edges": edges}).length_m[0], dist)
    edges[0]["length_m"] = 0.8 * dist
    with pytest.raises(NetworkFormatError, match="geodesic distance") as err:
        load_network({"nodes": nodes, "edges": edges})
    assert err.value.field == "edges[0].length_m"
