"""One vehicle file gives one answer through every door.

The same vehicle JSON (without ``regen_efficiency``, so on its documented default; with a
battery; and as a full calibration result carrying ``gnss_speed_scale``) and the same GNSS
trace give identical trip energy through the library (``estimate_trip_energy``), the command
line (``evplan estimate``) and HTTP (``POST /v1/estimates``: JSON trace, uploaded CSV, stored
vehicle). A one-edge network gives the same planned energy through the library
(``planner.plan``), ``evplan route``, ``POST /v1/routes`` and a scenario file, equal to
``energy_model.power.battery_power`` times the edge time computed here. On a 6 % descent the
vehicle's default regeneration efficiency decides the energy, and it is the same (0) at every
door.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose

from api.app import create_app
from api.cli import main
from energy_model.gnss import enu_to_geodetic
from energy_model.io import read_trace
from energy_model.io.csv_trace import write_csv_trace
from energy_model.power import battery_power
from energy_model.trace import Trace
from energy_model.trip_energy import estimate_trip_energy
from energy_model.vehicle import Vehicle, parse_vehicle

# A battery-electric haul truck; regen_efficiency deliberately not stated.
VEHICLE = {
    "name": "haul truck",
    "Km": 6.6e-4,
    "Kv": 0.8,
    "Kt": {"haul_road": 436.0},
    "mass_kg": 2000.0,
    "drivetrain_efficiency": 0.9,
    "auxiliary_power_w": 400.0,
    "cruise_speed_mps": 5.0,
}
BATTERY = {"capacity_wh": 50000.0, "soc_initial": 0.9, "soc_min": 0.1, "soc_max": 1.0}
SPEED_SCALE = 0.98
ORIGIN = (-23.36, 119.73, 0.0)
GRADE = 0.06  # 6 % descent
RTOL = 1e-12

VARIANTS = ("bare", "battery", "calibration")
ESTIMATE_DOORS = ("library", "cli", "http_json", "http_upload", "http_stored")
ROUTE_DOORS = ("library", "cli", "http", "scenario")


def _vehicle_document(variant: str) -> dict:
    """The vehicle file's content for a variant."""
    if variant == "bare":
        return dict(VEHICLE)
    if variant == "battery":
        return {**VEHICLE, "battery": BATTERY}
    return {"vehicle": dict(VEHICLE), "gnss_speed_scale": SPEED_SCALE, "n_units": 4}


def _inner(document: dict) -> dict:
    return document.get("vehicle", document)


# --------------------------------------------------------------------------------- traces


def _downhill(seed=0):
    """4 km east down a 6 % grade at 5 m/s, 1 Hz, 1.5 m position noise, elevation falling."""
    rng = np.random.default_rng(seed)
    t = np.arange(801, dtype=float)
    s = 5.0 * t
    east = s + rng.normal(0.0, 1.5, t.size)
    north = rng.normal(0.0, 1.5, t.size)
    lat, lon, _ = enu_to_geodetic(east, north, origin=ORIGIN)
    z = 500.0 - GRADE * s
    return Trace(t, lat, lon, z, name="downhill")


def _rolling(seed=1):
    """10 min of stop-and-go over hills, 1 Hz, 2 m position noise, integer elevation."""
    rng = np.random.default_rng(seed)
    n = 600
    t = np.arange(n, dtype=float)
    v = np.clip(6.0 + 5.0 * np.sin(2 * np.pi * t / 120.0), 0.0, None)
    s = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]))]
    heading = 0.6 * np.sin(s / 400.0)
    step = np.r_[0.0, np.diff(s)]
    east = np.cumsum(step * np.cos(heading)) + rng.normal(0.0, 2.0, n)
    north = np.cumsum(step * np.sin(heading)) + rng.normal(0.0, 2.0, n)
    lat, lon, _ = enu_to_geodetic(east, north, origin=ORIGIN)
    z = np.round(420.0 + 12.0 * np.sin(s / 300.0))
    return Trace(t, lat, lon, z, name="rolling")


TRACES = {"downhill": _downhill, "rolling": _rolling}


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(None)) as c:
        yield c


@pytest.fixture(scope="module")
def trace_files(tmp_path_factory):
    """Each trace written as CSV and read back: the one trace every door sees."""
    tmp = tmp_path_factory.mktemp("traces")
    out = {}
    for name, make in TRACES.items():
        path = tmp / f"{name}.csv"
        write_csv_trace(make(), path)
        out[name] = path
    return out


def _write_vehicle(tmp_path, document) -> str:
    path = tmp_path / "vehicle.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    return str(path)


def _json_trace(trace: Trace) -> dict:
    return {
        "time_s": trace.time_s.tolist(),
        "lat_deg": trace.lat_deg.tolist(),
        "lon_deg": trace.lon_deg.tolist(),
        "elevation_m": trace.elevation_m.tolist(),
    }


def _estimate(door, document, trace_path, tmp_path, client, capsys) -> dict:
    """``{"energy_wh", "distance_m", "Q"}`` of the trace through one door."""
    vehicle = _inner(document)
    scale = document.get("gnss_speed_scale", 1.0)
    if door == "library":
        est = estimate_trip_energy(
            read_trace(trace_path), parse_vehicle(vehicle), speed_scale=scale
        )
        return {"energy_wh": est.energy_wh, "distance_m": est.distance_m, "Q": est.Q}
    if door == "cli":
        argv = ["estimate", str(trace_path), "--vehicle", _write_vehicle(tmp_path, document)]
        capsys.readouterr()
        assert main([*argv, "--json"]) == 0
        return json.loads(capsys.readouterr().out)
    extra = {"speed_scale": scale} if scale != 1.0 else {}
    if door == "http_json":
        body = {
            "trace": _json_trace(read_trace(trace_path)),
            "vehicle": vehicle,
            "include_series": False,
            **extra,
        }
        r = client.post("/v1/estimates", json=body)
    elif door == "http_upload":
        files = {"file": (trace_path.name, trace_path.read_bytes(), "text/csv")}
        data = {"vehicle": json.dumps(vehicle), "include_series": "false"}
        data.update({k: str(v) for k, v in extra.items()})
        r = client.post("/v1/estimates", files=files, data=data)
    else:  # http_stored
        put = client.put("/v1/vehicles/one-vehicle", json=vehicle)
        assert put.status_code in (200, 201), put.text
        body = {
            "trace": _json_trace(read_trace(trace_path)),
            "vehicle_id": "one-vehicle",
            "include_series": False,
            **extra,
        }
        r = client.post("/v1/estimates", json=body)
    assert r.status_code == 200, r.text
    return r.json()


# ------------------------------------------------------------------ (a) trip energy, 5 doors


@pytest.mark.parametrize("trace_name", sorted(TRACES))
@pytest.mark.parametrize("variant", VARIANTS)
def test_trip_energy_is_the_same_through_every_door(
    trace_name, variant, trace_files, tmp_path, client, capsys
):
    document = _vehicle_document(variant)
    path = trace_files[trace_name]
    answers = {
        door: _estimate(door, document, path, tmp_path, client, capsys) for door in ESTIMATE_DOORS
    }
    reference = answers["library"]
    assert math.isfinite(reference["energy_wh"]) and reference["distance_m"] > 1000.0
    for door, got in answers.items():
        assert got["Q"] == reference["Q"], door
        assert_allclose(got["energy_wh"], reference["energy_wh"], rtol=RTOL, err_msg=door)
        assert_allclose(got["distance_m"], reference["distance_m"], rtol=RTOL, err_msg=door)


def test_descent_regenerates_nothing_by_default(trace_files):
    """The default regeneration efficiency decides the descent: the unstated vehicle is the
    one with regen_efficiency 0 (the auxiliary load, less nothing), not the old default 1."""
    trace = read_trace(trace_files["downhill"])
    unstated = estimate_trip_energy(trace, VEHICLE)
    zero = estimate_trip_energy(trace, {**VEHICLE, "regen_efficiency": 0.0})
    full = estimate_trip_energy(trace, {**VEHICLE, "regen_efficiency": 1.0})
    assert unstated.energy_wh == zero.energy_wh
    # With nothing recovered, the descent costs about the auxiliary load over its duration
    # (noise in speed and grade makes a few samples draw traction power).
    aux_wh = VEHICLE["auxiliary_power_w"] * unstated.duration_s / 3600.0
    assert aux_wh <= unstated.energy_wh < 1.1 * aux_wh
    assert full.energy_wh < -500.0  # full regeneration would recharge the battery


# ------------------------------------------------------------- (b) planned energy, 4 doors

LENGTH_M, SPEED_MPS, PAYLOAD_KG = 4000.0, 5.0, 300.0
NETWORK = {
    "nodes": [
        {"id": "crest", "x_m": 0.0, "y_m": 0.0, "elevation_m": 560.0},
        {"id": "pit", "x_m": 3992.8, "y_m": 0.0, "elevation_m": 560.0 - GRADE * LENGTH_M},
    ],
    "edges": [
        {"source": "crest", "target": "pit", "terrain": "haul_road", "length_m": LENGTH_M,
         "speed_mps": SPEED_MPS},
        {"source": "pit", "target": "crest", "terrain": "haul_road", "length_m": LENGTH_M},
    ],
}  # fmt: skip
QUERIES = {"down": ("crest", "pit"), "up": ("pit", "crest")}


def _query(vehicle, direction, with_battery=True) -> dict:
    origin, destination = QUERIES[direction]
    q = {
        "vehicle": vehicle,
        "origin": origin,
        "destination": destination,
        "objective": "energy",
        "payload_kg": PAYLOAD_KG,
    }
    if with_battery:
        q["battery"] = BATTERY
    return q


SCENARIO = """\
name = "one vehicle"

[vehicle]
file = "vehicle.json"

[battery]
capacity_wh = {capacity_wh}
soc_initial = {soc_initial}
soc_min = {soc_min}
soc_max = {soc_max}

[network]
file = "network.json"

[[queries]]
name = "{direction}"
origin = "{origin}"
destination = "{destination}"
objective = "energy"
payload_kg = {payload_kg}
"""


def _planned(door, vehicle, direction, tmp_path, client, capsys) -> float:
    """Planned energy [Wh] of one query through one door."""
    import planner

    if door == "library":
        return planner.plan(_query(vehicle, direction), network=NETWORK).energy_wh
    if door == "http":
        r = client.post("/v1/routes", json={**_query(vehicle, direction), "network": NETWORK})
        assert r.status_code == 200, r.text
        return r.json()["energy_wh"]
    (tmp_path / "network.json").write_text(json.dumps(NETWORK), encoding="utf-8")
    capsys.readouterr()
    if door == "cli":
        qfile = tmp_path / "query.json"
        qfile.write_text(json.dumps(_query(vehicle, direction)), encoding="utf-8")
        assert main(["route", str(qfile), "--network", str(tmp_path / "network.json"),
                     "--json"]) == 0  # fmt: skip
        return json.loads(capsys.readouterr().out)["energy_wh"]
    # scenario: the vehicle file itself, the battery in the scenario
    _write_vehicle(tmp_path, vehicle)
    origin, destination = QUERIES[direction]
    text = SCENARIO.format(
        direction=direction, origin=origin, destination=destination, payload_kg=PAYLOAD_KG,
        **BATTERY,
    )  # fmt: skip
    path = tmp_path / "scenario.toml"
    path.write_text(text, encoding="utf-8")
    argv = ["scenario", "run", str(path), "--json", "--out", str(tmp_path / "out")]
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert len(rows) == 1 and rows[0]["feasible"]
    return rows[0]["energy_wh"]


def _edge_energy_wh(vehicle, direction) -> float:
    """battery_power at zero acceleration on the edge's slope, times length / speed [Wh]."""
    v = parse_vehicle(vehicle)
    dz = -GRADE * LENGTH_M if direction == "down" else GRADE * LENGTH_M
    speed = SPEED_MPS if direction == "down" else v.cruise_speed_mps
    slope = math.asin(dz / LENGTH_M)
    p = battery_power(v, speed, 0.0, slope, PAYLOAD_KG, "haul_road")
    return p * (LENGTH_M / speed) / 3600.0


@pytest.mark.parametrize("direction", sorted(QUERIES))
@pytest.mark.parametrize("door", ROUTE_DOORS)
def test_planned_energy_is_battery_power_times_time(door, direction, tmp_path, client, capsys):
    expected = _edge_energy_wh(VEHICLE, direction)
    got = _planned(door, VEHICLE, direction, tmp_path, client, capsys)
    assert_allclose(got, expected, rtol=RTOL)


def test_vehicle_battery_serves_a_query_without_one():
    import planner

    carried = {**VEHICLE, "battery": BATTERY}
    for direction in QUERIES:
        q = _query(carried, direction, with_battery=False)
        ans = planner.plan(q, network=NETWORK)
        assert ans.feasible
        assert_allclose(ans.energy_wh, _edge_energy_wh(VEHICLE, direction), rtol=RTOL)


# ---------------------------------------------- (c) the default regeneration at every door


@pytest.mark.parametrize("door", ROUTE_DOORS)
def test_default_regeneration_is_the_same_at_every_route_door(door, tmp_path, client, capsys):
    """Down the 6 % grade: the vehicle without regen_efficiency plans as regen 0 everywhere
    (the auxiliary load over the edge time), not as full regeneration."""
    got = _planned(door, VEHICLE, "down", tmp_path, client, capsys)
    zero = _edge_energy_wh({**VEHICLE, "regen_efficiency": 0.0}, "down")
    full = _edge_energy_wh({**VEHICLE, "regen_efficiency": 1.0}, "down")
    assert_allclose(got, zero, rtol=RTOL)
    assert_allclose(zero, VEHICLE["auxiliary_power_w"] * LENGTH_M / SPEED_MPS / 3600.0, rtol=RTOL)
    assert full < 0 < zero


@pytest.mark.parametrize("door", ESTIMATE_DOORS)
def test_default_regeneration_is_the_same_at_every_estimate_door(
    door, trace_files, tmp_path, client, capsys
):
    path = trace_files["downhill"]
    got = _estimate(door, dict(VEHICLE), path, tmp_path, client, capsys)["energy_wh"]
    zero = estimate_trip_energy(read_trace(path), {**VEHICLE, "regen_efficiency": 0.0})
    full = estimate_trip_energy(read_trace(path), {**VEHICLE, "regen_efficiency": 1.0})
    assert_allclose(got, zero.energy_wh, rtol=RTOL)
    assert full.energy_wh < 0 < zero.energy_wh


def test_default_regeneration_is_the_vehicles():
    assert Vehicle.model_fields["regen_efficiency"].default == 0.0
    assert parse_vehicle(VEHICLE).regen_efficiency == 0.0
