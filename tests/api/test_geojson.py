"""GeoJSON answers of route plans (:mod:`api.services.geojson`): the per-edge figures are
checked against an independent recomputation (battery power times edge time, the SoC chain
edge by edge) and add up to the planner's answer; over HTTP with ``Accept:
application/geo+json`` and ``?format=geojson``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

import planner
from api.services.geojson import feature_collection, wants_geojson
from energy_model.power import battery_power
from energy_model.vehicle import Battery, Vehicle
from planner.energy import edge_energy_wh, edge_time_s
from planner.network import load_network

ROOT = Path(__file__).resolve().parents[2]
FARM = ROOT / "scenarios" / "examples" / "farm_network.json"

TRACTOR = {
    "Km": 2.78e-5,
    "Kv": 1.946,
    "Kt": {"yard": 738.4, "farm_track": 1661.4, "paddock": 3322.8},
    "mass_kg": 3200.0,
    "drivetrain_efficiency": 0.85,
    "regen_efficiency": 0.5,
    "auxiliary_power_w": 800.0,
    "cruise_speed_mps": 5.0,
    "battery": {"capacity_wh": 22000, "soc_initial": 0.8, "soc_min": 0.1, "soc_max": 1.0},
}


def farm_network() -> dict:
    return json.loads(FARM.read_text())


def geodetic_network() -> dict:
    """Four nodes near (-23, 120) in WGS84, a charger at b; a -> d only through b or c."""
    nodes = [
        {"id": "a", "lat_deg": -23.0, "lon_deg": 120.0, "elevation_m": 400.0},
        {"id": "b", "lat_deg": -23.0, "lon_deg": 120.01, "elevation_m": 410.0},
        {"id": "c", "lat_deg": -23.01, "lon_deg": 120.0, "elevation_m": 395.0},
        {"id": "d", "lat_deg": -23.01, "lon_deg": 120.01, "elevation_m": 430.0},
    ]
    pairs = [("a", "b"), ("b", "d"), ("a", "c"), ("c", "d")]
    edges = []
    for s, t in pairs:
        edges += [
            {"source": s, "target": t, "terrain": "farm_track"},
            {"source": t, "target": s, "terrain": "farm_track"},
        ]
    return {"nodes": nodes, "edges": edges, "chargers": [{"node": "b", "power_w": 20000.0}]}


def _kinds(fc, kind):
    return [f for f in fc["features"] if f["properties"]["kind"] == kind]


def _plan(network, soc, payload=500.0, capacity=22000.0, destination="far_paddock", **extra):
    net = load_network(network)
    vehicle = Vehicle.model_validate(TRACTOR)
    battery = Battery(capacity_wh=capacity, soc_initial=soc, soc_min=0.1, soc_max=1.0)
    origin = extra.pop("origin", "home_paddock")
    query = {
        "vehicle": vehicle,
        "battery": battery,
        "origin": origin,
        "destination": destination,
        "payload_kg": payload,
        **extra,
    }
    answer = planner.plan(query, network=net)
    energy = edge_energy_wh(net, vehicle, payload)
    fc = feature_collection(
        net, energy, edge_time_s(net, vehicle), battery, answer, origin, destination
    )
    return net, vehicle, battery, answer, fc


def _independent_edge_energy_wh(net, vehicle, payload, source, target):
    """Battery power at cruise speed on the edge's grade, times the edge's time [Wh]."""
    g = net.graph
    a, b = g.nodes[source], g.nodes[target]
    edge = g.edges[source, target]
    length = edge["length_m"]
    v = edge["speed_mps"] or vehicle.cruise_speed_mps
    slope = math.asin((b["elevation_m"] - a["elevation_m"]) / length)
    p = battery_power(vehicle, v, 0.0, slope, payload, terrain=edge["terrain"])
    return float(p) * (length / v) / 3600.0


def _check_chain(net, vehicle, battery, answer, fc, payload):
    """Per-edge figures against an independent recomputation, and against the answer."""
    (route,) = _kinds(fc, "route")
    edges = sorted(_kinds(fc, "edge"), key=lambda f: f["properties"]["seq"])
    props = [f["properties"] for f in edges]
    C = battery.capacity_wh
    assert [p["source"] for p in props] + [props[-1]["target"]] == answer.path
    expected = [
        _independent_edge_energy_wh(net, vehicle, payload, p["source"], p["target"]) for p in props
    ]
    assert_allclose([p["energy_wh"] for p in props], expected, rtol=1e-9)
    assert_allclose(route["properties"]["edge_energy_wh"], expected, rtol=1e-9)
    assert_allclose(sum(p["time_s"] for p in props), answer.drive_time_s, rtol=1e-12)
    # the SoC chain, edge by edge: s' = min(s - e / C, soc_max), charging only at stops
    stops = {
        (s["properties"]["distance_m"], s["properties"]["node"])
        for s in _kinds(fc, "charging_stop")
    }
    soc = battery.soc_initial
    for p in props:
        if (p["distance_start_m"], p["source"]) in stops:
            assert p["soc_start"] > soc
        else:
            assert_allclose(p["soc_start"], soc, rtol=0, atol=1e-12)
        soc = min(p["soc_start"] - p["energy_wh"] / C, battery.soc_max)
        assert_allclose(p["soc_end"], soc, rtol=0, atol=1e-12)
    assert_allclose(soc, answer.soc_final, rtol=0, atol=1e-12)
    assert min(p["soc_end"] for p in props) >= battery.soc_min - 1e-9
    assert_allclose(route["properties"]["soc_lowest"], min(p["soc_end"] for p in props), atol=1e-12)
    # distances: consecutive, and the sum of the network's edge lengths
    assert_allclose(
        props[-1]["distance_end_m"],
        sum(net.length_m[net.edge_index[(p["source"], p["target"])]] for p in props),
    )
    for p, q in zip(props, props[1:], strict=False):
        assert p["distance_end_m"] == q["distance_start_m"]
    # stops: as the answer's, in order, their energy the SoC step
    got = [
        s["properties"]
        for s in sorted(_kinds(fc, "charging_stop"), key=lambda f: f["properties"]["seq"])
    ]
    assert [s["node"] for s in got] == [s.node for s in answer.charging_stops]
    for s, a in zip(got, answer.charging_stops, strict=True):
        assert_allclose(s["energy_wh"], (a.soc_departure - a.soc_arrival) * C, rtol=1e-9)
        assert_allclose(s["duration_min"], a.duration_s / 60.0)
        assert s["power_w"] == net.chargers[s["node"]].power_w
    return props


@pytest.mark.parametrize(
    ("soc", "payload", "stops"),
    [(0.8, 0.0, 0), (0.8, 500.0, 0), (0.15, 500.0, 1), (0.15, 2000.0, 1)],
)
def test_farm_route_per_edge_figures(soc, payload, stops):
    net, vehicle, battery, answer, fc = _plan(farm_network(), soc, payload)
    assert answer.feasible
    assert len(answer.charging_stops) == stops
    _check_chain(net, vehicle, battery, answer, fc, payload)
    assert fc["type"] == "FeatureCollection"
    assert fc["properties"]["coordinates"] == "local_m"
    assert fc["properties"]["answer"] == json.loads(answer.model_dump_json())
    (route,) = _kinds(fc, "route")
    coords = route["geometry"]["coordinates"]
    assert len(coords) == len(answer.path)
    for c, node in zip(coords, answer.path, strict=True):
        i = net.node_index[node]
        assert c == [net.x_m[i], net.y_m[i], net.elevation_m[i]]
    (o,), (d,) = _kinds(fc, "origin"), _kinds(fc, "destination")
    assert (o["properties"]["node"], d["properties"]["node"]) == ("home_paddock", "far_paddock")


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    soc=st.floats(0.1, 1.0),
    payload=st.floats(0.0, 3000.0),
    capacity=st.floats(3000.0, 30000.0),
)
def test_geojson_chain_invariants(soc, payload, capacity):
    """Any feasible answer: the chain recomputes, the SoC never crosses the reserve; any
    infeasible one: no route, the origin and destination marked, the reason kept."""
    net, vehicle, battery, answer, fc = _plan(farm_network(), soc, payload, capacity)
    if answer.feasible:
        _check_chain(net, vehicle, battery, answer, fc, payload)
    else:
        assert not _kinds(fc, "route") and not _kinds(fc, "edge")
        assert len(_kinds(fc, "origin")) == len(_kinds(fc, "destination")) == 1
        assert fc["properties"]["answer"]["reason"] == answer.reason
    text = json.dumps(fc, allow_nan=False)  # every number finite
    assert "NaN" not in text


def test_geodetic_network_is_lon_lat():
    spec = geodetic_network()
    net, vehicle, battery, answer, fc = _plan(spec, 0.9, 0.0, origin="a", destination="d")
    assert answer.feasible
    assert fc["properties"]["coordinates"] == "wgs84"
    by_id = {n["id"]: n for n in spec["nodes"]}
    (route,) = _kinds(fc, "route")
    for c, node in zip(route["geometry"]["coordinates"], answer.path, strict=True):
        n = by_id[node]
        assert c == [n["lon_deg"], n["lat_deg"], n["elevation_m"]]
    _check_chain(net, vehicle, battery, answer, fc, 0.0)


def test_infeasible_answer_keeps_reason_and_shortfall():
    net, vehicle, battery, answer, fc = _plan(farm_network(), 0.11, 500.0, capacity=5000.0)
    assert not answer.feasible
    a = fc["properties"]["answer"]
    assert a["feasible"] is False and a["extra_start_energy_wh"] > 0
    assert "not enough energy" in a["reason"]
    assert [f["properties"]["kind"] for f in fc["features"]] == ["origin", "destination"]
    # the shortfall is real: that much more at the start makes it feasible
    more = (battery.soc_initial * 5000.0 + a["extra_start_energy_wh"] * (1 + 1e-6)) / 5000.0
    assert _plan(farm_network(), more, 500.0, capacity=5000.0)[3].feasible
    assert not _plan(farm_network(), 0.11 + (more - 0.11) * 0.99, 500.0, capacity=5000.0)[
        3
    ].feasible


@pytest.mark.parametrize(
    ("accept", "format", "expected"),
    [
        (None, None, False),
        ("application/json", None, False),
        ("application/geo+json", None, True),
        ("application/json;q=0.5, application/geo+json", None, True),
        ("Application/Geo+JSON; charset=utf-8", None, True),
        ("application/geo+json", "json", False),
        (None, "geojson", True),
        ("*/*", None, False),
    ],
)
def test_wants_geojson(accept, format, expected):
    assert wants_geojson(accept, format) is expected


def test_stops_that_do_not_match_the_path_are_an_error():
    net, vehicle, battery, answer, fc = _plan(farm_network(), 0.15, 500.0)
    bad = answer.model_copy(deep=True)
    bad.charging_stops[0].soc_arrival += 0.01
    energy = edge_energy_wh(net, vehicle, 500.0)
    with pytest.raises(ValueError, match="charging_stops"):
        feature_collection(net, energy, edge_time_s(net, vehicle), battery, bad)
    wrong = answer.model_copy(update={"path": ["home_paddock", "far_paddock"]})
    with pytest.raises(ValueError, match="no edge"):
        feature_collection(net, energy, edge_time_s(net, vehicle), battery, wrong)
    assert np.isfinite(energy).all()


# --------------------------------------------------------------------------------------------
# over HTTP: POST /v1/routes with Accept: application/geo+json or ?format=geojson
# --------------------------------------------------------------------------------------------
@pytest.fixture
def client():
    from fastapi.testclient import TestClient

    from api.app import create_app

    with TestClient(create_app(None)) as c:
        assert c.put("/v1/networks/farm", json=farm_network()).status_code == 201
        assert c.put("/v1/vehicles/tractor", json=TRACTOR).status_code == 201
        yield c


def _route_query(**changes) -> dict:
    query = {
        "network_id": "farm",
        "vehicle_id": "tractor",
        "battery": {**TRACTOR["battery"], "soc_initial": 0.15},
        "origin": "home_paddock",
        "destination": "far_paddock",
        "payload_kg": 500.0,
    }
    query.update(changes)
    return query


def test_http_geojson_by_accept_and_by_format(client):
    query = _route_query()
    plain = client.post("/v1/routes", json=query)
    assert plain.headers["content-type"].startswith("application/json")
    answer = plain.json()
    by_accept = client.post("/v1/routes", json=query, headers={"Accept": "application/geo+json"})
    by_format = client.post("/v1/routes?format=geojson", json=query)
    for r in (by_accept, by_format):
        assert r.status_code == 200, r.text
        assert r.headers["content-type"].startswith("application/geo+json")
    fc = by_accept.json()
    assert by_format.json() == fc
    assert fc["type"] == "FeatureCollection" and fc["properties"]["answer"] == answer
    (route,) = _kinds(fc, "route")
    assert route["properties"]["path"] == answer["path"]
    assert_allclose(sum(route["properties"]["edge_energy_wh"]), answer["energy_wh"], rtol=1e-12)
    assert_allclose(route["properties"]["edge_soc_end"][-1], answer["soc_final"], atol=1e-12)
    stops = [f["properties"] for f in _kinds(fc, "charging_stop")]
    assert [s["node"] for s in stops] == [s["node"] for s in answer["charging_stops"]] == ["shed"]
    assert stops[0]["power_w"] == 22000.0
    # the same query inline gives the same collection
    inline = {k: v for k, v in query.items() if k not in ("network_id", "vehicle_id")}
    inline.update(network=farm_network(), vehicle=TRACTOR)
    assert client.post("/v1/routes?format=geojson", json=inline).json() == fc
    # ?format=json wins over the Accept header
    r = client.post(
        "/v1/routes?format=json", json=query, headers={"Accept": "application/geo+json"}
    )
    assert r.headers["content-type"].startswith("application/json") and r.json() == answer


def test_http_geojson_of_an_infeasible_job_and_errors(client):
    battery = {**TRACTOR["battery"], "soc_initial": 0.11, "capacity_wh": 5000.0}
    r = client.post("/v1/routes?format=geojson", json=_route_query(battery=battery))
    assert r.status_code == 200
    fc = r.json()
    assert fc["properties"]["answer"]["feasible"] is False
    assert fc["properties"]["answer"]["extra_start_energy_wh"] > 0
    assert [f["properties"]["node"] for f in fc["features"]] == ["home_paddock", "far_paddock"]
    # errors stay JSON errors naming the field
    r = client.post("/v1/routes?format=geojson", json=_route_query(origin="nowhere"))
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "origin"]
    r = client.post("/v1/routes?format=kml", json=_route_query())
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "format"]


def test_http_geojson_uses_the_recorded_observations(client):
    from tests.api.test_app import line_drive, line_network, one_terrain

    assert client.put("/v1/networks/line", json=line_network()).status_code == 201
    assert client.put("/v1/vehicles/ute", json=one_terrain()).status_code == 201
    query = {"network_id": "line", "vehicle_id": "ute", "origin": "A", "destination": "C"}
    before = client.post("/v1/routes?format=geojson", json=query).json()
    drives = [line_drive(seed) for seed in range(3)]
    r = client.post("/v1/networks/line/observations", json={"traces": drives, "vehicle_id": "ute"})
    assert r.status_code == 200, r.text
    after = client.post("/v1/routes?format=geojson", json=query).json()
    answer = after["properties"]["answer"]
    (route,) = _kinds(after, "route")
    (route_before,) = _kinds(before, "route")
    # the per-edge energies are the observed ones: they add up to the new answer's energy
    assert route["properties"]["edge_energy_wh"] != route_before["properties"]["edge_energy_wh"]
    assert_allclose(sum(route["properties"]["edge_energy_wh"]), answer["energy_wh"], rtol=1e-9)
    assert after["properties"]["coordinates"] == "wgs84"


@pytest.mark.parametrize("dwell_s", [0.0, 600.0, 1800.0])
def test_http_geojson_of_a_job_with_a_via_stop(client, dwell_s):
    """Via stops, where the service takes them: the standing time draws the auxiliary load
    (800 W x dwell), the SoC chain continues from what is left, the legs add up."""
    query = _route_query(via=["hill_paddock"], dwell_s=[dwell_s])
    r = client.post("/v1/routes?format=geojson", json=query)
    assert r.status_code == 200, r.text
    fc = r.json()
    answer = fc["properties"]["answer"]
    assert answer["feasible"] and "hill_paddock" in answer["path"]
    (via,) = [f["properties"] for f in _kinds(fc, "via")]
    assert via["node"] == "hill_paddock" and via["dwell_s"] == dwell_s
    C = TRACTOR["battery"]["capacity_wh"]
    aux_wh = TRACTOR["auxiliary_power_w"] * dwell_s / 3600.0
    assert_allclose(via["dwell_energy_wh"], aux_wh, rtol=1e-9, atol=1e-9)
    assert_allclose(via["soc_arrival"] - via["soc_departure"], aux_wh / C, atol=1e-12)
    assert_allclose(via["soc_arrival"], answer["legs"][0]["soc_arrival"], atol=1e-12)
    edges = sorted((f["properties"] for f in _kinds(fc, "edge")), key=lambda p: p["seq"])
    assert [p["source"] for p in edges] + [edges[-1]["target"]] == answer["path"]
    (after,) = [p for p in edges if p["distance_start_m"] == via["distance_m"]]
    assert after["leg"] == 1
    assert_allclose(after["soc_start"], via["soc_departure"], atol=1e-12)
    assert_allclose(edges[-1]["soc_end"], answer["soc_final"], atol=1e-12)
    # energy: the edges' plus the standing time's is the answer's (no charge limit reached)
    assert_allclose(
        sum(p["energy_wh"] for p in edges) + via["dwell_energy_wh"], answer["energy_wh"], rtol=1e-9
    )
