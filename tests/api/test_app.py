"""In-process tests of every endpoint: status codes, bodies and error text."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from api.app import create_app

API_KEY = "test-key"


# --------------------------------------------------------------------------------------------
# shared inputs (imported by the other API test modules)
# --------------------------------------------------------------------------------------------
def small_network() -> dict:
    """A 2 x 3 grid in local metres with a hill at C and a charger at B (both edge directions)."""
    pos = {
        "A": (0, 0, 0),
        "B": (400, 0, 5),
        "C": (800, 0, 30),
        "D": (0, 400, 0),
        "E": (400, 400, 0),
        "F": (800, 400, 10),
    }
    nodes = [{"id": k, "x_m": x, "y_m": y, "elevation_m": z} for k, (x, y, z) in pos.items()]
    pairs = [
        ("A", "B", "haul_road"),
        ("B", "C", "ramp"),
        ("C", "F", "haul_road"),
        ("A", "D", "haul_road"),
        ("D", "E", "paddock"),
        ("E", "F", "paddock"),
        ("B", "E", "paddock"),
    ]
    edges = []
    for a, b, terrain in pairs:
        for src, dst in ((a, b), (b, a)):
            edges.append(
                {
                    "source": src,
                    "target": dst,
                    "length_m": 400.0,
                    "terrain": terrain,
                    "speed_mps": 8.0,
                }
            )
    return {"nodes": nodes, "edges": edges, "chargers": [{"node": "B", "power_w": 50000.0}]}


def vehicle() -> dict:
    return {
        "name": "test utility EV",
        "Km": 6.6e-4,
        "Kv": 0.8,
        "Kt": {"haul_road": 436.0, "ramp": 545.0, "paddock": 1743.0},
        "mass_kg": 2000.0,
        "drivetrain_efficiency": 0.9,
        "regen_efficiency": 0.6,
        "auxiliary_power_w": 400.0,
        "cruise_speed_mps": 8.0,
        "battery": {"capacity_wh": 40000.0, "soc_initial": 0.8, "soc_min": 0.1, "soc_max": 0.95},
    }


def straight_trace(n: int = 200, speed_mps: float = 5.0, dt: float = 0.2, seed: int = 1) -> dict:
    """A constant-speed run due north with 0.5 m GNSS noise, as the JSON trace model."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    north = speed_mps * t + rng.normal(0, 0.5, n)
    lat = -23.0 + np.degrees(north / 6371000.0)
    lon = np.full(n, 120.0) + np.degrees(rng.normal(0, 0.5, n) / (6371000.0 * math.cos(0.4)))
    return {"time_s": t.tolist(), "lat_deg": lat.tolist(), "lon_deg": lon.tolist()}


def errors_of(response) -> list[dict]:
    body = response.json()
    assert set(body) == {"detail"}, body
    for item in body["detail"]:
        assert set(item) == {"loc", "msg", "type"}, item
    return body["detail"]


def locs(response) -> list[list]:
    return [e["loc"] for e in errors_of(response)]


@pytest.fixture
def client():
    with TestClient(create_app(None)) as c:
        yield c


@pytest.fixture
def keyed(tmp_path):
    with TestClient(create_app(str(tmp_path / "db.sqlite"), api_key=API_KEY)) as c:
        yield c


# --------------------------------------------------------------------------------------------
# service
# --------------------------------------------------------------------------------------------
def test_healthz_and_docs(client):
    r = client.get("/healthz")
    assert r.status_code == 200 and r.json()["status"] == "ok"
    assert r.json()["database"] == "memory"
    assert client.get("/docs").status_code == 200
    schema = client.get("/openapi.json").json()
    assert all(p in ("/healthz", "/readyz") or p.startswith("/v1/") for p in schema["paths"])
    # every operation declares its success response model
    for path, ops in schema["paths"].items():
        for method, op in ops.items():
            ok = [c for c in op["responses"] if c.startswith("2")]
            assert ok, (method, path)
            content = op["responses"][ok[0]].get("content", {})
            assert "$ref" in json.dumps(content), (method, path)


def test_unknown_path_is_404_in_the_error_shape(client):
    r = client.get("/v1/nothing")
    assert r.status_code == 404
    assert errors_of(r)[0]["msg"] == "Not Found"


# --------------------------------------------------------------------------------------------
# networks
# --------------------------------------------------------------------------------------------
def test_network_crud_and_paging(client):
    net = small_network()
    r = client.put("/v1/networks/mine", json=net)
    assert r.status_code == 201, r.text
    info = r.json()
    assert info["created"] is True and info["version"] == 1
    assert (info["nodes"], info["edges"], info["chargers"]) == (6, 14, 1)
    r = client.put("/v1/networks/mine", json=net)
    assert r.status_code == 200 and r.json()["version"] == 2 and r.json()["created"] is False

    r = client.get("/v1/networks/mine")
    assert r.status_code == 200
    doc = r.json()
    assert doc["version"] == 2 and doc["id"] == "mine"
    assert [n["id"] for n in doc["network"]["nodes"]] == [n["id"] for n in net["nodes"]]
    assert doc["network"]["edges"][0]["terrain"] == "haul_road"

    for i in range(4):
        assert client.put(f"/v1/networks/n{i}", json=net).status_code == 201
    r = client.get("/v1/networks", params={"limit": 2})
    page = r.json()
    assert (page["total"], page["next_offset"], len(page["items"])) == (5, 2, 2)
    seen = [it["id"] for it in page["items"]]
    while page["next_offset"] is not None:
        page = client.get("/v1/networks", params={"limit": 2, "offset": page["next_offset"]}).json()
        seen += [it["id"] for it in page["items"]]
    assert seen == sorted(["mine", "n0", "n1", "n2", "n3"])
    assert "network" not in page["items"][0]  # lists carry no bodies

    r = client.delete("/v1/networks/mine")
    assert r.status_code == 200 and r.json() == {"id": "mine", "deleted": True}
    r = client.get("/v1/networks/mine")
    assert r.status_code == 404
    assert errors_of(r) == [
        {"loc": ["path", "network_id"], "msg": "no network with id 'mine'", "type": "not_found"}
    ]
    assert client.delete("/v1/networks/mine").status_code == 404


@pytest.mark.parametrize(
    "mutate, loc_part, text",
    [
        (lambda n: n["edges"][3].update(target="ZZ"), "edges", "ZZ"),
        (lambda n: n["nodes"][0].pop("x_m"), "nodes", "x_m"),
        (lambda n: n["edges"][0].update(length_m=-5), "length_m", "greater than 0"),
        (lambda n: n.update(nodes=[]), "nodes", "at least 1"),
        (lambda n: n["chargers"][0].update(power_w="fast"), "power_w", "number"),
    ],
)
def test_bad_network_is_422_naming_the_field(client, mutate, loc_part, text):
    net = small_network()
    mutate(net)
    r = client.put("/v1/networks/bad", json=net)
    assert r.status_code == 422, r.text
    errs = errors_of(r)
    assert any(loc_part in map(str, e["loc"]) or loc_part in e["msg"] for e in errs), errs
    assert any(text in e["msg"] for e in errs), errs
    assert client.get("/v1/networks/bad").status_code == 404  # nothing stored


@pytest.mark.parametrize("bad_id", ["has space", "-leading", "x" * 129, "a/b"])
def test_bad_ids(client, bad_id):
    r = client.put(f"/v1/networks/{bad_id}", json=small_network())
    assert r.status_code in (404, 422)  # "a/b" is no route at all
    if r.status_code == 422:
        assert locs(r) == [["path", "network_id"]]


def test_invalid_json_and_paging_parameters(client):
    r = client.put(
        "/v1/networks/x", content=b"{not json", headers={"content-type": "application/json"}
    )
    assert r.status_code == 422 and errors_of(r)[0]["type"] == "json_invalid"
    r = client.get("/v1/networks", params={"limit": 0})
    assert r.status_code == 422 and locs(r) == [["query", "limit"]]
    r = client.get("/v1/vehicles", params={"offset": -1})
    assert r.status_code == 422 and locs(r) == [["query", "offset"]]


# --------------------------------------------------------------------------------------------
# vehicles
# --------------------------------------------------------------------------------------------
def test_vehicle_crud(client):
    v = vehicle()
    r = client.put("/v1/vehicles/ute", json=v)
    assert r.status_code == 201 and r.json()["vehicle"]["Km"] == v["Km"]
    r = client.put("/v1/vehicles/ute", json={**v, "Km": 7e-4})
    assert r.status_code == 200 and r.json()["version"] == 2
    got = client.get("/v1/vehicles/ute").json()
    assert got["vehicle"]["Km"] == 7e-4 and got["vehicle"]["battery"] == v["battery"]
    page = client.get("/v1/vehicles").json()
    assert page["total"] == 1 and page["next_offset"] is None
    assert page["items"][0]["vehicle"]["Kt"] == v["Kt"]
    assert client.delete("/v1/vehicles/ute").status_code == 200
    r = client.get("/v1/vehicles/ute")
    assert r.status_code == 404 and errors_of(r)[0]["msg"] == "no vehicle with id 'ute'"


@pytest.mark.parametrize(
    "change, loc, text",
    [
        ({"Km": -1}, ["body", "Km"], "greater than or equal to 0"),
        ({"drivetrain_efficiency": 1.5}, ["body", "drivetrain_efficiency"], "less than or equal"),
        ({"Kt": {}}, ["body", "Kt"], "at least 1"),
        ({"mass_kg": None}, ["body", "mass_kg"], "number"),
        ({"colour": "red"}, ["body", "colour"], "Extra inputs"),
        ({"battery": {"capacity_wh": 1, "soc_initial": 2}}, ["body", "battery", "soc_initial"], ""),
    ],
)
def test_bad_vehicle_is_422_naming_the_field(client, change, loc, text):
    r = client.put("/v1/vehicles/v", json={**vehicle(), **change})
    assert r.status_code == 422
    errs = errors_of(r)
    assert any(e["loc"] == loc and text in e["msg"] for e in errs), errs


def test_nan_is_rejected(client):
    body = json.dumps({**vehicle(), "Km": float("nan")})  # Python writes the NaN literal
    r = client.put("/v1/vehicles/v", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422 and locs(r) == [["body", "Km"]]


# --------------------------------------------------------------------------------------------
# API key, body limits
# --------------------------------------------------------------------------------------------
def test_writes_need_the_api_key(keyed):
    v = vehicle()
    r = keyed.put("/v1/vehicles/v", json=v)
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    assert errors_of(r)[0]["loc"] == ["header", "X-API-Key"]
    assert keyed.put("/v1/vehicles/v", json=v, headers={"X-API-Key": "wrong"}).status_code == 401
    assert keyed.put("/v1/vehicles/v", json=v, headers={"X-API-Key": API_KEY}).status_code == 201
    bearer = {"Authorization": f"Bearer {API_KEY}"}
    assert keyed.put("/v1/vehicles/v", json=v, headers=bearer).status_code == 200
    # reads stay open
    assert keyed.get("/v1/vehicles/v").status_code == 200
    assert keyed.get("/v1/vehicles").status_code == 200
    assert keyed.delete("/v1/vehicles/v").status_code == 401
    assert keyed.put("/v1/networks/n", json=small_network()).status_code == 401
    assert keyed.delete("/v1/vehicles/v", headers=bearer).status_code == 200
    # a calibration is open, storing it is a write
    cal = calibration_request()
    assert keyed.post("/v1/calibrations", json=cal).status_code == 200
    stored = {**cal, "store_as": "cal", "vehicle": {"mass_kg": 50, "drivetrain_efficiency": 0.8}}
    assert keyed.post("/v1/calibrations", json=stored).status_code == 401
    assert keyed.post("/v1/calibrations", json=stored, headers=bearer).status_code == 200


def test_oversized_body_is_413():
    with TestClient(create_app(None, max_body_bytes=1000)) as c:
        r = c.put("/v1/networks/n", json=small_network())  # about 1.5 kB
        assert r.status_code == 413
        assert errors_of(r)[0]["loc"] == ["body"] and "exceeds the limit" in errors_of(r)[0]["msg"]

        def chunks():  # no content-length: streamed, counted as it arrives
            data = json.dumps(small_network()).encode()
            for i in range(0, len(data), 300):
                yield data[i : i + 300]

        r = c.put("/v1/networks/n", content=chunks(), headers={"content-type": "application/json"})
        assert r.status_code == 413
        assert c.put("/v1/vehicles/v", json=vehicle()).status_code == 201  # small is fine


def test_oversized_trace_is_413():
    with TestClient(create_app(None, max_trace_points=100)) as c:
        r = c.post("/v1/estimates", json={"trace": straight_trace(150), "vehicle": one_terrain()})
        assert r.status_code == 413
        err = errors_of(r)[0]
        assert (
            err["loc"] == ["body", "trace"] and "150 points exceeds the limit of 100" in err["msg"]
        )


# --------------------------------------------------------------------------------------------
# calibrations
# --------------------------------------------------------------------------------------------
TRUE = {"Km": 0.02, "Kv": 1.5, "Kt": {"grass": 60.0, "asphalt": 25.0}}


def calibration_request(noise_w: float = 0.0) -> dict:
    rng = np.random.default_rng(3)
    trials = []
    for terrain, kt in TRUE["Kt"].items():
        for v in (0.5, 1.0, 1.5, 2.0):
            f = TRUE["Kv"] * v * v + kt
            p = TRUE["Km"] * f * f + f * v + rng.normal(0, noise_w)
            trials.append({"mean_speed_mps": v, "mean_power_w": p, "terrain": terrain})
    return {"trials": trials}


def test_calibration_recovers_parameters_and_stores_vehicle(client):
    r = client.post("/v1/calibrations", json=calibration_request())
    assert r.status_code == 200, r.text
    out = r.json()
    np.testing.assert_allclose([out["Km"], out["Kv"]], [TRUE["Km"], TRUE["Kv"]], rtol=1e-5)
    for k, v in TRUE["Kt"].items():
        np.testing.assert_allclose(out["Kt"][k], v, rtol=1e-5)
    assert out["trials"] == 8 and len(out["residuals_w"]) == 8 and out["vehicle"] is None

    noisy = calibration_request(noise_w=0.5)
    base = {"mass_kg": 50.0, "drivetrain_efficiency": 0.8, "name": "robot"}
    r = client.post("/v1/calibrations", json={**noisy, "store_as": "robot", "vehicle": base})
    assert r.status_code == 200, r.text
    out = r.json()
    for name in ("Km", "Kv", "Kt[grass]", "Kt[asphalt]"):
        lo, hi = out["confidence_intervals"][name]
        assert lo < hi
    lo, hi = out["confidence_intervals"]["Kv"]
    assert lo <= out["Kv"] <= hi
    assert out["vehicle_id"] == "robot" and out["version"] == 1
    stored = client.get("/v1/vehicles/robot").json()["vehicle"]
    assert stored["Km"] == out["Km"] and stored["Kt"] == out["Kt"] and stored["mass_kg"] == 50.0


def test_bad_calibrations(client):
    r = client.post("/v1/calibrations", json={"trials": calibration_request()["trials"][:2]})
    assert r.status_code == 422 and locs(r) == [["body", "trials"]]
    r = client.post("/v1/calibrations", json={**calibration_request(), "store_as": "x"})
    assert r.status_code == 422 and "store_as needs vehicle" in errors_of(r)[0]["msg"]
    trials = calibration_request()["trials"]
    trials[1]["mean_speed_mps"] = 0
    r = client.post("/v1/calibrations", json={"trials": trials})
    assert r.status_code == 422 and locs(r) == [["body", "trials", 1, "mean_speed_mps"]]
    # one terrain with one speed per trial cannot identify three parameters
    same = [{"mean_speed_mps": 1.0, "mean_power_w": 30.0, "terrain": "a"}] * 4
    r = client.post("/v1/calibrations", json={"trials": same})
    assert r.status_code == 422, r.text
    assert errors_of(r)[0]["msg"]


# --------------------------------------------------------------------------------------------
# estimates
# --------------------------------------------------------------------------------------------
def one_terrain() -> dict:
    v = vehicle()
    v["Kt"] = {"haul_road": v["Kt"]["haul_road"]}
    return v


def test_bad_estimates(client):
    tr = straight_trace(50)
    r = client.post("/v1/estimates", json={"trace": tr, "vehicle": vehicle()})
    assert r.status_code == 422
    assert errors_of(r)[0]["loc"] == ["body", "terrain"]
    assert "several Kt terrains" in errors_of(r)[0]["msg"]
    r = client.post("/v1/estimates", json={"trace": tr, "vehicle": vehicle(), "terrain": "moon"})
    assert r.status_code == 422 and "'moon' has no Kt" in errors_of(r)[0]["msg"]
    bad = dict(tr, time_s=tr["time_s"][::-1])
    r = client.post("/v1/estimates", json={"trace": bad, "vehicle": one_terrain()})
    assert r.status_code == 422 and "strictly increasing" in errors_of(r)[0]["msg"]
    bad = dict(tr, lat_deg=tr["lat_deg"][:-1])
    r = client.post("/v1/estimates", json={"trace": bad, "vehicle": one_terrain()})
    assert r.status_code == 422 and "lat_deg has 49 samples, time_s has 50" in r.text
    bad = dict(tr, lat_deg=[95.0] * 50)
    r = client.post("/v1/estimates", json={"trace": bad, "vehicle": one_terrain()})
    assert r.status_code == 422 and ["body", "trace", "lat_deg", 0] in locs(r)
    r = client.post("/v1/estimates", json={"trace": tr, "vehicle_id": "nope"})
    assert r.status_code == 404 and locs(r) == [["body", "vehicle_id"]]
    r = client.post("/v1/estimates", json={"trace": tr})
    assert r.status_code == 422 and "exactly one of vehicle and vehicle_id" in r.text
    r = client.post("/v1/estimates", content=b"x", headers={"content-type": "text/plain"})
    assert r.status_code == 415 and locs(r) == [["header", "content-type"]]
    r = client.post(
        "/v1/estimates", files={"file": ("trace.bin", b"abc")}, data={"vehicle_id": "v"}
    )
    assert r.status_code == 422 and locs(r) == [["body", "file"]]
    assert "cannot read the trace" in errors_of(r)[0]["msg"]
    r = client.post("/v1/estimates", files={"file": ("t.csv", b"1")}, data={"format": "kml"})
    assert r.status_code == 422 and locs(r) == [["body", "format"]]
    r = client.post("/v1/estimates", data={"vehicle": "{"}, files={"file": ("t.csv", b"a")})
    assert r.status_code == 422 and locs(r) == [["body", "vehicle"]]
    r = client.post("/v1/estimates", data={"vehicle_id": "x"}, files={"other": ("a.csv", b"1")})
    assert r.status_code == 422 and locs(r) == [["body", "file"]]


# --------------------------------------------------------------------------------------------
# routes
# --------------------------------------------------------------------------------------------
def _route(**extra) -> dict:
    return {"origin": "A", "destination": "F", **extra}


@pytest.mark.parametrize("objective", ["time", "energy"])
def test_route_inline_equals_stored_equals_library(client, objective):
    import planner

    net, veh = small_network(), vehicle()
    inline = client.post("/v1/routes", json=_route(network=net, vehicle=veh, objective=objective))
    assert inline.status_code == 200, inline.text
    assert client.put("/v1/networks/farm", json=net).status_code == 201
    assert client.put("/v1/vehicles/ute", json=veh).status_code == 201
    stored = client.post(
        "/v1/routes", json=_route(network_id="farm", vehicle_id="ute", objective=objective)
    )
    assert stored.status_code == 200
    direct = planner.plan(
        {"vehicle": veh, "origin": "A", "destination": "F", "objective": objective},
        planner.load_network(net),
    )
    assert inline.json() == stored.json() == json.loads(direct.model_dump_json())
    ans = stored.json()
    assert ans["feasible"] and ans["path"][0] == "A" and ans["path"][-1] == "F"


def test_route_battery_from_query_overrides_the_vehicles(client):
    client.put("/v1/networks/farm", json=small_network())
    client.put("/v1/vehicles/ute", json=vehicle())
    tight = {"capacity_wh": 500.0, "soc_initial": 0.3, "soc_min": 0.1, "soc_max": 1.0}
    own = client.post("/v1/routes", json=_route(network_id="farm", vehicle_id="ute")).json()
    r = client.post(
        "/v1/routes",
        json=_route(network_id="farm", vehicle_id="ute", battery=tight, objective="energy"),
    )
    ans = r.json()
    assert own["charging_stops"] == []
    assert ans["feasible"] and [s["node"] for s in ans["charging_stops"]] == ["B"]
    assert ans["soc_final"] * 500.0 >= 0.1 * 500.0 - 1e-6
    hopeless = {**tight, "soc_initial": 0.11, "soc_max": 0.12}
    r = client.post(
        "/v1/routes", json=_route(network_id="farm", vehicle_id="ute", battery=hopeless)
    )
    assert r.status_code == 200 and r.json()["feasible"] is False and r.json()["reason"]


def test_route_errors(client):
    net, veh = small_network(), vehicle()
    client.put("/v1/networks/farm", json=net)
    r = client.post("/v1/routes", json=_route(network_id="farm", vehicle=veh, origin="Q"))
    assert r.status_code == 422
    assert errors_of(r) == [
        {"loc": ["body", "origin"], "msg": "unknown node 'Q' in origin", "type": "UnknownNode"}
    ]
    r = client.post("/v1/routes", json=_route(network_id="farm", vehicle=veh, destination="Z"))
    assert r.status_code == 422 and locs(r) == [["body", "destination"]]
    no_ramp = dict(veh, Kt={k: v for k, v in veh["Kt"].items() if k != "ramp"})
    r = client.post("/v1/routes", json=_route(network_id="farm", vehicle=no_ramp))
    assert r.status_code == 422 and "'ramp' has no Kt" in errors_of(r)[0]["msg"]
    no_battery = {k: v for k, v in veh.items() if k != "battery"}
    r = client.post("/v1/routes", json=_route(network_id="farm", vehicle=no_battery))
    assert r.status_code == 422 and locs(r) == [["body", "battery"]]
    r = client.post("/v1/routes", json=_route(network_id="nope", vehicle=veh))
    assert r.status_code == 404 and locs(r) == [["body", "network_id"]]
    r = client.post("/v1/routes", json=_route(network_id="farm", vehicle_id="nope"))
    assert r.status_code == 404 and locs(r) == [["body", "vehicle_id"]]
    r = client.post("/v1/routes", json=_route(network=net, network_id="farm", vehicle=veh))
    assert r.status_code == 422 and "exactly one of network and network_id" in r.text
    r = client.post("/v1/routes", json=_route(network_id="farm", vehicle=veh, objective="fast"))
    assert r.status_code == 422 and locs(r) == [["body", "objective"]]
    r = client.post("/v1/routes", json=_route(network_id="farm", vehicle=veh, payload_kg=-1))
    assert r.status_code == 422 and locs(r) == [["body", "payload_kg"]]


def test_replaced_network_is_used_at_once(client):
    net, veh = small_network(), vehicle()
    client.put("/v1/networks/farm", json=net)
    query = _route(network_id="farm", vehicle=veh)
    before = client.post("/v1/routes", json=query).json()
    assert before["path"] == ["A", "D", "E", "F"]
    slow = dict(
        net, edges=[dict(e, speed_mps=1.0) if e["source"] == "D" else e for e in net["edges"]]
    )
    assert client.put("/v1/networks/farm", json=slow).status_code == 200
    after = client.post("/v1/routes", json=query).json()
    assert after["path"] != before["path"]
    client.delete("/v1/networks/farm")
    assert client.post("/v1/routes", json=query).status_code == 404


# --------------------------------------------------------------------------------------------
# estimates (success)
# --------------------------------------------------------------------------------------------
def _noise_free_run(n=300, speed_mps=5.0, dt=1.0):
    t = np.arange(n) * dt
    lat = -23.0 + np.degrees(speed_mps * t / 6371000.0)
    return {"time_s": t.tolist(), "lat_deg": lat.tolist(), "lon_deg": [120.0] * n}


def test_estimate_constant_speed_matches_closed_form(client):
    """Noise-free straight run: power is Eq. 3.2 at the geodesic speed plus the auxiliary load."""
    from pyproj import Geod

    tr = _noise_free_run()
    veh = one_terrain()
    r = client.post("/v1/estimates", json={"trace": tr, "vehicle": veh})
    assert r.status_code == 200, r.text
    out = r.json()
    dist = Geod(ellps="WGS84").inv(120.0, tr["lat_deg"][0], 120.0, tr["lat_deg"][-1])[2]
    v = dist / (tr["time_s"][-1] - tr["time_s"][0])
    f = veh["Kv"] * v * v + veh["Kt"]["haul_road"]
    p = veh["Km"] * f * f + f * v + veh["auxiliary_power_w"]
    np.testing.assert_allclose(out["distance_m"], dist, rtol=1e-6)
    series = out["series"]
    np.testing.assert_allclose(np.median(series["power_w"]), p, rtol=1e-5)
    # the average includes the end sample, where the queue sees the stop
    np.testing.assert_allclose(out["average_power_w"], p, rtol=5e-3)
    np.testing.assert_allclose(
        out["energy_wh"], out["average_power_w"] * out["duration_s"] / 3600, rtol=1e-9
    )
    assert out["points"] == 300 and out["Q"] >= 1 and out["noise_sigma_m"] >= 0
    assert len(series["time_s"]) == len(series["power_w"]) == len(series["speed_mps"])
    np.testing.assert_allclose(np.median(series["speed_mps"]), v, rtol=1e-6)


def test_estimate_json_equals_uploads_and_library(client):
    from energy_model.trace import Trace
    from energy_model.trip_energy import estimate_trip_energy
    from energy_model.vehicle import Vehicle

    tr = straight_trace(n=240, dt=1.0)
    veh = one_terrain()
    client.put("/v1/vehicles/ute", json=veh)
    js = client.post(
        "/v1/estimates", json={"trace": tr, "vehicle_id": "ute", "include_series": False}
    )
    assert js.status_code == 200, js.text
    model = Vehicle.model_validate(veh)
    lib = estimate_trip_energy(Trace(tr["time_s"], tr["lat_deg"], tr["lon_deg"]), model)
    np.testing.assert_allclose(js.json()["energy_wh"], lib.energy_wh, rtol=1e-12)
    assert js.json()["Q"] == lib.Q

    rows = "\n".join(
        f"{t!r},{a!r},{b!r}"
        for t, a, b in zip(tr["time_s"], tr["lat_deg"], tr["lon_deg"], strict=True)
    )
    csv = ("time_s,lat_deg,lon_deg\n" + rows + "\n").encode()
    up = client.post(
        "/v1/estimates",
        files={"file": ("drive.csv", csv, "text/csv")},
        data={"vehicle_id": "ute", "include_series": "false"},
    )
    assert up.status_code == 200, up.text
    np.testing.assert_allclose(up.json()["energy_wh"], js.json()["energy_wh"], rtol=1e-9)
    assert up.json()["series"] is None

    import datetime as dt

    t0 = dt.datetime(2024, 5, 1, 8, 0, 0, tzinfo=dt.timezone.utc)
    pts = "".join(
        f'<trkpt lat="{a!r}" lon="{b!r}"><time>'
        f"{(t0 + dt.timedelta(seconds=t)).strftime('%Y-%m-%dT%H:%M:%SZ')}</time></trkpt>"
        for t, a, b in zip(tr["time_s"], tr["lat_deg"], tr["lon_deg"], strict=True)
    )
    gpx = (
        '<?xml version="1.0"?><gpx version="1.1" creator="test" '
        'xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>' + pts + "</trkseg></trk></gpx>"
    ).encode()
    up = client.post(
        "/v1/estimates",
        files={"file": ("drive.gpx", gpx)},
        data={"vehicle": json.dumps(veh), "terrain": "haul_road", "Q": str(lib.Q)},
    )
    assert up.status_code == 200, up.text
    np.testing.assert_allclose(up.json()["energy_wh"], js.json()["energy_wh"], rtol=1e-6)


# --------------------------------------------------------------------------------------------
# observations
# --------------------------------------------------------------------------------------------
R_EARTH = 6371000.0


def line_network() -> dict:
    """Three geodetic nodes 500 m apart due north, both directions, and a charger."""
    nodes = [
        {"id": k, "lat_deg": -23.0 + np.degrees(i * 500.0 / R_EARTH), "lon_deg": 120.0}
        for i, k in enumerate("ABC")
    ]
    edges = []
    for a, b in (("A", "B"), ("B", "C")):
        for src, dst in ((a, b), (b, a)):
            edges.append({"source": src, "target": dst, "terrain": "haul_road", "speed_mps": 5.0})
    return {"nodes": nodes, "edges": edges, "chargers": []}


def line_drive(seed=0) -> dict:
    """A drive A -> C at 5 m/s, 1 Hz, 1 m noise, starting and ending beyond the end nodes."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 205.0)
    north = -10.0 + 5.0 * t + rng.normal(0, 1.0, t.size)
    east = rng.normal(0, 1.0, t.size)
    return {
        "time_s": t.tolist(),
        "lat_deg": (-23.0 + np.degrees(north / R_EARTH)).tolist(),
        "lon_deg": (120.0 + np.degrees(east / (R_EARTH * np.cos(np.radians(23.0))))).tolist(),
    }


def test_observations_update_the_next_route(client):
    import planner
    from energy_model.trace import Trace
    from planner.observations import ObservationStore, observations_from_trace

    net, veh = line_network(), one_terrain()
    client.put("/v1/networks/line", json=net)
    client.put("/v1/vehicles/ute", json=veh)
    query = {"network_id": "line", "vehicle_id": "ute", "origin": "A", "destination": "C"}
    before = client.post("/v1/routes", json=query).json()
    empty = client.get("/v1/networks/line/observations").json()
    assert empty["version"] == 0 and empty["records"] == []

    drives = [line_drive(seed) for seed in range(3)]
    r = client.post("/v1/networks/line/observations", json={"traces": drives, "vehicle_id": "ute"})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["traversals"] == 6 and out["edges_updated"] == 2 and out["version"] == 1
    records = client.get("/v1/networks/line/observations").json()["records"]
    assert {(x["source"], x["target"]) for x in records} == {("A", "B"), ("B", "C")}
    assert sum(x["count"] for x in records) == 6

    after = client.post("/v1/routes", json=query).json()
    assert after["path"] == before["path"] == ["A", "B", "C"]
    assert after["energy_wh"] != before["energy_wh"]
    # the same observations through the library give the same answer
    loaded = planner.load_network(net)
    obs = ObservationStore()
    for d in drives:
        obs.record_many(
            observations_from_trace(loaded, Trace(d["time_s"], d["lat_deg"], d["lon_deg"]), veh)
        )
    lib = planner.plan(
        {"vehicle": veh, "origin": "A", "destination": "C"}, loaded, observations=obs
    )
    np.testing.assert_allclose(after["energy_wh"], lib.energy_wh, rtol=1e-9)
    np.testing.assert_allclose(
        out["energy_wh"], sum(x["mean_energy_wh"] * x["count"] for x in records)
    )

    # deleting the network deletes its observations
    client.delete("/v1/networks/line")
    client.put("/v1/networks/line", json=net)
    assert client.get("/v1/networks/line/observations").json()["records"] == []


def test_observation_errors(client):
    client.put("/v1/networks/line", json=line_network())
    veh = one_terrain()
    r = client.post(
        "/v1/networks/none/observations", json={"traces": [line_drive()], "vehicle": veh}
    )
    assert r.status_code == 404 and locs(r) == [["path", "network_id"]]
    r = client.post("/v1/networks/line/observations", json={"traces": [], "vehicle": veh})
    assert r.status_code == 422 and locs(r) == [["body", "traces"]]
    short = {k: v[:3] for k, v in line_drive().items()}
    r = client.post(
        "/v1/networks/line/observations", json={"traces": [line_drive(), short], "vehicle": veh}
    )
    assert r.status_code == 422 and locs(r)[0][:3] == ["body", "traces", 1]
    assert client.get("/v1/networks/line/observations").json()["version"] == 0  # all or nothing


def test_oversized_route_request_is_413():
    """The body limit holds for a declared and for a streamed route request."""
    with TestClient(create_app(None, max_body_bytes=200)) as c:
        big = _route(network_id="n", vehicle_id="v", origin="A" * 300)

        def chunks():
            data = json.dumps(big).encode()
            yield data[:150]
            yield data[150:]

        r = c.post("/v1/routes", content=chunks(), headers={"content-type": "application/json"})
        assert r.status_code == 413 and errors_of(r)[0]["type"] == "too_large"
        r = c.post("/v1/routes", json=big)
        assert r.status_code == 413


def monitored_drives():
    """Three 1 Hz drives with speed swings and measured battery power of a known vehicle."""
    from energy_model.power import battery_power
    from energy_model.vehicle import Vehicle

    truth = Vehicle(
        Km=6.6e-4, Kv=0.8, Kt={"haul_road": 436.0}, mass_kg=2000.0, drivetrain_efficiency=0.9,
        regen_efficiency=0.6, auxiliary_power_w=400.0,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    drives = []
    for v0 in (4.0, 7.0, 10.0):
        t = np.arange(0.0, 300.0)
        v = v0 + 1.5 * np.sin(t / 20.0)
        north = np.cumsum(v)
        p = battery_power(truth, v, np.gradient(v, t), 0.0) + rng.normal(0, 50, t.size)
        drives.append(
            {
                "time_s": t.tolist(),
                "lat_deg": (-23.0 + np.degrees(north / R_EARTH)).tolist(),
                "lon_deg": [120.0] * t.size,
                "power_w": p.tolist(),
            }
        )
    return drives


def test_calibration_from_series_equals_library_and_stores(client):
    from energy_model.calibration import calibrate
    from energy_model.trace import Trace

    drives = monitored_drives()
    body = {
        "series": drives,
        "terrain": "haul_road",
        "vehicle": {"mass_kg": 2000.0, "drivetrain_efficiency": 0.9, "name": "ute"},
        "store_as": "ute-cal",
    }
    r = client.post("/v1/calibrations", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    traces = [
        Trace(d["time_s"], d["lat_deg"], d["lon_deg"], channels={"power_w": d["power_w"]})
        for d in drives
    ]
    lib = calibrate(traces, mass_kg=2000.0, speed_source="gnss")
    assert out["method"] == "series" and out["trials"] == 3
    np.testing.assert_allclose(out["Km"], lib.vehicle.Km, rtol=1e-9)
    np.testing.assert_allclose(out["Kt"]["haul_road"], lib.vehicle.kt(), rtol=1e-9)
    for name, value in lib.parameters.items():
        np.testing.assert_allclose(out["parameters"][name], value, rtol=1e-9)
        key = "Kt[haul_road]" if name == "Kt" else name
        lo, hi = out["confidence_intervals"][key]
        assert lo <= value <= hi
    assert "not identifiable" in out["identifiability"]["mass_kg"]
    stored = client.get("/v1/vehicles/ute-cal").json()["vehicle"]
    assert stored["Kt"] == {"haul_road": out["Kt"]["haul_road"]}
    np.testing.assert_allclose(stored["drivetrain_efficiency"], lib.vehicle.drivetrain_efficiency)
    np.testing.assert_allclose(stored["auxiliary_power_w"], lib.vehicle.auxiliary_power_w)


def test_bad_series_calibrations(client):
    drives = monitored_drives()
    r = client.post("/v1/calibrations", json={"series": drives})
    assert r.status_code == 422 and "series needs vehicle" in errors_of(r)[0]["msg"]
    no_power = [{k: v for k, v in d.items() if k != "power_w"} for d in drives]
    base = {"mass_kg": 2000.0, "drivetrain_efficiency": 0.9}
    r = client.post("/v1/calibrations", json={"series": no_power, "vehicle": base})
    assert r.status_code == 422 and "series[0] has no power_w" in errors_of(r)[0]["msg"]
    both = {"series": drives, "trials": calibration_request()["trials"], "vehicle": base}
    r = client.post("/v1/calibrations", json=both)
    assert r.status_code == 422 and "exactly one of trials and series" in errors_of(r)[0]["msg"]
