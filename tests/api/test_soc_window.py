"""A battery that starts above its window's top is refused (422 at ``battery.soc_initial``): the
model caps the state of charge at soc_max after every edge, so such a start was reported as
energy drawn that never was (2200 Wh for a 419 Wh drive). A start below the reserve is an
answer, not bad input: infeasible, with the reason."""

from __future__ import annotations

import pytest

from tests.api.test_app import errors_of, vehicle

ROUTE = {"network_id": "farm", "origin": "A", "destination": "F"}


@pytest.fixture
def client(farm_client):
    return farm_client


def battery(soc_initial, soc_max=0.8, soc_min=0.1) -> dict:
    return {
        "capacity_wh": 40000.0,
        "soc_initial": soc_initial,
        "soc_min": soc_min,
        "soc_max": soc_max,
    }


def assert_above_soc_max(r, loc: list, soc_initial, soc_max) -> None:
    assert r.status_code == 422, r.text
    (err,) = errors_of(r)
    assert err["loc"] == loc
    msg = err["msg"]
    assert f"soc_initial {soc_initial} is above soc_max {soc_max}" in msg
    assert "caps the state of charge at soc_max" in msg
    assert "give soc_max >= soc_initial" in msg


@pytest.mark.parametrize(("soc_initial", "soc_max"), [(0.9, 0.8), (1.0, 0.95), (0.3, 0.2)])
def test_route_battery_above_soc_max_is_refused(client, soc_initial, soc_max):
    body = {**ROUTE, "vehicle_id": "v", "battery": battery(soc_initial, soc_max, soc_min=0.0)}
    r = client.post("/v1/routes", json=body)
    assert_above_soc_max(r, ["body", "battery", "soc_initial"], soc_initial, soc_max)


def test_a_job_with_a_battery_above_soc_max_is_refused(client):
    body = {**ROUTE, "vehicle_id": "v", "battery": battery(0.9), "via": ["A"], "dwell_s": [360]}
    r = client.post("/v1/routes", json=body)
    assert_above_soc_max(r, ["body", "battery", "soc_initial"], 0.9, 0.8)


def test_a_vehicle_battery_above_soc_max_is_refused(client):
    v = {**vehicle(), "battery": battery(0.9)}
    r = client.put("/v1/vehicles/over", json=v)
    assert_above_soc_max(r, ["body", "battery", "soc_initial"], 0.9, 0.8)
    r = client.post("/v1/routes", json={**ROUTE, "vehicle": v})
    assert_above_soc_max(r, ["body", "vehicle", "battery", "soc_initial"], 0.9, 0.8)


def test_a_start_at_soc_max_is_planned(client):
    body = {**ROUTE, "vehicle_id": "v", "battery": battery(0.8)}
    r = client.post("/v1/routes", json=body)
    assert r.status_code == 200, r.text
    answer = r.json()
    assert answer["feasible"]
    # the energy drawn is what the drive takes: the final charge is the start less it
    assert answer["soc_final"] == pytest.approx(0.8 - answer["energy_wh"] / 40000.0, abs=1e-9)


def test_a_start_below_the_reserve_is_an_infeasible_answer(client):
    body = {**ROUTE, "vehicle_id": "v", "battery": battery(0.05, soc_min=0.1)}
    r = client.post("/v1/routes", json=body)
    assert r.status_code == 200, r.text
    answer = r.json()
    assert answer["feasible"] is False
    assert "starts below its reserve" in answer["reason"]
