"""Property tests (hypothesis) on the request models and the error mapping of the API."""

from __future__ import annotations

import json
import math
import re

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from api.app import create_app
from api.schemas.requests import CalibrationRequest, RouteRequest, TraceIn
from energy_model.checks import parse_location
from energy_model.vehicle import Battery
from tests.api.test_app import small_network, vehicle

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
any_float = st.floats(allow_nan=True, allow_infinity=True)
json_scalars = st.none() | st.booleans() | st.integers() | finite | st.text(max_size=8)
json_values = st.recursive(
    json_scalars,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


@given(
    has_net=st.booleans(),
    has_net_id=st.booleans(),
    has_veh=st.booleans(),
    has_veh_id=st.booleans(),
)
@settings(max_examples=40, deadline=None)
def test_route_request_needs_exactly_one_network_and_vehicle(
    has_net, has_net_id, has_veh, has_veh_id
):
    body = {"origin": "A", "destination": "F"}
    if has_net:
        body["network"] = small_network()
    if has_net_id:
        body["network_id"] = "n1"
    if has_veh:
        body["vehicle"] = vehicle()
    if has_veh_id:
        body["vehicle_id"] = "v1"
    ok = has_net != has_net_id and has_veh != has_veh_id
    if ok:
        req = RouteRequest.model_validate(body)
        again = RouteRequest.model_validate_json(req.model_dump_json(exclude_none=True))
        assert again == req
    else:
        with pytest.raises(ValidationError, match="exactly one of"):
            RouteRequest.model_validate(body)


@given(doc_id=st.text(max_size=140))
@settings(max_examples=200, deadline=None)
def test_stored_ids_follow_the_pattern(doc_id):
    body = {"network_id": doc_id, "vehicle_id": "v", "origin": "A", "destination": "B"}
    valid = re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}", doc_id) is not None
    try:
        RouteRequest.model_validate(body)
        accepted = True
    except ValidationError as exc:
        accepted = False
        assert exc.errors()[0]["loc"] == ("network_id",)
    assert accepted == valid


@given(capacity=any_float, soc_initial=any_float, soc_min=any_float, soc_max=any_float)
@settings(max_examples=300, deadline=None)
def test_battery_accepted_iff_physical(capacity, soc_initial, soc_min, soc_max):
    body = dict(capacity_wh=capacity, soc_initial=soc_initial, soc_min=soc_min, soc_max=soc_max)

    def unit(x):
        return 0.0 <= x <= 1.0  # False for NaN

    valid = (
        math.isfinite(capacity)
        and 1.0 <= capacity <= 1e9
        and unit(soc_initial)
        and unit(soc_min)
        and unit(soc_max)
        and soc_min <= soc_max
        and soc_initial <= soc_max
    )
    try:
        b = Battery.model_validate(body)
    except ValidationError:
        assert not valid
    else:
        assert valid
        assert b.soc_min <= b.soc_max and b.soc_initial <= b.soc_max and b.capacity_wh >= 1.0


@st.composite
def traces(draw):
    n = draw(st.integers(0, 12))
    t = draw(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=n, max_size=n))
    lat = draw(st.lists(st.floats(-91, 91), min_size=n, max_size=n))
    lon = draw(st.lists(st.floats(-181, 181), min_size=n, max_size=n))
    elev = draw(st.none() | st.lists(any_float, min_size=n, max_size=n + 1))
    if draw(st.booleans()):
        t = sorted(set(t))
        lat, lon = lat[: len(t)], lon[: len(t)]
        if elev is not None:
            elev = elev[: len(t) + (len(elev) > n)]
    return {"time_s": t, "lat_deg": lat, "lon_deg": lon, "elevation_m": elev}


@given(traces())
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_trace_accepted_iff_consistent(tr):
    t, lat, lon, z = tr["time_s"], tr["lat_deg"], tr["lon_deg"], tr["elevation_m"]
    n = len(t)
    valid = (
        n >= 2
        and len(lat) == n
        and len(lon) == n
        and all(b > a for a, b in zip(t, t[1:], strict=False))
        and all(-90 <= x <= 90 for x in lat)
        and all(-180 <= x <= 180 for x in lon)
        and (z is None or (len(z) == n and all(math.isfinite(x) and abs(x) <= 1e5 for x in z)))
    )
    try:
        model = TraceIn.model_validate(tr)
    except ValidationError as exc:
        assert not valid, exc
        # every problem names a field of the trace (or the whole trace for cross-field ones)
        for err in exc.errors():
            assert err["loc"] == () or err["loc"][0] in tr, err
    else:
        assert valid
        assert model.time_s == t and len(model.lat_deg) == n


@given(
    parts=st.lists(
        st.one_of(st.from_regex(r"[a-z_]{1,6}", fullmatch=True), st.integers(0, 999)),
        min_size=1,
        max_size=5,
    ).filter(lambda p: isinstance(p[0], str))
)
@settings(max_examples=200, deadline=None)
def test_field_paths_become_locations(parts):
    text = ""
    for p in parts:
        text += f"[{p}]" if isinstance(p, int) else (f".{p}" if text else p)
    assert parse_location(text) == parts


@given(store_as=st.none() | st.just("robot"), with_vehicle=st.booleans())
@settings(max_examples=20, deadline=None)
def test_calibration_store_needs_vehicle(store_as, with_vehicle):
    trials = [
        {"mean_speed_mps": 1.0 + i, "mean_power_w": 10.0 * i, "terrain": "a"} for i in range(3)
    ]
    body = {"trials": trials, "store_as": store_as}
    if with_vehicle:
        body["vehicle"] = {"mass_kg": 50.0, "drivetrain_efficiency": 0.8}
    if store_as is not None and not with_vehicle:
        with pytest.raises(ValidationError, match="store_as needs vehicle"):
            CalibrationRequest.model_validate(body)
    else:
        assert CalibrationRequest.model_validate(body).store_as == store_as


_client = TestClient(create_app(None))


@given(body=json_values)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@pytest.mark.parametrize(
    "method, path",
    [
        ("POST", "/v1/routes"),
        ("PUT", "/v1/vehicles/v"),
        ("POST", "/v1/estimates"),
        ("POST", "/v1/calibrations"),
        ("POST", "/v1/networks/n/observations"),
    ],
)
def test_arbitrary_json_gets_a_uniform_4xx(method, path, body):
    r = _client.request(
        method, path, content=json.dumps(body), headers={"content-type": "application/json"}
    )
    assert 400 <= r.status_code < 500, r.text
    detail = r.json()["detail"]
    assert isinstance(detail, list) and detail
    for item in detail:
        assert set(item) == {"loc", "msg", "type"} and item["msg"]
