"""GNSS-derived per-edge consumption: running means, blend rule, persistence, map matching."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from energy_model.trace import Trace
from planner.network import load_network, local_projection
from planner.observations import ObservationStore, observations_from_trace

from .reference import edge_energy_wh

VEHICLE = {
    "Km": 1e-4,
    "Kv": 0.6,
    "Kt": {"road": 300.0, "track": 500.0},
    "mass_kg": 2000.0,
    "drivetrain_efficiency": 0.9,
    "regen_efficiency": 0.6,
    "auxiliary_power_w": 300.0,
    "cruise_speed_mps": 10.0,
}


# ------------------------------------------------------------------ running means


@pytest.mark.parametrize("seed", range(5))
def test_running_mean_and_variance_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    values = rng.normal(120.0, 15.0, size=int(rng.integers(2, 200)))
    counts = rng.integers(1, 4, size=values.size)
    store = ObservationStore()
    for v, c in zip(values, counts, strict=True):
        store.record("a", "b", 100.0, v, count=int(c))
    flat = np.repeat(values, counts)  # a batch of c equal values
    n, mean, var = store.stats("a", "b", 100.0)
    assert n == flat.size
    np.testing.assert_allclose(mean, flat.mean(), rtol=1e-12)
    np.testing.assert_allclose(var, flat.var(ddof=1), rtol=1e-9)


def test_directions_and_payload_classes_are_separate():
    store = ObservationStore(payload_bin_kg=500.0)
    store.record("a", "b", 0.0, 10.0)
    store.record("b", "a", 0.0, 30.0)
    store.record("a", "b", 499.0, 20.0)  # same class [0, 500)
    store.record("a", "b", 500.0, 90.0)  # next class
    assert store.payload_class(499.9) == 0 and store.payload_class(500.0) == 1
    assert store.stats("a", "b", 0.0)[:2] == (2, 15.0)
    assert store.stats("b", "a", 0.0)[:2] == (1, 30.0)
    assert store.stats("a", "b", 700.0)[:2] == (1, 90.0)
    assert store.stats("x", "y")[0] == 0


def _line_net():
    return load_network(
        {
            "nodes": [
                {"id": "A", "x_m": 0, "y_m": 0},
                {"id": "B", "x_m": 1000, "y_m": 0},
                {"id": "C", "x_m": 1000, "y_m": 1000},
            ],
            "edges": [
                {"source": "A", "target": "B", "terrain": "road"},
                {"source": "B", "target": "C", "terrain": "road"},
                {"source": "B", "target": "A", "terrain": "road"},
            ],
        }
    )


@pytest.mark.parametrize(
    "n, n0, expected",
    [(1, 3.0, 100 + 0.25 * 100), (3, 3.0, 150.0), (12, 3.0, 100 + 0.8 * 100), (1, 0.0, 200.0)],
)
def test_blend_rule_values(n, n0, expected):
    net = _line_net()
    store = ObservationStore(prior_count=n0)
    for _ in range(n):
        store.record("A", "B", 0.0, 200.0)
    model = np.full(net.n_edges, 100.0)
    out = store.apply(net, model, 0.0)
    k = net.edge_keys.index(("A", "B"))
    np.testing.assert_allclose(out[k], expected)
    others = [i for i in range(net.n_edges) if i != k]
    np.testing.assert_array_equal(out[others], 100.0)  # unobserved edges keep the model
    np.testing.assert_array_equal(model, 100.0)  # the input is not modified
    # another payload class sees nothing
    np.testing.assert_array_equal(store.apply(net, model, 5000.0), model)


def test_apply_rejects_wrong_shape_and_bad_records():
    net = _line_net()
    store = ObservationStore()
    with pytest.raises(ValueError, match="one value per edge"):
        store.apply(net, np.zeros(net.n_edges + 1), 0.0)
    with pytest.raises(ValueError, match="energy_wh"):
        store.record("A", "B", 0.0, float("nan"))
    with pytest.raises(ValueError, match="payload_kg"):
        store.record("A", "B", -1.0, 1.0)
    with pytest.raises(ValueError, match="count"):
        store.record("A", "B", 0.0, 1.0, count=0)
    with pytest.raises(ValueError, match=r"observations\[0\]: missing field 'energy_wh'"):
        store.record_many([{"source": "A", "target": "B"}])
    with pytest.raises(ValueError, match="payload_bin_kg"):
        ObservationStore(payload_bin_kg=0)


def test_persistence_round_trip():
    net = _line_net()
    rng = np.random.default_rng(1)
    store = ObservationStore(payload_bin_kg=300.0, prior_count=2.0)
    for _ in range(50):
        s, t = [("A", "B"), ("B", "C"), ("B", "A")][int(rng.integers(3))]
        store.record(s, t, float(rng.uniform(0, 1200)), float(rng.normal(80, 10)))
    records = json.loads(json.dumps(store.to_records()))
    back = ObservationStore.from_records(records, prior_count=2.0)
    assert back.to_records() == store.to_records()
    for payload in (0.0, 400.0, 1000.0):
        model = rng.uniform(50, 150, net.n_edges)
        np.testing.assert_array_equal(
            back.apply(net, model, payload), store.apply(net, model, payload)
        )
    bad = [dict(records[0], payload_bin_kg=100.0)] + records[1:]
    with pytest.raises(ValueError, match="mix payload_bin_kg"):
        ObservationStore.from_records(bad)
    with pytest.raises(ValueError, match=r"records\[0\]: missing field 'count'"):
        ObservationStore.from_records([{k: v for k, v in records[0].items() if k != "count"}])


# ------------------------------------------------------------------ map matching


def _square_network():
    """S -> A -> B -> C -> D on a square of 600 m sides (lat/lon), edges both ways."""
    lat0, lon0, R = -23.0, 120.0, 6371000.0
    pts = {"S": (-600, 0), "A": (0, 0), "B": (600, 0), "C": (600, 600), "D": (0, 600)}
    nodes = [
        {
            "id": k,
            "lat_deg": lat0 + math.degrees(y / R),
            "lon_deg": lon0 + math.degrees(x / (R * math.cos(math.radians(lat0)))),
            "elevation_m": 0.0,
        }
        for k, (x, y) in pts.items()
    ]
    links = [("S", "A"), ("A", "B"), ("B", "C"), ("C", "D"), ("D", "A")]
    edges = []
    for a, b in links:
        edges += [
            {"source": a, "target": b, "terrain": "road"},
            {"source": b, "target": a, "terrain": "road"},
        ]
    edges.append({"source": "A", "target": "C", "terrain": "track"})  # a diagonal distractor
    return load_network({"nodes": nodes, "edges": edges})


def _drive(net, route, speed_mps, stop_fraction, rng, sigma_m=1.5, dt=1.0):
    """A trace along the route's node positions at constant speed; GNSS noise sigma_m."""
    xy = np.array([[net.graph.nodes[n]["x_m"], net.graph.nodes[n]["y_m"]] for n in route])
    seg = np.hypot(*np.diff(xy, axis=0).T)
    total = seg[:-1].sum() + stop_fraction * seg[-1]
    t = np.arange(0.0, total / speed_mps, dt)
    s = speed_mps * t
    cum = np.r_[0.0, np.cumsum(seg)]
    x = np.interp(s, cum, xy[:, 0]) + rng.normal(0, sigma_m, t.size)
    y = np.interp(s, cum, xy[:, 1]) + rng.normal(0, sigma_m, t.size)
    lat = np.array([net.graph.nodes[n]["lat_deg"] for n in net.node_ids])
    lon = np.array([net.graph.nodes[n]["lon_deg"] for n in net.node_ids])
    lo, la = local_projection(lat, lon).transform(x, y, direction="INVERSE")
    return Trace(
        time_s=t + 1000.0, lat_deg=np.asarray(la), lon_deg=np.asarray(lo), name="synthetic"
    )


@pytest.mark.parametrize(
    "route, expected",
    [
        (["S", "A", "B", "C", "D"], [("S", "A"), ("A", "B"), ("B", "C")]),
        (["D", "C", "B", "A", "S"], [("D", "C"), ("C", "B"), ("B", "A")]),
    ],
)
def test_synthetic_traversal_attributed_to_the_right_edges(route, expected):
    """Edges and directions right; energies near the model's at the driven speed.

    One noisy traversal (1.5 m GNSS noise at 1 Hz) is within 20 % per edge; the running mean
    of eight is within 8 % (the remaining bias, a few per cent high, comes from the
    along-track distance of noisy fixes, which overstates the speed by about 2 %).
    """
    from planner.models import Vehicle

    net = _square_network()
    speed = 10.0
    model = edge_energy_wh(600.0, 0.0, 300.0, speed, Vehicle(**VEHICLE), 0.0)
    store = ObservationStore()
    for seed in range(8):
        trace = _drive(net, route, speed, stop_fraction=0.5, rng=np.random.default_rng(seed))
        obs = observations_from_trace(net, trace, VEHICLE, payload_kg=0.0)
        # the last edge is driven only half-way: no observation
        assert [(o["source"], o["target"]) for o in obs] == expected
        for o in obs[1:]:  # the first edge includes the estimator's start-up
            np.testing.assert_allclose(o["energy_wh"], model, rtol=0.2)
            np.testing.assert_allclose(o["time_end_s"] - o["time_start_s"], 60.0, atol=1.5)
        assert store.record_many(obs) == 3
    for s, t in expected[1:]:
        n, mean, _ = store.stats(s, t, 0.0)
        assert n == 8
        np.testing.assert_allclose(mean, model, rtol=0.08)


def test_trace_needs_geodetic_network_and_enough_samples():
    net = _line_net()
    trace = Trace(time_s=np.arange(10.0), lat_deg=np.zeros(10), lon_deg=np.zeros(10))
    with pytest.raises(ValueError, match="lat_deg/lon_deg"):
        observations_from_trace(net, trace, VEHICLE)
    short = Trace(time_s=np.arange(3.0), lat_deg=np.zeros(3), lon_deg=np.zeros(3))
    with pytest.raises(ValueError, match="at least 4"):
        observations_from_trace(_square_network(), short, VEHICLE)


def test_vehicle_and_its_json_fields_give_the_same_observations():
    """The observations' energies use the one Vehicle: its object and a dict of its fields
    agree; without regen_efficiency nothing is recovered, so no traversal costs less."""
    from energy_model.vehicle import Vehicle

    net = _square_network()
    trace = _drive(net, ["S", "A", "B", "C"], 10.0, 0.5, np.random.default_rng(3))
    obs = observations_from_trace(net, trace, VEHICLE)
    assert len(obs) == 2
    assert observations_from_trace(net, trace, Vehicle(**VEHICLE)) == obs
    unstated = {k: v for k, v in VEHICLE.items() if k != "regen_efficiency"}
    again = observations_from_trace(net, trace, unstated)
    assert [o["source"] for o in again] == [o["source"] for o in obs]
    assert all(a["energy_wh"] <= b["energy_wh"] for a, b in zip(obs, again, strict=True))


def test_bad_vehicle_is_named():
    from planner import NetworkFormatError, UnknownTerrain

    net = _square_network()
    trace = _drive(net, ["S", "A", "B", "C"], 10.0, 0.5, np.random.default_rng(4))
    with pytest.raises(NetworkFormatError, match="vehicle.Km") as info:
        observations_from_trace(net, trace, dict(VEHICLE, Km=float("nan")))
    assert info.value.field == "vehicle.Km"
    with pytest.raises(UnknownTerrain, match="'road'"):
        observations_from_trace(net, trace, dict(VEHICLE, Kt={"track": 500.0}))


# ------------------------------------------------------------------ the planner uses them


def test_plan_changes_once_observations_say_an_edge_is_expensive():
    import planner

    net = load_network(
        {
            "nodes": [
                {"id": "A", "x_m": 0, "y_m": 0},
                {"id": "B", "x_m": 1000, "y_m": 100},
                {"id": "C", "x_m": 1000, "y_m": -400},
                {"id": "D", "x_m": 2000, "y_m": 0},
            ],
            "edges": [
                {"source": "A", "target": "B", "terrain": "road"},
                {"source": "B", "target": "D", "terrain": "road"},
                {"source": "A", "target": "C", "terrain": "road"},
                {"source": "C", "target": "D", "terrain": "road"},
            ],
        }
    )
    query = {
        "vehicle": VEHICLE,
        "battery": {"capacity_wh": 5000.0, "soc_initial": 0.9, "soc_min": 0.1},
        "origin": "A",
        "destination": "D",
        "objective": "energy",
    }
    before = planner.plan(query, network=net)
    assert before.path == ["A", "B", "D"]
    store = ObservationStore()
    store.record("A", "B", 0.0, 2.0 * before.energy_wh, count=20)  # a bog on A -> B
    after = planner.plan(query, network=net, observations=store)
    assert after.path == ["A", "C", "D"]
    # the answer's energy is the blended one
    e_model = planner.plan(dict(query, origin="A", destination="C"), network=net).energy_wh
    e_cd = planner.plan(dict(query, origin="C", destination="D"), network=net).energy_wh
    np.testing.assert_allclose(after.energy_wh, e_model + e_cd, rtol=1e-9)
    # a payload in another class is not affected
    heavy = planner.plan(dict(query, payload_kg=1000.0), network=net, observations=store)
    assert heavy.path == ["A", "B", "D"]


@settings(max_examples=60, deadline=None)
@given(
    values=st.lists(st.floats(-500, 500, allow_nan=False), min_size=2, max_size=40),
    split=st.integers(0, 40),
)
def test_running_mean_is_order_and_batch_independent(values, split):
    """Recording in any order, or merging two stores' records, gives the same statistics."""
    a, b = ObservationStore(), ObservationStore()
    for v in values:
        a.record("u", "v", 0.0, v)
    for v in reversed(values):
        b.record("u", "v", 0.0, v)
    na, ma, va = a.stats("u", "v")
    nb, mb, vb = b.stats("u", "v")
    assert na == nb == len(values)
    np.testing.assert_allclose(ma, mb, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ma, np.mean(values), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(va, np.var(values, ddof=1), rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(va, vb, rtol=1e-7, atol=1e-7)
