"""Conditional requests (ETag / If-Match / If-None-Match) on stored documents, and series
calibrations with the vehicle's own speed channel (``speed_source``)."""

from __future__ import annotations

import json
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose

from api.app import create_app
from api.core.store import Store, VersionConflict
from tests.api.test_app import (
    API_KEY,
    R_EARTH,
    calibration_request,
    errors_of,
    line_drive,
    line_network,
    small_network,
    straight_trace,
    vehicle,
)

PATHS = {"vehicles": vehicle, "networks": small_network}


@pytest.fixture
def client():
    with TestClient(create_app(None)) as c:
        yield c


def _body(kind: str, tag: str = "") -> dict:
    """A valid document of the collection, told apart by ``tag``."""
    doc = PATHS[kind]()
    if kind == "vehicles":
        doc["name"] = f"vehicle {tag}"
    else:
        doc["chargers"][0]["power_w"] = 50000.0 + len(tag)
        doc["nodes"][0]["elevation_m"] = float(len(tag))
    return doc


def _stored(c, kind: str, doc_id: str):
    r = c.get(f"/v1/{kind}/{doc_id}")
    return r.json()["vehicle" if kind == "vehicles" else "network"] if r.status_code == 200 else r


def _precondition_error(r, header: str) -> str:
    assert r.status_code == 412, r.text
    (err,) = errors_of(r)
    assert err["loc"] == ["header", header] and err["type"] == "precondition_failed", err
    return err["msg"]


# --------------------------------------------------------------------------------------------
# ETag
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", list(PATHS))
def test_etag_is_the_version_on_get_and_put(client, kind):
    url = f"/v1/{kind}/d1"
    r = client.put(url, json=_body(kind, "a"))
    assert r.status_code == 201 and r.headers["etag"] == '"1"' and r.json()["version"] == 1
    r = client.get(url)
    assert r.status_code == 200 and r.headers["etag"] == '"1"' and r.json()["version"] == 1
    r = client.put(url, json=_body(kind, "b"))
    assert r.status_code == 200 and r.headers["etag"] == '"2"' and r.json()["version"] == 2
    r = client.get(url)
    assert r.headers["etag"] == f'"{r.json()["version"]}"' == '"2"'
    assert client.get(f"/v1/{kind}/absent").status_code == 404


# --------------------------------------------------------------------------------------------
# If-Match / If-None-Match on PUT
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", list(PATHS))
def test_put_if_match(client, kind):
    url = f"/v1/{kind}/d1"
    assert client.put(url, json=_body(kind, "v1")).status_code == 201
    r = client.put(url, json=_body(kind, "v2"), headers={"If-Match": '"1"'})
    assert r.status_code == 200 and r.headers["etag"] == '"2"'
    # a stale version: 412 naming the header and both versions, nothing written
    r = client.put(url, json=_body(kind, "stale"), headers={"If-Match": '"1"'})
    msg = _precondition_error(r, "if-match")
    assert 'If-Match: "1"' in msg and "version 2" in msg and 'ETag "2"' in msg, msg
    assert r.headers["etag"] == '"2"'
    assert _stored(client, kind, "d1") == _stored_expected(client, kind, "v2")
    assert client.get(url).headers["etag"] == '"2"'
    # one of several tags matches; * needs existence only
    r = client.put(url, json=_body(kind, "v3"), headers={"If-Match": '"7", "2"'})
    assert r.status_code == 200 and r.json()["version"] == 3
    r = client.put(url, json=_body(kind, "v4"), headers={"If-Match": "*"})
    assert r.status_code == 200 and r.json()["version"] == 4
    # a weak tag never matches If-Match (strong comparison)
    r = client.put(url, json=_body(kind, "weak"), headers={"If-Match": 'W/"4"'})
    assert "weak W/ tag never matches" in _precondition_error(r, "if-match")
    # absent document: 412 with any If-Match, nothing created
    for value in ('"1"', "*"):
        r = client.put(f"/v1/{kind}/new", json=_body(kind), headers={"If-Match": value})
        msg = _precondition_error(r, "if-match")
        assert "no " in msg and "'new' exists" in msg and f"If-Match: {value}" in msg, msg
        assert "etag" not in r.headers
    assert client.get(f"/v1/{kind}/new").status_code == 404


def _stored_expected(c, kind, tag):
    """What the store holds after writing ``_body(kind, tag)`` (via a scratch id)."""
    assert c.put(f"/v1/{kind}/scratch", json=_body(kind, tag)).status_code in (200, 201)
    return _stored(c, kind, "scratch")


@pytest.mark.parametrize("kind", list(PATHS))
def test_put_if_none_match(client, kind):
    url = f"/v1/{kind}/d1"
    r = client.put(url, json=_body(kind, "first"), headers={"If-None-Match": "*"})
    assert r.status_code == 201 and r.headers["etag"] == '"1"'
    r = client.put(url, json=_body(kind, "second"), headers={"If-None-Match": "*"})
    msg = _precondition_error(r, "if-none-match")
    assert "If-None-Match: *" in msg and "version 1" in msg, msg
    assert client.get(url).json()["version"] == 1
    assert _stored(client, kind, "d1") == _stored_expected(client, kind, "first")
    # entity tags: the stored version must not be among them (weak comparison)
    r = client.put(url, json=_body(kind, "x"), headers={"If-None-Match": 'W/"1"'})
    assert "version 1" in _precondition_error(r, "if-none-match")
    r = client.put(url, json=_body(kind, "y"), headers={"If-None-Match": '"5"'})
    assert r.status_code == 200 and r.json()["version"] == 2
    # both headers: If-Match is checked first, then If-None-Match
    both = {"If-Match": '"2"', "If-None-Match": "*"}
    r = client.put(url, json=_body(kind, "z"), headers=both)
    _precondition_error(r, "if-none-match")
    r = client.put(url, json=_body(kind, "z"), headers={**both, "If-Match": '"1"'})
    _precondition_error(r, "if-match")


@pytest.mark.parametrize("kind", list(PATHS))
@pytest.mark.parametrize(
    "value", ["3", "abc", '"1', '"a b"', '*, "1"', "", "W/3", '"1" "2"', '"1";']
)
def test_malformed_conditions_are_422_naming_the_header(client, kind, value):
    url = f"/v1/{kind}/d1"
    assert client.put(url, json=_body(kind)).status_code == 201
    for method, header in (("PUT", "If-Match"), ("PUT", "If-None-Match"), ("DELETE", "If-Match")):
        body = _body(kind) if method == "PUT" else None
        r = client.request(method, url, json=body, headers={header: value})
        assert r.status_code == 422, (method, header, value, r.text)
        (err,) = errors_of(r)
        assert err["loc"] == ["header", header.lower()] and header in err["msg"], err
    r = client.get(url, headers={"If-None-Match": value})
    assert r.status_code == 422 and errors_of(r)[0]["loc"] == ["header", "if-none-match"]
    assert client.get(url).json()["version"] == 1  # nothing was written or deleted


def test_a_bare_version_gets_a_hint(client):
    client.put("/v1/vehicles/v", json=vehicle())
    r = client.put("/v1/vehicles/v", json=vehicle(), headers={"If-Match": "1"})
    assert r.status_code == 422 and 'such as "1"' in errors_of(r)[0]["msg"]


# --------------------------------------------------------------------------------------------
# GET with If-None-Match
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", list(PATHS))
def test_get_if_none_match_is_304(client, kind):
    url = f"/v1/{kind}/d1"
    client.put(url, json=_body(kind))
    for value in ('"1"', 'W/"1"', "*", '"9", "1"'):
        r = client.get(url, headers={"If-None-Match": value})
        assert r.status_code == 304 and r.content == b"" and r.headers["etag"] == '"1"', value
    r = client.get(url, headers={"If-None-Match": '"2"'})
    assert r.status_code == 200 and r.json()["version"] == 1
    assert client.get(f"/v1/{kind}/absent", headers={"If-None-Match": "*"}).status_code == 404


# --------------------------------------------------------------------------------------------
# DELETE with If-Match
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", list(PATHS))
def test_delete_if_match(client, kind):
    url = f"/v1/{kind}/d1"
    client.put(url, json=_body(kind))
    client.put(url, json=_body(kind, "2"))
    r = client.delete(url, headers={"If-Match": '"1"'})
    msg = _precondition_error(r, "if-match")
    assert 'If-Match: "1"' in msg and "version 2" in msg
    assert client.get(url).status_code == 200
    r = client.delete(url, headers={"If-Match": '"2"'})
    assert r.status_code == 200 and r.json() == {"id": "d1", "deleted": True}
    assert client.get(url).status_code == 404
    # absent: 412 under a precondition (it does not hold), 404 without one
    for value in ('"2"', "*"):
        r = client.delete(url, headers={"If-Match": value})
        assert "'d1' exists" in _precondition_error(r, "if-match")
    assert client.delete(url).status_code == 404
    client.put(url, json=_body(kind))
    assert client.delete(url, headers={"If-Match": "*"}).status_code == 200


def test_network_delete_removes_observations_in_the_same_transaction(client):
    client.put("/v1/networks/line", json=line_network())
    r = client.post(
        "/v1/networks/line/observations", json={"traces": [line_drive()], "vehicle": vehicle()}
    )
    assert r.status_code == 200 and r.json()["traversals"] > 0 and r.json()["version"] == 1
    # observations are their own record: the network's ETag does not move
    assert client.get("/v1/networks/line").headers["etag"] == '"1"'
    store = client.app.state.repository.store
    r = client.delete("/v1/networks/line", headers={"If-Match": '"2"'})
    _precondition_error(r, "if-match")
    assert store.get("observations", "line") is not None
    r = client.delete("/v1/networks/line", headers={"If-Match": '"1"'})
    assert r.status_code == 200
    assert store.get("observations", "line") is None and store.get("network", "line") is None
    assert client.get("/v1/networks/line/observations").status_code == 404


def test_observations_still_merge_after_conditional_writes(client):
    client.put("/v1/networks/line", json=line_network(), headers={"If-None-Match": "*"})
    client.put("/v1/networks/line", json=line_network(), headers={"If-Match": '"1"'})
    body = {"traces": [line_drive(0)], "vehicle": vehicle()}
    first = client.post("/v1/networks/line/observations", json=body).json()
    second = client.post("/v1/networks/line/observations", json=body).json()
    assert second["version"] == first["version"] + 1 == 2
    records = client.get("/v1/networks/line/observations").json()["records"]
    assert records and all(rec["count"] == 2 for rec in records), records
    assert client.get("/v1/networks/line").headers["etag"] == '"2"'


def test_conditions_come_after_the_api_key(tmp_path):
    with TestClient(create_app(str(tmp_path / "db.sqlite"), api_key=API_KEY)) as c:
        key = {"X-API-Key": API_KEY}
        assert c.put("/v1/vehicles/v", json=vehicle(), headers=key).status_code == 201
        r = c.put("/v1/vehicles/v", json=vehicle(), headers={"If-Match": '"9"'})
        assert r.status_code == 401
        r = c.delete("/v1/vehicles/v", headers={"If-Match": '"9"'})
        assert r.status_code == 401
        r = c.delete("/v1/vehicles/v", headers={"If-Match": '"9"', **key})
        assert r.status_code == 412
        r = c.delete("/v1/vehicles/v", headers={"If-Match": '"1"', **key})
        assert r.status_code == 200


# --------------------------------------------------------------------------------------------
# concurrency: the check and the write are one transaction
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("db", ["memory", "file"])
@pytest.mark.parametrize("kind", list(PATHS))
def test_two_writers_of_the_same_version_one_wins(tmp_path, db, kind):
    """Two clients read version v and both PUT with If-Match v at once: exactly one gets 200,
    the other 412, and the stored document is the winner's."""
    app = create_app(None if db == "memory" else str(tmp_path / "db.sqlite"))
    url = f"/v1/{kind}/shared"
    with TestClient(app) as a, TestClient(app) as b, ThreadPoolExecutor(2) as pool:
        assert a.put(url, json=_body(kind, "start")).status_code == 201
        expected = {t: _stored_expected(a, kind, t) for t in ("client-a", "client-bb")}
        for _ in range(8):
            barrier = threading.Barrier(2)

            def write(c, tag, barrier=barrier):
                version = c.get(url).json()["version"]
                barrier.wait()
                return tag, c.put(url, json=_body(kind, tag), headers={"If-Match": f'"{version}"'})

            before = a.get(url).json()["version"]
            results = list(pool.map(write, (a, b), ("client-a", "client-bb")))
            codes = sorted(r.status_code for _, r in results)
            assert codes == [200, 412], [r.text for _, r in results]
            (tag, win), (_, lose) = sorted(results, key=lambda x: x[1].status_code)
            assert win.json()["version"] == before + 1 and win.headers["etag"] == f'"{before + 1}"'
            assert f"version {before + 1}" in _precondition_error(lose, "if-match")
            assert _stored(a, kind, "shared") == expected[tag]
            assert a.get(url).headers["etag"] == win.headers["etag"]


@pytest.mark.parametrize("kind", list(PATHS))
def test_put_and_delete_of_the_same_version_one_wins(tmp_path, kind):
    app = create_app(str(tmp_path / "db.sqlite"))
    url = f"/v1/{kind}/shared"
    with TestClient(app) as a, TestClient(app) as b, ThreadPoolExecutor(2) as pool:
        for _ in range(6):
            assert a.put(url, json=_body(kind)).status_code in (200, 201)
            version = a.get(url).json()["version"]
            barrier = threading.Barrier(2)
            cond = {"If-Match": f'"{version}"'}

            def put(barrier=barrier, cond=cond):
                barrier.wait()
                return a.put(url, json=_body(kind, "put"), headers=cond)

            def delete(barrier=barrier, cond=cond):
                barrier.wait()
                return b.delete(url, headers=cond)

            rp, rd = pool.submit(put), pool.submit(delete)
            rp, rd = rp.result(), rd.result()
            assert sorted([rp.status_code, rd.status_code]) == [200, 412], (rp.text, rd.text)
            now = a.get(url)
            if rp.status_code == 200:
                assert now.json()["version"] == version + 1
                assert "version" in _precondition_error(rd, "if-match")
            else:
                assert now.status_code == 404
                assert "'shared' exists" in _precondition_error(rp, "if-match")


@pytest.mark.parametrize("db", ["memory", "file"])
@pytest.mark.parametrize("op", ["put", "delete"])
def test_store_checks_inside_the_write_transaction(tmp_path, db, op):
    """A writer whose precondition is being evaluated holds the write lock: a second writer
    cannot get in between the check and the write, and then sees the new version."""
    store = Store(None if db == "memory" else tmp_path / "db.sqlite")
    store.put("vehicle", "x", "{}")
    inside, release = threading.Event(), threading.Event()

    def slow_check(current):
        inside.set()
        assert release.wait(10)
        return current == 1

    def first():
        if op == "put":
            return store.put("vehicle", "x", '{"w": 1}', precondition=slow_check)
        return store.delete("vehicle", "x", precondition=slow_check)

    def second():
        try:
            return store.put("vehicle", "x", '{"w": 2}', expected_version=1)
        except VersionConflict as exc:
            return exc

    with ThreadPoolExecutor(2) as pool:
        f1 = pool.submit(first)
        assert inside.wait(10)
        f2 = pool.submit(second)
        # the second writer waits for the lock; it cannot finish while the first is inside
        with pytest.raises(TimeoutError):
            f2.result(timeout=0.3)
        release.set()
        r1, r2 = f1.result(10), f2.result(10)
    assert isinstance(r2, VersionConflict)
    if op == "put":
        assert r1.version == 2 and r2.current == 2
        assert store.get("vehicle", "x").json() == {"w": 1}
    else:
        assert r1 is True and r2.current == 0 and store.get("vehicle", "x") is None
    store.close()


def test_store_delete_expected_version_and_cascade():
    store = Store(None)
    store.put("network", "n", "{}")
    store.put("network", "n", "{}")
    store.put("observations", "n", '{"records": []}')
    with pytest.raises(VersionConflict, match="version 2, not the expected 1"):
        store.delete("network", "n", expected_version=1, cascade=[("observations", "n")])
    assert store.get("network", "n") is not None and store.get("observations", "n") is not None
    rev = store.revision("observations", "n")
    assert store.delete("network", "n", expected_version=2, cascade=[("observations", "n")])
    assert store.get("network", "n") is None and store.get("observations", "n") is None
    assert store.delete("network", "n", expected_version=0) is False
    with pytest.raises(VersionConflict, match="is absent: the write's precondition"):
        store.delete("network", "n", precondition=lambda v: v > 0)
    store.put("vehicle", "v", "{}")
    assert store.revision("vehicle", "v") > rev  # the deletion advanced the revision


# --------------------------------------------------------------------------------------------
# OpenAPI
# --------------------------------------------------------------------------------------------
def test_openapi_documents_the_headers_and_412(client):
    paths = client.get("/openapi.json").json()["paths"]
    for kind in ("networks", "vehicles"):
        ops = paths[f"/v1/{kind}/{{{kind[:-1]}_id}}"]
        for method, headers in (
            ("put", {"if-match", "if-none-match"}),
            ("delete", {"if-match"}),
            ("get", {"if-none-match"}),
        ):
            op = ops[method]
            params = {p["name"]: p for p in op["parameters"] if p["in"] == "header"}
            assert set(params) == headers, (kind, method, params)
            assert all(len(p["description"]) > 20 for p in params.values())
            if method != "get":
                assert "412" in op["responses"], (kind, method)
                ref = json.dumps(op["responses"]["412"])
                assert "ErrorBody" in ref
        for method, code in (("get", "200"), ("put", "200"), ("put", "201"), ("get", "304")):
            etag = ops[method]["responses"][code]["headers"]["ETag"]
            assert etag["required"] and "entity tag" in etag["description"]


# --------------------------------------------------------------------------------------------
# series calibration with the vehicle's own speed
# --------------------------------------------------------------------------------------------
FIT = ("Km", "Kv", "Kt", "drivetrain_efficiency", "regen_efficiency", "auxiliary_power_w")
POWER_NOISE_W = 100.0


TRUE = {
    "Km": 6.6e-4, "Kv": 0.8, "Kt": 436.0, "drivetrain_efficiency": 0.9, "regen_efficiency": 0.6,
    "auxiliary_power_w": 400.0,
}  # fmt: skip


def _vehicle(values: dict):
    """The vehicle of the parameters ``values`` (``Kt`` a number: the one terrain "road")."""
    from energy_model.vehicle import Vehicle

    return Vehicle(mass_kg=2000.0, **{**values, "Kt": {"road": values["Kt"]}})


def _truth():
    return _vehicle(TRUE)


def _cycle(rng, n):
    """1 Hz speed [m/s]: stops, accelerations of 0.8-2 m/s^2, braking at 2.5 m/s^2, 3-15 m/s."""
    v = np.zeros(n)
    i = 0
    while i < n:
        target = 0.0 if rng.random() < 0.25 else rng.uniform(3.0, 15.0)
        for _ in range(rng.integers(20, 80)):
            if i >= n:
                break
            prev = v[i - 1] if i else 0.0
            v[i] = max(prev + np.clip(target - prev, -2.5, rng.uniform(0.8, 2.0)), 0.0)
            i += 1
    return v


def _speed_drives(count=24, n=200, seed=0, sigma_m=0.5):
    """Drives with the exact on-board speed, positions with ``sigma_m`` noise per axis, and the
    battery power of the true vehicle plus white noise of POWER_NOISE_W."""
    from energy_model.power import battery_power

    rng = np.random.default_rng(seed)
    truth = _truth()
    drives = []
    for j in range(count):
        v = _cycle(rng, n)
        t = np.arange(n, dtype=float)
        p = battery_power(truth, v, np.gradient(v, t), 0.0) + POWER_NOISE_W * rng.normal(size=n)
        north = np.cumsum(v) - 0.5 * v + sigma_m * rng.normal(size=n)
        east = sigma_m * rng.normal(size=n)
        drives.append(
            {
                "time_s": t.tolist(),
                "lat_deg": (-23.0 + np.degrees(north / R_EARTH)).tolist(),
                "lon_deg": (120.0 + np.degrees(east / (R_EARTH * np.cos(0.4)))).tolist(),
                "power_w": p.tolist(),
                "speed_mps": v.tolist(),
                "name": f"drive{j}",
            }
        )
    return drives


def _least_squares_std(drives) -> dict:
    """Standard errors of the fit with exact speed, from first principles: white power noise
    of std s gives ``cov = s^2 (J^T J)^-1`` with ``J`` the model's Jacobian at the truth
    (central differences), independent of the library's cluster-robust intervals."""
    from energy_model.power import battery_power

    v = np.concatenate([d["speed_mps"] for d in drives])
    a = np.concatenate([np.gradient(np.asarray(d["speed_mps"]), d["time_s"]) for d in drives])
    x0 = np.array([TRUE[k] for k in FIT])

    def power(x):
        return battery_power(_vehicle(dict(zip(FIT, x, strict=True))), v, a, 0.0)

    cols = []
    for k in range(len(FIT)):
        h = np.zeros_like(x0)
        h[k] = 1e-6 * x0[k]
        cols.append((power(x0 + h) - power(x0 - h)) / (2 * h[k]))
    J = np.column_stack(cols)
    std = POWER_NOISE_W * np.sqrt(np.diag(np.linalg.inv(J.T @ J)))
    return dict(zip(FIT, std, strict=True))


@pytest.fixture(scope="module")
def speed_drives():
    return _speed_drives()


def test_speed_source_recovers_the_true_vehicle(client, speed_drives):
    """With the on-board speed the model is exact: the fit is within 4 least-squares standard
    errors of the truth (computed independently above; a correct fit misses that with
    probability ~6e-5 per parameter), and the 95 % intervals cover the truth. One drawn data
    set: over 60 seeds the library's intervals covered all six parameters in 82 % of them
    (Kv, Kt and the auxiliary power together in 90 %); the coverage rate itself is checked
    by Monte Carlo in tests/energy_model/test_calibration.py."""
    from energy_model.calibration import calibrate
    from energy_model.trace import Trace

    base = {"mass_kg": 2000.0, "drivetrain_efficiency": 0.9}
    out = {}
    for source in ("speed", "gnss"):
        body = {"series": speed_drives, "vehicle": base, "speed_source": source}
        r = client.post("/v1/calibrations", json=body)
        assert r.status_code == 200, r.text
        out[source] = r.json()
        assert out[source]["speed_source"] == source and out[source]["method"] == "series"
    std = _least_squares_std(speed_drives)
    fit = out["speed"]
    params = fit["parameters"]
    assert_allclose(fit["Kv"], TRUE["Kv"], rtol=0, atol=4 * std["Kv"])
    assert_allclose(fit["Kt"]["road"], TRUE["Kt"], rtol=0, atol=4 * std["Kt"])
    assert fit["Kv"] == params["Kv"] and fit["Kt"]["road"] == params["Kt"]
    for name in FIT:  # Kv, Kt, the auxiliary power and the others
        assert_allclose(params[name], TRUE[name], rtol=0, atol=4 * std[name])
        key = "Kt[road]" if name == "Kt" else name
        lo, hi = fit["confidence_intervals"][key]
        assert lo < TRUE[name] < hi, (name, lo, hi)
    # the answer is the library's: "speed" is calibrate's "can" source, "gnss" its "gnss"
    traces = [
        Trace(
            d["time_s"],
            d["lat_deg"],
            d["lon_deg"],
            channels={"power_w": d["power_w"], "speed_mps": d["speed_mps"]},
        )
        for d in speed_drives
    ]
    for source, lib_source in (("speed", "can"), ("gnss", "gnss")):
        lib = calibrate(traces, mass_kg=2000.0, speed_source=lib_source)
        for name, value in lib.parameters.items():
            assert_allclose(out[source]["parameters"][name], value, rtol=1e-9)
    # positions carry errors in variables (documented in energy_model.calibration): the
    # auxiliary power is far off there and within a few watts with the speed channel
    gnss_aux_err = abs(out["gnss"]["parameters"]["auxiliary_power_w"] - TRUE["auxiliary_power_w"])
    assert gnss_aux_err > 10 * abs(params["auxiliary_power_w"] - TRUE["auxiliary_power_w"])


def test_speed_source_defaults_and_trials(client, speed_drives):
    base = {"mass_kg": 2000.0, "drivetrain_efficiency": 0.9}
    r = client.post("/v1/calibrations", json={"series": speed_drives[:3], "vehicle": base})
    assert r.status_code == 200 and r.json()["speed_source"] == "gnss"
    r = client.post("/v1/calibrations", json=calibration_request())
    assert r.status_code == 200 and r.json()["speed_source"] is None
    r = client.post("/v1/calibrations", json={**calibration_request(), "speed_source": "speed"})
    assert r.status_code == 422 and "applies to series" in errors_of(r)[0]["msg"]


def test_bad_speed_channels(client, speed_drives):
    base = {"mass_kg": 2000.0, "drivetrain_efficiency": 0.9}
    drives = [dict(d) for d in speed_drives[:3]]
    del drives[1]["speed_mps"]
    body = {"series": drives, "vehicle": base, "speed_source": "speed"}
    r = client.post("/v1/calibrations", json=body)
    assert r.status_code == 422 and "series[1].speed_mps is missing" in errors_of(r)[0]["msg"]
    # without speed_source "speed" the channel is optional
    assert client.post("/v1/calibrations", json={**body, "speed_source": "gnss"}).status_code == 200
    r = client.post("/v1/calibrations", json={**body, "speed_source": "can"})
    assert r.status_code == 422 and errors_of(r)[0]["loc"] == ["body", "speed_source"]
    drives = [dict(d) for d in speed_drives[:3]]
    drives[0]["speed_mps"] = drives[0]["speed_mps"][:-1]
    r = client.post("/v1/calibrations", json={**body, "series": drives})
    assert r.status_code == 422
    assert "speed_mps has 199 samples, time_s has 200" in errors_of(r)[0]["msg"]
    drives[0]["speed_mps"] = [-1.0] + speed_drives[0]["speed_mps"][1:]
    r = client.post("/v1/calibrations", json={**body, "series": drives})
    assert r.status_code == 422
    assert errors_of(r)[0]["loc"] == ["body", "series", 0, "speed_mps", 0]
    text = json.dumps({**body, "series": drives}).replace("-1.0", "NaN", 1)
    r = client.post("/v1/calibrations", content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert errors_of(r)[0]["loc"] == ["body", "series", 0, "speed_mps", 0]


def test_estimates_and_observations_accept_and_ignore_the_speed_channel(client):
    trace = straight_trace()
    with_speed = {**trace, "speed_mps": [5.0] * len(trace["time_s"])}
    model = {"vehicle": {**vehicle(), "Kt": {"road": 436.0}}}
    plain = client.post("/v1/estimates", json={"trace": trace, **model})
    extra = client.post("/v1/estimates", json={"trace": with_speed, **model})
    assert plain.status_code == extra.status_code == 200, extra.text
    assert extra.json() == plain.json()
    bad = {**trace, "speed_mps": [5.0] * 3}
    r = client.post("/v1/estimates", json={"trace": bad, **model})
    assert r.status_code == 422 and "speed_mps has 3 samples" in errors_of(r)[0]["msg"]
    client.put("/v1/networks/line", json=line_network())
    drive = line_drive()
    drive_speed = {**drive, "speed_mps": [5.0] * len(drive["time_s"])}
    obs = {"vehicle": vehicle()}
    r1 = client.post("/v1/networks/line/observations", json={"traces": [drive], **obs})
    r2 = client.post("/v1/networks/line/observations", json={"traces": [drive_speed], **obs})
    assert r1.status_code == r2.status_code == 200
    assert {k: v for k, v in r2.json().items() if k != "version"} == {
        k: v for k, v in r1.json().items() if k != "version"
    }
