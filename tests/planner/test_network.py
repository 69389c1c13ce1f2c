"""Network loading: formats, projection, lengths from geometry, validation errors."""

from __future__ import annotations

import json
import math

import networkx as nx
import numpy as np
import pytest
from numpy.testing import assert_allclose

from planner import NetworkFormatError, UnknownNode, load_network
from planner.network import Network

LOCAL = {
    "nodes": [
        {"id": "a", "x_m": 0.0, "y_m": 0.0, "elevation_m": 0.0},
        {"id": "b", "x_m": 300.0, "y_m": 400.0, "elevation_m": 10.0},
        {"id": "c", "x_m": 300.0, "y_m": 0.0},
    ],
    "edges": [
        {"source": "a", "target": "b", "terrain": "road", "speed_mps": 10.0},
        {"source": "b", "target": "c", "length_m": 420.0, "terrain": "track"},
    ],
    "chargers": [{"node": "c", "power_w": 11000.0}],
}


def test_dict_loads_with_arrays_and_graph():
    net = load_network(LOCAL)
    assert isinstance(net, Network)
    assert net.node_ids == ["a", "b", "c"]
    assert net.edge_keys == [("a", "b"), ("b", "c")]
    # length from geometry: 3-D straight line, sqrt(500^2 + 10^2)
    assert_allclose(net.length_m, [math.hypot(500.0, 10.0), 420.0])
    assert_allclose(net.dz_m, [10.0, -10.0])
    assert net.graph.edges["a", "b"]["terrain"] == "road"
    assert net.graph.edges["b", "c"]["speed_mps"] is None
    assert net.graph.nodes["c"]["charger"].power_w == 11000.0
    assert net.graph.nodes["a"]["charger"] is None
    assert set(net.chargers) == {"c"}
    # CSR out-edges of b, in-edges of b
    b = net.node_index["b"]
    out = net.out_edges[net.out_indptr[b] : net.out_indptr[b + 1]]
    assert [net.edge_keys[k] for k in out] == [("b", "c")]
    inn = net.in_edges[net.in_indptr[b] : net.in_indptr[b + 1]]
    assert [net.edge_keys[k] for k in inn] == [("a", "b")]


def test_json_file_spec_and_digraph_agree(tmp_path):
    path = tmp_path / "net.json"
    path.write_text(json.dumps(LOCAL))
    a = load_network(path)
    b = load_network(str(path))
    g = nx.DiGraph()
    for n in LOCAL["nodes"]:
        g.add_node(n["id"], **{k: v for k, v in n.items() if k != "id"})
    for e in LOCAL["edges"]:
        g.add_edge(
            e["source"],
            e["target"],
            **{k: v for k, v in e.items() if k not in ("source", "target")},
        )
    g.nodes["c"]["charger_power_w"] = 11000.0
    c = load_network(g)
    for other in (b, c):
        assert other.edge_keys == a.edge_keys
        assert_allclose(other.length_m, a.length_m)
        assert set(other.chargers) == {"c"}


def test_graphml_roundtrip(tmp_path):
    g = nx.DiGraph()
    g.add_node(
        "p",
        x_m=0.0,
        y_m=0.0,
        elevation_m=5.0,
        charger_power_w=7200.0,
        charger_curve=json.dumps([[0.0, 7200.0], [0.8, 7200.0], [1.0, 2000.0]]),
    )
    g.add_node("q", x_m=1000.0, y_m=0.0, elevation_m=0.0)
    g.add_edge("p", "q", terrain="road", speed_mps=12.0)
    g.add_edge("q", "p", terrain="road", speed_mps=12.0, length_m=1100.0)
    path = tmp_path / "net.graphml"
    nx.write_graphml(g, path)
    net = load_network(path)
    assert_allclose(net.length_m, [math.hypot(1000.0, 5.0), 1100.0])
    assert net.chargers["p"].curve == ((0.0, 7200.0), (0.8, 7200.0), (1.0, 2000.0))


def _geodesic_m(lat1, lon1, lat2, lon2):
    from pyproj import Geod

    return Geod(ellps="WGS84").inv(lon1, lat1, lon2, lat2)[2]


def test_latlon_projected_to_local_metres():
    nodes = [
        {"id": "0", "lat_deg": -23.0, "lon_deg": 120.0},
        {"id": "1", "lat_deg": -23.0 + 0.01, "lon_deg": 120.0 + 0.02, "elevation_m": 30.0},
    ]
    net = load_network({"nodes": nodes, "edges": [{"source": "0", "target": "1", "terrain": "t"}]})
    horiz = _geodesic_m(-23.0, 120.0, -22.99, 120.02)
    # local azimuthal equidistant centred on the network: horizontal distance to a few mm/km
    d = math.hypot(net.x_m[1] - net.x_m[0], net.y_m[1] - net.y_m[0])
    assert_allclose(d, horiz, rtol=2e-6)
    assert_allclose(net.length_m[0], math.hypot(horiz, 30.0), rtol=2e-6)
    assert net.y_m[1] > net.y_m[0] and net.x_m[1] > net.x_m[0]


def test_geojson_linestrings_with_geometry_lengths():
    line = [[120.0, -23.0], [120.003, -23.0], [120.003, -22.997]]
    fc = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": line},
                "properties": {"source": "A", "target": "B", "terrain": "haul_road"},
            },
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": line[::-1]},
                "properties": {"terrain": "haul_road", "speed_mps": 8.0, "length_m": 700.0},
            },
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [120.003, -22.997, 12.0]},
                "properties": {"id": "B", "charger_power_w": 50000.0},
            },
        ],
    }
    net = load_network(fc)
    assert set(net.node_ids) == {"A", "B"}
    k = net.edge_index[("A", "B")]
    horiz = _geodesic_m(-23.0, 120.0, -23.0, 120.003) + _geodesic_m(
        -23.0, 120.003, -22.997, 120.003
    )
    assert_allclose(net.length_m[k], math.hypot(horiz, 12.0), rtol=1e-5)
    assert_allclose(net.length_m[net.edge_index[("B", "A")]], 700.0)
    assert "B" in net.chargers


@pytest.mark.parametrize(
    "mutate, field, exc",
    [
        (
            lambda d: d["edges"].append({"source": "a", "target": "zz", "terrain": "t"}),
            "edges[2].target",
            UnknownNode,
        ),
        (
            lambda d: d["edges"].append({"source": "q", "target": "a", "terrain": "t"}),
            "edges[2].source",
            UnknownNode,
        ),
        (
            lambda d: d["nodes"].append({"id": "a", "x_m": 1.0, "y_m": 1.0}),
            "nodes[3].id",
            NetworkFormatError,
        ),
        (
            lambda d: d["edges"].append({"source": "a", "target": "a", "terrain": "t"}),
            "edges[2]",
            NetworkFormatError,
        ),
        (
            lambda d: d["edges"].append({"source": "a", "target": "b", "terrain": "t"}),
            "edges[2]",
            NetworkFormatError,
        ),
        (lambda d: d["edges"][0].update(length_m=-5.0), "edges[0].length_m", NetworkFormatError),
        (lambda d: d["edges"][0].update(length_m=5.0), "edges[0].length_m", NetworkFormatError),
        (lambda d: d["edges"][0].pop("terrain"), "edges[0].terrain", NetworkFormatError),
        (
            lambda d: d["chargers"].append({"node": "nowhere", "power_w": 1.0}),
            "chargers[1].node",
            UnknownNode,
        ),
        (lambda d: d["chargers"][0].update(power_w=0.0), "chargers[0].power_w", NetworkFormatError),
        (
            lambda d: d["chargers"][0].update(curve=[[0.0, 1000.0], [0.5, 2000.0]]),
            "chargers[0]",
            NetworkFormatError,
        ),
        (lambda d: d["nodes"][0].update(lat_deg=10.0), "nodes[0]", NetworkFormatError),
        (lambda d: d.update(nodes=[]), "nodes", NetworkFormatError),
    ],
)
def test_validation_errors_name_the_field(mutate, field, exc):
    data = json.loads(json.dumps(LOCAL))
    mutate(data)
    with pytest.raises(exc) as info:
        load_network(data)
    assert info.value.field == field, str(info.value)
    assert field.split("[")[0] in str(info.value)


def test_unknown_edge_node_is_both_value_and_key_error():
    data = json.loads(json.dumps(LOCAL))
    data["edges"][1]["target"] = "17"
    with pytest.raises(ValueError) as info:
        load_network(data)
    assert isinstance(info.value, KeyError)
    assert str(info.value) == "edges[1].target: unknown node '17'"


def test_bad_files(tmp_path):
    with pytest.raises(NetworkFormatError, match="not found"):
        load_network(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    with pytest.raises(NetworkFormatError, match="not valid JSON"):
        load_network(bad)
    with pytest.raises(NetworkFormatError, match="unsupported type"):
        load_network(42)


def test_shared_grid_loads(grid_script, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "g.json"
    subprocess.run(
        [sys.executable, str(grid_script), "6", str(out)], check=True, capture_output=True
    )
    net = load_network(out)
    assert net.n_nodes == 36 and net.n_edges == 2 * 2 * 6 * 5
    # spacing 500 m on the generator's sphere (R = 6371 km); on the WGS84 ellipsoid at 23 deg S
    # the same degrees are 0.2 % longer, checked against an independent geodesic
    a, b = net.node_index["0"], net.node_index["1"]
    na, nb = net.graph.nodes["0"], net.graph.nodes["1"]
    geod = _geodesic_m(na["lat_deg"], na["lon_deg"], nb["lat_deg"], nb["lon_deg"])
    assert_allclose(math.hypot(net.x_m[b] - net.x_m[a], net.y_m[b] - net.y_m[a]), geod, rtol=1e-5)
    assert_allclose(geod, 500.0, rtol=3e-3)
    assert np.all(net.length_m == 500.0)


def _two_node_network():
    return {
        "nodes": [
            {"id": "a", "x_m": 0.0, "y_m": 0.0, "elevation_m": 10.0},
            {"id": "b", "x_m": 400.0, "y_m": 0.0, "elevation_m": 20.0},
        ],
        "edges": [
            {"source": "a", "target": "b", "terrain": "road", "length_m": 400.0, "speed_mps": 5.0}
        ],
        "chargers": [{"node": "a", "power_w": 50000.0, "curve": [[0.0, 5e4], [1.0, 1e4]]}],
    }


@pytest.mark.parametrize(
    "where, value, field",
    [
        (("nodes", 0, "x_m"), 1e308, "nodes[0].x_m"),
        (("nodes", 1, "y_m"), -1e308, "nodes[1].y_m"),
        (("nodes", 0, "elevation_m"), 1e308, "nodes[0].elevation_m"),
        (("nodes", 0, "elevation_m"), float("nan"), "nodes[0].elevation_m"),
        (("edges", 0, "length_m"), 1e308, "edges[0].length_m"),
        (("edges", 0, "speed_mps"), 1e308, "edges[0].speed_mps"),
        (("chargers", 0, "power_w"), 1e308, "chargers[0].power_w"),
        (("chargers", 0, "curve"), [[0.0, float("inf")], [1.0, 1e4]], "chargers[0].curve"),
        (("nodes", 0, "id"), "x" * 201, "nodes[0].id"),
        (("edges", 0, "terrain"), "t" * 101, "edges[0].terrain"),
    ],
)
def test_extreme_numbers_and_long_labels_are_refused_with_their_field(where, value, field):
    """No NaN, infinity, 1e308 or megabyte label gets into a network: the field is named."""
    data = _two_node_network()
    target = data
    for key in where[:-1]:
        target = target[key]
    target[where[-1]] = value
    with pytest.raises(NetworkFormatError) as info:
        load_network(data)
    assert str(info.value).startswith(field)
    assert info.value.field.startswith(field)


def test_the_unchanged_small_network_loads():
    net = load_network(_two_node_network())
    assert net.n_nodes == 2
