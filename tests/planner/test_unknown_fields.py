"""Unknown keys of a network or a query are refused, naming them: a misspelt ``"charger"`` had
silently dropped a network's chargers. The documented optional keys (a network's ``name``,
the ``vehicle`` the benchmark grid carries) are kept."""

from __future__ import annotations

import copy
import json

import pytest

import planner
from planner import NetworkFormatError, load_network
from planner.grid import grid_network

from .test_strict_numbers import NET, VEHICLE


@pytest.mark.parametrize(
    ("where", "key", "field"),
    [
        ((), "charger", "charger"),
        ((), "edge", "edge"),
        (("nodes", 0), "elevation", "nodes[0].elevation"),
        (("edges", 1), "lenght_m", "edges[1].lenght_m"),
        (("chargers", 0), "power", "chargers[0].power"),
    ],
)
def test_unknown_network_keys_are_refused(tmp_path, where, key, field):
    net = copy.deepcopy(NET)
    target = net
    for part in where:
        target = target[part]
    target[key] = [] if not where else 1.0
    with pytest.raises(NetworkFormatError, match="Extra inputs are not permitted") as err:
        load_network(net)
    assert err.value.field == field
    path = tmp_path / "net.json"
    path.write_text(json.dumps(net))
    with pytest.raises(NetworkFormatError) as err:
        load_network(path)
    assert err.value.field == field


def test_unknown_query_keys_are_refused():
    q = {"network": NET, "vehicle": VEHICLE, "origin": "a", "destination": "b", "dwell": [1.0]}
    with pytest.raises(NetworkFormatError, match="Extra inputs") as err:
        planner.plan(q)
    assert err.value.field == "dwell"


def test_name_and_vehicle_are_known_network_keys():
    net = load_network({**NET, "name": "line", "vehicle": VEHICLE})
    assert net.n_edges == 2
    grid = grid_network(3)
    assert "vehicle" in grid and load_network(grid).n_nodes == 9
    with pytest.raises(NetworkFormatError) as err:
        load_network({**NET, "vehicle": {"Km": 0.0}})  # a carried vehicle is still checked
    assert err.value.field.startswith("vehicle.")
