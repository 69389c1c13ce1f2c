"""Numbers over HTTP: a string or a boolean is never read as a number (422 at the field, "Input
should be a valid number"), a JSON integer is; numbers that cannot be right are refused too
(an observed edge energy out of physical bounds, an edge shorter than the straight line
between its nodes), each naming the field."""

from __future__ import annotations

import copy

import pytest

from tests.api.test_app import errors_of, small_network, straight_trace, vehicle

NOT_A_NUMBER = ("Input should be a valid number", "Input should be a valid integer")


@pytest.fixture
def client(farm_client):
    return farm_client


def assert_422_at(r, loc: list, *texts: str) -> dict:
    """The response is a 422 with an error at ``loc`` whose message has one of ``texts``."""
    assert r.status_code == 422, r.text
    errors = errors_of(r)
    hits = [e for e in errors if e["loc"] == loc]
    assert hits, f"no error at {loc}: {errors}"
    assert any(t in hits[0]["msg"] for t in texts), hits[0]
    return hits[0]


def _set(doc: dict, path: tuple, value) -> dict:
    doc = copy.deepcopy(doc)
    target = doc
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return doc


# --------------------------------------------------------------------------------------------
# networks: PUT and inline
# --------------------------------------------------------------------------------------------
NETWORK_CASES = [
    (("chargers", 0, "power_w"), True),
    (("chargers", 0, "power_w"), "50000"),
    (("edges", 0, "length_m"), "5"),
    (("edges", 0, "length_m"), True),
    (("edges", 0, "speed_mps"), "8"),
    (("nodes", 1, "x_m"), True),
    (("nodes", 1, "y_m"), "0"),
    (("nodes", 2, "elevation_m"), "5"),
]
CURVE_CASES = [
    ([[0.0, 50000.0], [0.5, True], [1.0, 10000.0]], ["chargers", 0, "curve", 1, 1]),
    ([[0.0, 50000.0], ["0.5", 30000.0], [1.0, 10000.0]], ["chargers", 0, "curve", 1, 0]),
    ([[False, 50000.0], [1.0, 10000.0]], ["chargers", 0, "curve", 0, 0]),
]


@pytest.mark.parametrize(("path", "value"), NETWORK_CASES)
def test_network_put_refuses_strings_and_booleans_as_numbers(client, path, value):
    r = client.put("/v1/networks/n", json=_set(small_network(), path, value))
    assert_422_at(r, ["body", *path], *NOT_A_NUMBER)
    assert client.get("/v1/networks/n").status_code == 404  # nothing stored


@pytest.mark.parametrize(("path", "value"), NETWORK_CASES)
def test_inline_network_refuses_strings_and_booleans_as_numbers(client, path, value):
    body = {
        "network": _set(small_network(), path, value),
        "vehicle_id": "v",
        "origin": "A",
        "destination": "F",
    }
    assert_422_at(client.post("/v1/routes", json=body), ["body", "network", *path], *NOT_A_NUMBER)


@pytest.mark.parametrize(("curve", "loc"), CURVE_CASES)
def test_charger_curve_entries_must_be_numbers(client, curve, loc):
    net = small_network()
    net["chargers"][0]["curve"] = curve
    assert_422_at(client.put("/v1/networks/n", json=net), ["body", *loc], *NOT_A_NUMBER)


def test_integers_stay_numbers(client):
    net = small_network()  # positions and elevations are JSON integers
    net["chargers"][0]["power_w"] = 50000
    net["chargers"][0]["curve"] = [[0, 50000], [1, 10000]]
    net["edges"][0]["length_m"] = 400
    assert client.put("/v1/networks/ints", json=net).status_code == 201
    stored = client.get("/v1/networks/ints").json()["network"]
    assert stored["chargers"][0]["power_w"] == 50000.0
    body = {"network_id": "ints", "vehicle_id": "v", "origin": "A", "destination": "F"}
    r = client.post("/v1/routes", json={**body, "payload_kg": 500, "via": ["B"], "dwell_s": [60]})
    assert r.status_code == 200, r.text
    assert r.json()["dwell_time_s"] == 60.0


# --------------------------------------------------------------------------------------------
# routes, estimates, calibrations, observations
# --------------------------------------------------------------------------------------------
ROUTE = {"network_id": "farm", "vehicle_id": "v", "origin": "A", "destination": "F"}


@pytest.mark.parametrize(
    ("extra", "loc"),
    [
        ({"payload_kg": "500"}, ["body", "payload_kg"]),
        ({"payload_kg": True}, ["body", "payload_kg"]),
        ({"via": ["B"], "dwell_s": [True]}, ["body", "dwell_s", 0]),
        ({"via": ["B"], "dwell_s": ["60"]}, ["body", "dwell_s", 0]),
        (
            {"battery": {"capacity_wh": "40000", "soc_initial": 0.8}},
            ["body", "battery", "capacity_wh"],
        ),
    ],
)
def test_route_numbers(client, extra, loc):
    assert_422_at(client.post("/v1/routes", json={**ROUTE, **extra}), loc, *NOT_A_NUMBER)


def _trace(**changes) -> dict:
    t = straight_trace(30)
    for key, (i, value) in changes.items():
        t[key][i] = value
    return t


@pytest.mark.parametrize(
    ("trace", "loc"),
    [
        (_trace(lat_deg=(3, True)), ["body", "trace", "lat_deg", 3]),
        (_trace(lon_deg=(0, "120")), ["body", "trace", "lon_deg", 0]),
        (_trace(time_s=(5, "5")), ["body", "trace", "time_s", 5]),
        (_trace(time_s=(0, False)), ["body", "trace", "time_s", 0]),
        ({**straight_trace(30), "elevation_m": [True] * 30}, ["body", "trace", "elevation_m", 0]),
    ],
)
def test_estimate_trace_numbers(client, trace, loc):
    r = client.post("/v1/estimates", json={"trace": trace, "vehicle_id": "v"})
    assert_422_at(r, loc, *NOT_A_NUMBER)


@pytest.mark.parametrize(
    ("extra", "loc"),
    [
        ({"speed_scale": True}, ["body", "speed_scale"]),
        ({"speed_scale": "1.1"}, ["body", "speed_scale"]),
        ({"Q": "5"}, ["body", "Q"]),
        ({"Q": True}, ["body", "Q"]),
    ],
)
def test_estimate_options_numbers(client, extra, loc):
    body = {"trace": straight_trace(30), "vehicle_id": "v", **extra}
    assert_422_at(client.post("/v1/estimates", json=body), loc, *NOT_A_NUMBER)


CSV = "time_s,lat_deg,lon_deg\n" + "".join(
    f"{t},{-23.0 + 4.5e-5 * t:.7f},120.0\n" for t in range(40)
)


@pytest.mark.parametrize(
    ("fields", "loc", "text"),
    [
        ({"Q": "true"}, ["body", "Q"], "valid integer"),
        ({"Q": "five"}, ["body", "Q"], "valid integer"),
        ({"speed_scale": "true"}, ["body", "speed_scale"], "valid number"),
        ({"speed_scale": "NaN"}, ["body", "speed_scale"], "finite number"),
    ],
)
def test_upload_form_numbers(client, fields, loc, text):
    files = {"file": ("drive.csv", CSV.encode())}
    r = client.post("/v1/estimates", files=files, data={"vehicle_id": "v", **fields})
    assert_422_at(r, loc, text)


def test_upload_form_numbers_are_read_as_numbers(client):
    files = {"file": ("drive.csv", CSV.encode())}
    r = client.post(
        "/v1/estimates",
        files=files,
        data={"vehicle_id": "v", "terrain": "haul_road", "Q": "5", "speed_scale": "1.1"},
    )
    assert r.status_code == 200, r.text
    assert r.json()["Q"] == 5 and r.json()["speed_scale"] == 1.1


TRIALS = [
    {"mean_speed_mps": v, "mean_power_w": 1000.0 * v, "terrain": "road"} for v in (1.0, 2.0, 3.0)
]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("mean_speed_mps", True),
        ("mean_speed_mps", "2"),
        ("mean_power_w", "5"),
        ("mean_power_w", False),
    ],
)
def test_calibration_trial_numbers(client, field, value):
    trials = copy.deepcopy(TRIALS)
    trials[1][field] = value
    r = client.post("/v1/calibrations", json={"trials": trials})
    assert_422_at(r, ["body", "trials", 1, field], *NOT_A_NUMBER)


@pytest.mark.parametrize("value", [True, "5"])
def test_calibration_series_numbers(client, value):
    series = straight_trace(30)
    series["power_w"] = [1000.0] * 30
    series["power_w"][7] = value
    body = {"series": [series], "vehicle": {"mass_kg": 2000.0, "drivetrain_efficiency": 0.9}}
    r = client.post("/v1/calibrations", json=body)
    assert_422_at(r, ["body", "series", 0, "power_w", 7], *NOT_A_NUMBER)


def _record(**changes) -> dict:
    return {
        "source": "B",
        "target": "A",
        "payload_class": 0,
        "count": 2,
        "mean_energy_wh": 30.0,
        **changes,
    }


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"count": True}, "count"),
        ({"count": "3"}, "count"),
        ({"count": 3.5}, "count"),
        ({"payload_class": "3"}, "payload_class"),
        ({"payload_class": False}, "payload_class"),
        ({"mean_energy_wh": "30"}, "mean_energy_wh"),
        ({"m2_wh2": True}, "m2_wh2"),
        ({"payload_bin_kg": "250"}, "payload_bin_kg"),
    ],
)
def test_observation_record_numbers(client, changes, field):
    r = client.post("/v1/networks/farm/observations", json={"records": [_record(**changes)]})
    assert_422_at(r, ["body", "records", 0, field], *NOT_A_NUMBER)


def test_observation_payload_is_a_number(client):
    body = {"traces": [straight_trace(30)], "vehicle_id": "v", "payload_kg": "500"}
    r = client.post("/v1/networks/farm/observations", json=body)
    assert_422_at(r, ["body", "payload_kg"], *NOT_A_NUMBER)


# --------------------------------------------------------------------------------------------
# observed edge energies within physical bounds
# --------------------------------------------------------------------------------------------
# small_network: A (elevation 0) -> B (5 m) climbs, 400 m long; B -> A descends 5 m.
@pytest.mark.parametrize(
    ("record", "text"),
    [
        (_record(source="A", target="B", mean_energy_wh=-1e6), "does not descend"),
        (_record(source="A", target="B", mean_energy_wh=-0.5), "does not descend"),
        (_record(source="A", target="D", mean_energy_wh=-1.0), "does not descend"),  # level
        (_record(mean_energy_wh=-1e6), "potential energy the descent"),
        (_record(mean_energy_wh=5e6), "per metre"),
    ],
)
def test_observed_energy_out_of_physical_bounds_is_refused(client, record, text):
    r = client.post("/v1/networks/farm/observations", json={"records": [_record(), record]})
    err = assert_422_at(r, ["body", "records", 1, "mean_energy_wh"], text)
    assert "mean_energy_wh" in err["msg"] and repr(record["source"]) in err["msg"]
    assert client.get("/v1/networks/farm/observations").json()["records"] == []


def test_observed_energy_within_bounds_is_merged(client):
    records = [
        _record(mean_energy_wh=-100.0),  # a descent may return energy
        _record(source="A", target="B", mean_energy_wh=250.0),
    ]
    r = client.post("/v1/networks/farm/observations", json={"records": records})
    assert r.status_code == 200, r.text
    assert r.json()["edges_updated"] == 2


def test_a_record_names_an_edge_of_the_network(client):
    r = client.post(
        "/v1/networks/farm/observations", json={"records": [_record(source="A", target="C")]}
    )
    err = assert_422_at(r, ["body", "records", 0], "no edge 'A' -> 'C'")
    assert "'farm'" in err["msg"]


# --------------------------------------------------------------------------------------------
# edges no shorter than the straight line between their nodes
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("length", [1e-300, 1.0, 359.0])
def test_edge_shorter_than_its_nodes_distance_is_refused(client, length):
    net = small_network()  # A -> B: 400 m apart
    net["edges"][0]["length_m"] = length
    err = assert_422_at(
        client.put("/v1/networks/short", json=net), ["body", "edges", 0, "length_m"], "shorter"
    )
    assert "'A' and 'B'" in err["msg"] and "400.000 m" in err["msg"]
    body = {"network": net, "vehicle_id": "v", "origin": "A", "destination": "F"}
    assert_422_at(
        client.post("/v1/routes", json=body), ["body", "network", "edges", 0, "length_m"], "shorter"
    )


@pytest.mark.parametrize("length", [360.0, 396.0, 399.99, 400.0, 1000.0])
def test_edge_lengths_within_the_tolerance_or_longer_are_kept(client, length):
    net = small_network()
    net["edges"][0]["length_m"] = length  # 10 % + 0.5 m below 400 m is 359.5 m
    assert client.put("/v1/networks/ok", json=net).status_code == 201


def test_geodetic_edge_shorter_than_its_geodesic_is_refused(client):
    net = {
        "nodes": [
            {"id": "a", "lat_deg": -31.645, "lon_deg": 117.221},
            {"id": "b", "lat_deg": -31.645, "lon_deg": 117.2294},  # about 796 m east
        ],
        "edges": [
            {"source": "a", "target": "b", "length_m": 1e-300, "terrain": "haul_road"},
            {"source": "b", "target": "a", "length_m": 800.0, "terrain": "haul_road"},
        ],
    }
    err = assert_422_at(
        client.put("/v1/networks/geo", json=net), ["body", "edges", 0, "length_m"], "geodesic"
    )
    assert "'a' and 'b'" in err["msg"]
    net["edges"][0]["length_m"] = 796.0
    assert client.put("/v1/networks/geo", json=net).status_code == 201


# --------------------------------------------------------------------------------------------
# vanishing capacities and speeds: answers with figures of 300 digits, not physics
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("tiny", [1e-300, 1e-3])
def test_vanishing_capacity_and_speeds_are_refused(client, tiny):
    battery = {"capacity_wh": tiny, "soc_initial": 0.5, "soc_min": 0.1, "soc_max": 0.9}
    body = {"network_id": "farm", "vehicle_id": "v", "origin": "A", "destination": "F"}
    assert_422_at(
        client.post("/v1/routes", json={**body, "battery": battery}),
        ["body", "battery", "capacity_wh"],
        "greater than or equal to 1",
    )
    net = small_network()
    net["edges"][0]["speed_mps"] = tiny
    assert_422_at(
        client.post("/v1/routes", json={**body, "network_id": None, "network": net}),
        ["body", "network", "edges", 0, "speed_mps"],
        "greater than or equal to 0.01",
    )
    v = {**vehicle(), "cruise_speed_mps": tiny}
    assert_422_at(client.put("/v1/vehicles/slow", json=v), ["body", "cruise_speed_mps"], "0.01")
