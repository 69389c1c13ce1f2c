"""Fleet per-edge statistics: Chan's merge is exact, the fleet run equals the per-trace
observations, the records load into the planner, serial equals the Dask cluster."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from energy_model.io import write_csv_trace
from energy_model.trace import Trace
from planner import plan
from planner.fleet_observations import (
    chan_merge,
    load_observations,
    merge_records,
    merge_statistics,
    observe_fleet,
    partition_statistics,
    read_observation_records,
    write_observations,
)
from planner.network import load_network, local_projection
from planner.observations import ObservationStore, observations_from_trace

from ..dask_support import two_worker_cluster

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


# ------------------------------------------------------------------ the merge


@settings(max_examples=80, deadline=None)
@given(
    values=st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=1, max_size=60),
    cuts=st.lists(st.integers(0, 60), max_size=5),
)
def test_chan_merge_of_any_partitioning_equals_numpy_on_all_values(values, cuts):
    x = np.asarray(values)
    bounds = sorted({0, x.size, *(c for c in cuts if c <= x.size)})
    parts = [
        partition_statistics([{"source": "a", "target": "b", "energy_wh": v} for v in x[lo:hi]])
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)
    ]
    (n, mean, m2) = merge_statistics(parts)[("a", "b", 0)]
    assert n == x.size
    scale = max(1.0, float(np.max(np.abs(x))))
    np.testing.assert_allclose(mean, x.mean(), rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(m2, np.sum((x - x.mean()) ** 2), rtol=1e-7, atol=1e-6 * scale**2)


def test_chan_merge_reference_values():
    # {1, 2, 3} and {10, 20}: n 5, mean 7.2, M2 = sum (x - 7.2)^2 = 254.8
    a = (3, 2.0, 2.0)
    b = (2, 15.0, 50.0)
    n, mean, m2 = chan_merge(a, b)
    assert n == 5
    np.testing.assert_allclose([mean, m2], [7.2, 254.8], rtol=1e-12)
    assert chan_merge((0, 0.0, 0.0), b) == b


def test_merged_records_equal_one_store_of_all_traversals():
    rng = np.random.default_rng(4)
    obs = [
        {"source": s, "target": t, "payload_kg": p, "energy_wh": float(e)}
        for s, t, p, e in zip(
            rng.choice(["A", "B"], 200),
            rng.choice(["C", "D"], 200),
            rng.choice([0.0, 300.0, 900.0], 200),
            rng.normal(50, 10, 200),
            strict=True,
        )
    ]
    store = ObservationStore()
    store.record_many(obs)
    a = merge_records([], _records(obs[:70]))
    merged = merge_records(a, _records(obs[70:]))
    assert len(merged) == len(store)
    for r in merged:
        n, mean, var = store.stats(r["source"], r["target"], r["payload_class"] * 250.0)
        assert r["count"] == n
        np.testing.assert_allclose(r["mean_energy_wh"], mean, rtol=1e-12)
        np.testing.assert_allclose(r["m2_wh2"] / (n - 1), var, rtol=1e-9)
    with pytest.raises(ValueError, match="payload_bin_kg"):
        merge_records(merged, [dict(merged[0], payload_bin_kg=100.0)])
    with pytest.raises(ValueError, match="count"):
        merge_records(merged, [dict(merged[0], count=0)])


def _records(obs):
    from planner.fleet_observations import to_records

    return to_records(partition_statistics(obs), 250.0)


# ------------------------------------------------------------------ from traces


def _square_network():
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
    edges = []
    for a, b in [("S", "A"), ("A", "B"), ("B", "C"), ("C", "D"), ("D", "A")]:
        edges += [
            {"source": a, "target": b, "terrain": "road"},
            {"source": b, "target": a, "terrain": "road"},
        ]
    return {"nodes": nodes, "edges": edges}


def _drive(net, route, t0, rng, speed=10.0, sigma_m=1.5):
    xy = np.array([[net.graph.nodes[n]["x_m"], net.graph.nodes[n]["y_m"]] for n in route])
    seg = np.hypot(*np.diff(xy, axis=0).T)
    total = seg[:-1].sum() + 0.5 * seg[-1]
    t = np.arange(0.0, total / speed, 1.0)
    cum = np.r_[0.0, np.cumsum(seg)]
    x = np.interp(speed * t, cum, xy[:, 0]) + rng.normal(0, sigma_m, t.size)
    y = np.interp(speed * t, cum, xy[:, 1]) + rng.normal(0, sigma_m, t.size)
    lat = np.array([net.graph.nodes[n]["lat_deg"] for n in net.node_ids])
    lon = np.array([net.graph.nodes[n]["lon_deg"] for n in net.node_ids])
    lo, la = local_projection(lat, lon).transform(x, y, direction="INVERSE")
    return Trace(time_s=t + t0, lat_deg=np.asarray(la), lon_deg=np.asarray(lo))


ROUTES = [["S", "A", "B", "C", "D"], ["D", "C", "B", "A", "S"]]


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Four vehicles, each a day of two drives separated by a gap; the per-drive
    observations from observations_from_trace directly."""
    root = tmp_path_factory.mktemp("obsfleet")
    spec = _square_network()
    net = load_network(spec)
    direct = []
    for v in range(4):
        rng = np.random.default_rng(v)
        drives = [_drive(net, ROUTES[(v + k) % 2], 1000.0 + 2000.0 * k, rng) for k in range(2)]
        for d in drives:
            direct.extend(observations_from_trace(net, d, VEHICLE))
        day = Trace(
            time_s=np.concatenate([d.time_s for d in drives]),
            lat_deg=np.concatenate([d.lat_deg for d in drives]),
            lon_deg=np.concatenate([d.lon_deg for d in drives]),
        )
        write_csv_trace(day, root / f"veh{v}.csv")
    (root / "zz_broken.csv").write_text("nothing here\n")
    (root / "net.json").write_text(json.dumps(spec))
    return root, spec, direct


@pytest.fixture(scope="module")
def serial(fleet):
    root, spec, _ = fleet
    return observe_fleet(sorted(root.glob("*.csv")), spec, VEHICLE)


def test_fleet_statistics_equal_those_of_each_drive(fleet, serial):
    _root, _spec, direct = fleet
    assert serial["units"] == 5 and serial["trips"] == 8
    assert serial["traversals"] == len(direct) == 24
    assert len(serial["errors"]) == 1 and "zz_broken.csv" in serial["errors"][0]
    want = {}
    for o in direct:
        want.setdefault((o["source"], o["target"]), []).append(o["energy_wh"])
    got = {(r["source"], r["target"]): r for r in serial["records"]}
    assert set(got) == set(want)
    for key, xs in want.items():
        x = np.asarray(xs)
        assert got[key]["count"] == x.size
        np.testing.assert_allclose(got[key]["mean_energy_wh"], x.mean(), rtol=1e-9)
        np.testing.assert_allclose(got[key]["m2_wh2"], np.sum((x - x.mean()) ** 2), rtol=1e-6)


@pytest.mark.parametrize("suffix", [".json", ".parquet", ".csv"])
def test_written_observations_load_into_the_planner(fleet, serial, tmp_path, suffix):
    _root, spec, _ = fleet
    path = write_observations(serial, tmp_path / f"obs{suffix}")
    records = read_observation_records(path)
    assert records == serial["records"] or all(
        a["count"] == b["count"] and np.isclose(a["mean_energy_wh"], b["mean_energy_wh"])
        for a, b in zip(records, serial["records"], strict=True)
    )
    store = load_observations(path, prior_count=0.0)
    net = load_network(spec)
    battery = {"capacity_wh": 5000.0, "soc_initial": 0.9, "soc_min": 0.1, "soc_max": 1.0}
    q = {"vehicle": VEHICLE, "battery": battery, "origin": "A", "destination": "B"}
    q["objective"] = "energy"
    answer = plan(q, network=net, observations=store)
    mean_ab = next(
        r["mean_energy_wh"] for r in serial["records"] if (r["source"], r["target"]) == ("A", "B")
    )
    np.testing.assert_allclose(answer.energy_wh, mean_ab, rtol=1e-9)


def test_cluster_statistics_equal_serial(fleet, serial):
    root, spec, _ = fleet
    with two_worker_cluster() as (client, _cluster):
        got = observe_fleet(sorted(root.glob("*.csv")), spec, VEHICLE, client=client)
    assert got["records"] == serial["records"]
    assert {k: got[k] for k in ("units", "trips", "traversals", "errors")} == {
        k: serial[k] for k in ("units", "trips", "traversals", "errors")
    }
