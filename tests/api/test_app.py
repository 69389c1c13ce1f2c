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
    assert all(p == "/healthz" or p.startswith("/v1/") for p in schema["paths"])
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
    r = client.post("/v1/estimates", files={"file": ("trace.bin", b"abc")})
    assert r.status_code == 422 and locs(r) == [["body", "format"]]
    r = client.post("/v1/estimates", data={"vehicle": "{"}, files={"file": ("t.csv", b"a")})
    assert r.status_code == 422 and locs(r) == [["body", "vehicle"]]
    r = client.post("/v1/estimates", data={"vehicle_id": "x"}, files={"other": ("a.csv", b"1")})
    assert r.status_code == 422 and locs(r) == [["body", "file"]]
