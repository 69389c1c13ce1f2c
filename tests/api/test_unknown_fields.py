"""Keys the API does not know are refused, naming them (a misspelt ``"charger"`` had silently
dropped a network's chargers, an upload ignored ``payload_kg``); and errors are located at the
request's own fields, never at one it does not have (a traced vehicle without a terrain's Kt
is named at ``vehicle_id`` / ``vehicle``, not at ``traces[0].vehicle.Kt``)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from api.app import create_app
from tests.api.test_app import errors_of, small_network, vehicle

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture
def client():
    with TestClient(create_app(None)) as c:
        assert c.put("/v1/vehicles/v", json=vehicle()).status_code == 201
        yield c


def assert_unknown(r, loc: list) -> None:
    assert r.status_code == 422, r.text
    errors = errors_of(r)
    assert [e["loc"] for e in errors] == [loc], errors
    assert errors[0]["type"] == "extra_forbidden"


def _with(path: tuple, key: str, value=None) -> dict:
    net = copy.deepcopy(small_network())
    target = net
    for part in path:
        target = target[part]
    target[key] = value
    return net


UNKNOWN_NETWORK_KEYS = [
    ((), "charger"),  # for chargers
    ((), "edge"),
    ((), "Nodes"),
    (("nodes", 2), "elevation"),  # for elevation_m
    (("nodes", 0), "lat"),
    (("edges", 3), "lenght_m"),
    (("edges", 0), "speed"),
    (("chargers", 0), "power_kw"),
]


@pytest.mark.parametrize(("path", "key"), UNKNOWN_NETWORK_KEYS)
def test_network_put_refuses_unknown_keys(client, path, key):
    r = client.put("/v1/networks/n", json=_with(path, key, 1.0))
    assert_unknown(r, ["body", *path, key])
    assert "Extra inputs are not permitted" in errors_of(r)[0]["msg"]
    assert client.get("/v1/networks/n").status_code == 404


@pytest.mark.parametrize(("path", "key"), UNKNOWN_NETWORK_KEYS)
def test_inline_network_refuses_unknown_keys(client, path, key):
    body = {"network": _with(path, key, 1.0), "vehicle_id": "v", "origin": "A", "destination": "F"}
    assert_unknown(client.post("/v1/routes", json=body), ["body", "network", *path, key])


def test_misspelt_chargers_are_not_dropped(client):
    net = small_network()
    net["charger"] = net.pop("chargers")
    r = client.put("/v1/networks/n", json=net)
    assert_unknown(r, ["body", "charger"])


def test_the_documented_optional_network_keys_are_kept(client):
    net = {**small_network(), "name": "test grid", "vehicle": vehicle()}
    assert client.put("/v1/networks/named", json=net).status_code == 201
    stored = client.get("/v1/networks/named").json()["network"]
    assert stored["name"] == "test grid" and stored["vehicle"]["Kt"] == vehicle()["Kt"]
    bundled = json.loads((EXAMPLES / "farm_geodetic.json").read_text())  # with a name
    assert client.put("/v1/networks/bundled", json=bundled).status_code == 201


# --------------------------------------------------------------------------------------------
# upload form
# --------------------------------------------------------------------------------------------
CSV = "time_s,lat_deg,lon_deg\n" + "".join(
    f"{t},{-23.0 + 4.5e-5 * t:.7f},120.0\n" for t in range(40)
)


@pytest.mark.parametrize(
    "fields",
    [
        {"payload_kg": "3000"},
        {"payload_kg": "NaN"},
        {"vehicleid": "v"},
        {"q": "5"},
        {"Q": "5", "speed": "3"},
    ],
)
def test_upload_refuses_unknown_form_fields(client, fields):
    files = {"file": ("drive.csv", CSV.encode())}
    data = {"vehicle_id": "v", "terrain": "haul_road", **fields}
    r = client.post("/v1/estimates", files=files, data=data)
    unknown = sorted(set(fields) - {"Q"})
    assert_unknown(r, ["body", unknown[0]])
    msg = errors_of(r)[0]["msg"]
    assert all(repr(k) in msg for k in unknown) and "unknown form field" in msg


def test_upload_without_file_names_the_unknown_fields_too(client):
    r = client.post("/v1/estimates", data={"vehicle_id": "v"}, files={"trace": ("a.csv", b"1")})
    assert r.status_code == 422
    (err,) = errors_of(r)
    assert err["loc"] == ["body", "file"] and "'trace'" in err["msg"]


def test_upload_with_known_fields_only_answers(client):
    files = {"file": ("drive.csv", CSV.encode())}
    data = {"vehicle_id": "v", "terrain": "haul_road", "format": "csv", "include_series": "false"}
    r = client.post("/v1/estimates", files=files, data=data)
    assert r.status_code == 200, r.text


# --------------------------------------------------------------------------------------------
# observations: a vehicle without the Kt of a terrain its traces drive on
# --------------------------------------------------------------------------------------------
@pytest.fixture
def farm(client):
    net = json.loads((EXAMPLES / "farm_geodetic.json").read_text())
    assert client.put("/v1/networks/farm_geo", json=net).status_code == 201
    partial = json.loads((EXAMPLES / "tractor.json").read_text())
    partial["Kt"] = {k: partial["Kt"][k] for k in ("yard", "farm_track")}
    assert client.put("/v1/vehicles/partial", json=partial).status_code == 201
    return client, partial, json.loads((EXAMPLES / "traversals.json").read_text())


@pytest.mark.parametrize("stored", [True, False])
def test_observations_name_the_vehicle_field_the_terrain_and_the_edge(farm, stored):
    client, partial, body = farm
    del body["vehicle_id"]
    body.update({"vehicle_id": "partial"} if stored else {"vehicle": partial})
    r = client.post("/v1/networks/farm_geo/observations", json=body)
    assert r.status_code == 422, r.text
    (err,) = errors_of(r)
    assert err["loc"] == (["body", "vehicle_id"] if stored else ["body", "vehicle"])
    assert err["type"] == "UnknownTerrain"
    msg = err["msg"]
    assert ("stored vehicle 'partial'" in msg) == stored
    assert "terrain 'paddock'" in msg and "traces[0]" in msg
    assert "edge 'home_paddock' -> 'track_s1'" in msg  # the paddock edge the drive starts on
    assert "vehicle.Kt has: farm_track, yard" in msg
    assert client.get("/v1/networks/farm_geo/observations").json()["version"] == 0


def test_a_vehicle_lacking_only_terrains_not_driven_observes(farm):
    client, partial, body = farm
    partial["Kt"] = json.loads((EXAMPLES / "tractor.json").read_text())["Kt"]
    del partial["Kt"]["yard"]  # the drives stay on the track and the paddocks
    del body["vehicle_id"]
    r = client.post("/v1/networks/farm_geo/observations", json={**body, "vehicle": partial})
    assert r.status_code == 200, r.text
    assert r.json()["edges_updated"] == 7
