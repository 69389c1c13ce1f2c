"""The service answers truthfully or refuses clearly: non-finite and extreme numbers anywhere
in a request, stored documents an older version accepted, answers that cannot be trusted,
wrong media types, methods, and uploads over their decompressed-size and row limits."""

from __future__ import annotations

import gzip
import io
import json
from importlib.metadata import version

import numpy as np
import pytest
from fastapi.testclient import TestClient

from api.app import create_app
from api.core.errors import TooLarge
from api.services.planning import checked_answer
from api.services.traces import CHUNK_BYTES, read_upload_bytes
from energy_model.vehicle import Battery
from planner.models import Answer
from tests.api.test_app import errors_of, one_terrain, small_network, straight_trace, vehicle

BAD = "__BAD__"
LITERALS = ["NaN", "Infinity", "-Infinity", "1e308", "-1e308"]


@pytest.fixture
def client(tmp_path):
    with TestClient(create_app(str(tmp_path / "db.sqlite"))) as c:
        yield c


def _send(client, method: str, url: str, body: dict, literal: str):
    text = json.dumps(body).replace(f'"{BAD}"', literal)
    return client.request(method, url, content=text, headers={"content-type": "application/json"})


def _route_body(**kw) -> dict:
    return {
        "network": small_network(),
        "vehicle": vehicle(),
        "origin": "A",
        "destination": "F",
        **kw,
    }


def _set(doc, path, value=BAD):
    for part in path[:-1]:
        doc = doc[part]
    doc[path[-1]] = value


# where a bad number goes in a route request, and the loc the 422 must name
ROUTE_FIELDS = [
    ("vehicle", "Kt", "haul_road"),
    ("vehicle", "Km"),
    ("vehicle", "Kv"),
    ("vehicle", "mass_kg"),
    ("vehicle", "auxiliary_power_w"),
    ("vehicle", "cruise_speed_mps"),
    ("vehicle", "battery", "capacity_wh"),
    ("vehicle", "battery", "soc_initial"),
    ("network", "nodes", 1, "x_m"),
    ("network", "nodes", 1, "elevation_m"),
    ("network", "edges", 0, "length_m"),
    ("network", "edges", 0, "speed_mps"),
    ("network", "chargers", 0, "power_w"),
    ("payload_kg",),
]


# finite but without a physical upper bound in planner.models (coordinates, edge length and
# speed): NaN and infinities only there
UNBOUNDED = ("x_m", "elevation_m", "length_m", "speed_mps")
ROUTE_CASES = [
    pytest.param(path, literal, id=f"{'.'.join(map(str, path))}={literal}")
    for path in ROUTE_FIELDS
    for literal in LITERALS
    if not (path[-1] in UNBOUNDED and literal.endswith("e308"))
]


@pytest.mark.parametrize("path,literal", ROUTE_CASES)
def test_non_finite_or_huge_numbers_in_a_route_are_422_at_the_field(client, path, literal):
    body = _route_body()
    _set(body, path)
    r = _send(client, "POST", "/v1/routes", body, literal)
    assert r.status_code == 422, r.text
    assert errors_of(r)[0]["loc"] == ["body", *path], r.text


@pytest.mark.parametrize("literal", LITERALS)
def test_non_finite_curve_power_is_refused_on_put(client, literal):
    net = small_network()
    net["chargers"][0]["curve"] = [[0.0, 50000.0], [0.8, BAD], [1.0, 10000.0]]
    r = _send(client, "PUT", "/v1/networks/n", net, literal)
    assert r.status_code == 422, r.text
    err = errors_of(r)[0]
    assert err["loc"][:3] == ["body", "chargers", 0]
    assert "curve" in err["loc"] or "curve" in err["msg"]


@pytest.mark.parametrize("literal", LITERALS)
@pytest.mark.parametrize("field", ["time_s", "lat_deg", "lon_deg", "elevation_m", "power_w"])
def test_non_finite_trace_values_are_422(client, field, literal):
    trace = straight_trace(50)
    trace[field] = trace.get(field, [0.0] * 50)
    trace[field][10] = BAD
    body = {"trace": trace, "vehicle": one_terrain()}
    r = _send(client, "POST", "/v1/estimates", body, literal)
    assert r.status_code == 422, r.text
    assert errors_of(r)[0]["loc"][:3] == ["body", "trace", field], r.text


def test_long_strings_and_many_terrains_are_refused(client):
    net = small_network()
    net["nodes"][0]["id"] = "A" * 100_000
    assert client.put("/v1/networks/n", json=net).status_code == 422
    v = vehicle()
    v["name"] = "x" * 100_000
    assert client.put("/v1/vehicles/v", json=v).status_code == 422
    v = vehicle()
    v["Kt"].update({f"t{i}": 1.0 for i in range(5000)})
    r = client.put("/v1/vehicles/v", json=v)
    assert r.status_code == 422 and errors_of(r)[0]["loc"] == ["body", "Kt"]
    r = client.post("/v1/routes", json=_route_body(origin="A" * 100_000))
    assert r.status_code == 422 and errors_of(r)[0]["loc"] == ["body", "origin"]


# --------------------------------------------------------------------------------------------
# stored documents an older version accepted (NaN stored as null)
# --------------------------------------------------------------------------------------------
def _store_raw(client, kind: str, doc_id: str, body: dict, summary=None) -> None:
    client.app.state.repository.store.put(kind, doc_id, json.dumps(body), summary=summary or {})


def test_an_invalid_stored_vehicle_never_makes_a_500(tmp_path):
    db = str(tmp_path / "db.sqlite")
    bad = vehicle()
    bad["Kt"]["haul_road"] = None
    for _ in range(2):  # and after a restart
        with TestClient(create_app(db)) as c:
            assert c.put("/v1/vehicles/good", json=vehicle()).status_code in (200, 201)
            _store_raw(c, "vehicle", "old", bad)
            page = c.get("/v1/vehicles")
            assert page.status_code == 200, page.text
            items = {i["id"]: i for i in page.json()["items"]}
            assert items["good"]["vehicle"]["Kt"]["haul_road"] == 436.0
            assert items["old"]["vehicle"] is None
            assert "Kt.haul_road" in items["old"]["problem"]
            r = c.get("/v1/vehicles/old")
            assert r.status_code == 422 and errors_of(r)[0]["loc"] == ["path", "vehicle_id"]
            assert "Kt.haul_road" in errors_of(r)[0]["msg"]
            body = {"network": small_network(), "vehicle_id": "old", "origin": "A"}
            r = c.post("/v1/routes", json={**body, "destination": "F"})
            assert r.status_code == 422, r.text
            assert errors_of(r)[0]["loc"] == ["body", "vehicle_id"]
            est = {"trace": straight_trace(50), "vehicle_id": "old", "terrain": "haul_road"}
            r = c.post("/v1/estimates", json=est)
            assert r.status_code == 422 and errors_of(r)[0]["loc"] == ["body", "vehicle_id"]


def test_an_invalid_stored_network_is_422_at_network_id(client):
    assert client.put("/v1/vehicles/v", json=vehicle()).status_code == 201
    net = small_network()
    net["chargers"][0]["curve"] = [[0.0, 50000.0], [0.8, None], [1.0, 10000.0]]
    _store_raw(client, "network", "old", net, {"nodes": 6, "edges": 14, "chargers": 1})
    assert client.get("/v1/networks").status_code == 200
    r = client.get("/v1/networks/old")
    assert r.status_code == 422 and errors_of(r)[0]["loc"] == ["path", "network_id"]
    body = {"network_id": "old", "vehicle_id": "v", "origin": "A", "destination": "F"}
    r = client.post("/v1/routes", json=body)
    assert r.status_code == 422, r.text
    assert errors_of(r)[0]["loc"] == ["body", "network_id"]
    assert "chargers[0].curve" in errors_of(r)[0]["msg"]


def test_a_stored_network_error_names_the_id_and_the_edge(client):
    assert client.put("/v1/networks/farm", json=small_network()).status_code == 201
    v = vehicle()
    del v["Kt"]["paddock"]
    assert client.put("/v1/vehicles/v", json=v).status_code == 201
    body = {"network_id": "farm", "vehicle_id": "v", "origin": "A", "destination": "F"}
    r = client.post("/v1/routes", json=body)
    assert r.status_code == 422
    (err,) = errors_of(r)
    assert err["loc"] == ["body", "network_id"]
    assert "'farm'" in err["msg"] and "edges[" in err["msg"] and "paddock" in err["msg"]
    inline = {**body, "network": small_network()}
    del inline["network_id"]
    r = client.post("/v1/routes", json=inline)
    assert errors_of(r)[0]["loc"][:3] == ["body", "network", "edges"]


# --------------------------------------------------------------------------------------------
# an answer that cannot be trusted is refused
# --------------------------------------------------------------------------------------------
BATTERY = Battery(capacity_wh=1000.0, soc_initial=0.8, soc_min=0.1, soc_max=1.0)


def _answer(**kw) -> Answer:
    good = dict(
        feasible=True,
        path=["A", "B"],
        energy_wh=100.0,
        drive_time_s=10.0,
        charge_time_s=0.0,
        total_time_s=10.0,
        soc_final=0.7,
        reason="time-optimal (exact)",
    )
    return Answer(**{**good, **kw})


@pytest.mark.parametrize(
    "change",
    [
        {"energy_wh": float("nan")},
        {"energy_wh": None},
        {"soc_final": None},
        {"soc_final": float("inf")},
        {"total_time_s": float("inf")},
        {"drive_time_s": -1.0},
        {"soc_final": 0.1 - 1e-6},
        {"soc_final": 1.5},
    ],
    ids=repr,
)
def test_an_answer_that_cannot_be_trusted_is_refused(change):
    with pytest.raises(Exception) as info:
        checked_answer(_answer(**change), BATTERY)
    assert getattr(info.value, "status_code", None) == 422
    assert info.value.detail[0]["type"] == "numeric_failure"


def test_a_good_answer_passes_unchanged():
    a = _answer()
    assert checked_answer(a, BATTERY).model_dump() == a.model_dump()
    infeasible = Answer(feasible=False, reason="unreachable", unreachable=True)
    assert checked_answer(infeasible, BATTERY).feasible is False


def test_every_route_answer_is_finite_and_obeys_the_reserve(client):
    for soc in (0.12, 0.3, 0.8):
        v = vehicle()
        v["battery"]["soc_initial"] = soc
        r = client.post("/v1/routes", json=_route_body(vehicle=v))
        assert r.status_code == 200
        a = r.json()
        if a["feasible"]:
            assert a["soc_final"] >= v["battery"]["soc_min"] - 1e-9
            assert all(isinstance(a[k], float) for k in ("energy_wh", "total_time_s"))


# --------------------------------------------------------------------------------------------
# media types, methods, version
# --------------------------------------------------------------------------------------------
JSON_OPERATIONS = [
    ("PUT", "/v1/vehicles/v", vehicle),
    ("PUT", "/v1/networks/n", small_network),
    ("POST", "/v1/routes", _route_body),
    ("POST", "/v1/calibrations", lambda: {"trials": []}),
    ("POST", "/v1/networks/n/observations", lambda: {"traces": []}),
]


@pytest.mark.parametrize("ctype", ["text/plain", "application/x-www-form-urlencoded", "text/csv"])
@pytest.mark.parametrize("method,url,body", JSON_OPERATIONS, ids=lambda x: str(x)[:24])
def test_a_body_that_is_not_json_is_415(client, method, url, body, ctype):
    r = client.request(method, url, content=json.dumps(body()), headers={"content-type": ctype})
    assert r.status_code == 415, r.text
    assert errors_of(r)[0]["loc"] == ["header", "content-type"]
    ok = client.request(
        method, url, content=json.dumps(body()), headers={"content-type": "application/json"}
    )
    assert ok.status_code != 415


@pytest.mark.parametrize("encoding", ["gzip", "deflate", "br"])
@pytest.mark.parametrize(
    "method,url,body",
    [*JSON_OPERATIONS, ("POST", "/v1/estimates", lambda: {"trace": {}})],
    ids=lambda x: str(x)[:24],
)
def test_a_compressed_body_is_415_naming_the_encoding(client, method, url, body, encoding):
    import gzip

    raw = gzip.compress(json.dumps(body()).encode())
    headers = {"content-type": "application/json", "content-encoding": encoding}
    r = client.request(method, url, content=raw, headers=headers)
    assert r.status_code == 415, r.text
    err = errors_of(r)[0]
    assert err["loc"] == ["header", "content-encoding"]
    assert repr(encoding) in err["msg"]
    # identity is no encoding at all
    headers["content-encoding"] = "identity"
    ok = client.request(method, url, content=json.dumps(body()), headers=headers)
    assert ok.status_code != 415


@pytest.mark.parametrize(
    "url,methods",
    [
        ("/v1/vehicles/v", {"GET", "HEAD", "PUT", "DELETE", "OPTIONS"}),
        ("/v1/networks", {"GET", "HEAD", "OPTIONS"}),
        ("/v1/networks/n/observations", {"GET", "HEAD", "POST", "OPTIONS"}),
        ("/v1/routes", {"POST", "OPTIONS"}),
        ("/healthz", {"GET", "HEAD", "OPTIONS"}),
    ],
)
def test_options_and_405_list_every_method_of_the_path(client, url, methods):
    r = client.options(url)
    assert r.status_code == 204
    assert set(r.headers["allow"].split(", ")) == methods
    r = client.patch(url, json={})
    assert r.status_code == 405
    assert set(r.headers["allow"].split(", ")) == methods


def test_healthz_reports_the_package_version(client):
    body = client.get("/healthz").json()
    assert body["version"] == version("evplan")
    assert client.get("/openapi.json").json()["info"]["version"] == version("evplan")


def test_readyz_is_503_until_warm_then_200(tmp_path):
    app = create_app(None)
    assert TestClient(app).get("/readyz").status_code == 503  # lifespan not started
    with TestClient(app) as c:
        assert app.state.readiness.wait(600)
        r = c.get("/readyz")
        assert r.status_code == 200 and r.json()["ready"] is True
        assert r.json()["warm_up_s"] >= 0


# --------------------------------------------------------------------------------------------
# uploads: decompressed bytes and rows counted while reading
# --------------------------------------------------------------------------------------------
class CountingReader(io.BytesIO):
    """A file object that counts the bytes read from it."""

    def __init__(self, data: bytes):
        super().__init__(data)
        self.bytes_read = 0

    def read(self, n=-1):
        out = super().read(n)
        self.bytes_read += len(out)
        return out


def _csv(rows: int) -> bytes:
    lines = ["time_s,lat_deg,lon_deg"]
    lines += [f"{k * 0.2:.1f},{-23 + 1e-6 * k:.7f},120.0" for k in range(rows)]
    return ("\n".join(lines) + "\n").encode()


def _decompressed(exc) -> int:
    return int(exc.detail[0]["msg"].split("stopped after ")[1].split()[0])


@pytest.mark.parametrize("levels", [1, 2])
def test_a_gzip_bomb_stops_at_the_decompressed_cap(levels):
    data = bytes(64 * 1024 * 1024)  # 64 MiB of zeros, 1000:1 (and nested: gzip of gzip)
    for _ in range(levels):
        data = gzip.compress(data, compresslevel=9)
    cap = 1024 * 1024
    with pytest.raises(TooLarge) as info:
        read_upload_bytes(CountingReader(data), max_bytes=cap, max_points=10**9)
    assert "after decompression" in info.value.detail[0]["msg"]
    assert cap < _decompressed(info.value) <= cap + CHUNK_BYTES


def test_reading_a_compressed_upload_stops_at_the_cap():
    text = np.random.default_rng(0).bytes(4 * 1024 * 1024).hex().encode()  # 8 MiB, 2:1
    data = gzip.compress(text)
    stream = CountingReader(data)
    cap = 1024 * 1024
    with pytest.raises(TooLarge) as info:
        read_upload_bytes(stream, max_bytes=cap, max_points=10**9)
    assert cap < _decompressed(info.value) <= cap + CHUNK_BYTES
    assert stream.bytes_read < len(data) / 2  # the rest of the file was never read


@pytest.mark.parametrize("compress", [False, True])
def test_the_row_cap_is_enforced_while_reading(compress):
    data = _csv(200_000)
    if compress:
        data = gzip.compress(data)
    stream = CountingReader(data)
    with pytest.raises(TooLarge) as info:
        read_upload_bytes(stream, max_bytes=10**9, max_points=1000)
    assert "more than 1000 rows" in info.value.detail[0]["msg"]
    assert stream.bytes_read <= 2 * CHUNK_BYTES < len(data)


def test_a_trace_within_the_limits_reads_whole():
    data = _csv(500)
    assert read_upload_bytes(io.BytesIO(gzip.compress(data)), 10**6, 1000) == data
    assert read_upload_bytes(io.BytesIO(data), 10**6, 1000) == data
    with pytest.raises(TooLarge):
        read_upload_bytes(io.BytesIO(data), 10**6, 499)


def test_a_gzip_bomb_upload_is_413_over_http(tmp_path):
    bomb = gzip.compress(bytes(32 * 1024 * 1024), compresslevel=9)
    with TestClient(create_app(None, max_upload_bytes=1024 * 1024)) as c:
        files = {"file": ("drive.csv.gz", bomb, "application/gzip")}
        data = {"vehicle": json.dumps(one_terrain())}
        r = c.post("/v1/estimates", files=files, data=data)
        assert r.status_code == 413, r.text
        assert errors_of(r)[0]["loc"] == ["body", "file"]
        many = gzip.compress(_csv(50_000))
        r = TestClient(create_app(None, max_trace_points=1000)).post(
            "/v1/estimates", files={"file": ("d.csv.gz", many)}, data=data
        )
        assert r.status_code == 413 and "more than 1000 rows" in r.text
        assert c.get("/healthz").status_code == 200


# --------------------------------------------------------------------------------------------
# short traces: one clear error naming the minimum
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [3, 4, 5, 8, 11])
def test_a_short_trace_gets_one_error_naming_the_minimum(client, n):
    body = {"trace": straight_trace(n, dt=1.0), "vehicle": one_terrain()}
    r = client.post("/v1/estimates", json=body)
    assert r.status_code == 422, r.text
    (err,) = errors_of(r)
    assert "at least 12" in err["msg"] and "max_window" not in err["msg"], err["msg"]


def test_twelve_samples_are_enough(client):
    body = {"trace": straight_trace(12, dt=1.0), "vehicle": one_terrain()}
    r = client.post("/v1/estimates", json=body)
    assert r.status_code == 200, r.text
    assert np.isfinite(r.json()["energy_wh"])
