"""``speed_scale`` of estimates and ``gnss_speed_scale`` of series calibrations over HTTP."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from api.app import create_app
from energy_model.gnss import enu_to_geodetic
from energy_model.power import battery_power
from energy_model.trace import Trace
from energy_model.trip_energy import estimate_trip_energy
from energy_model.vehicle import parse_vehicle

ORIGIN = (43.87, 125.28, 0.0)
VEHICLE = {
    "Km": 5.4e-4,
    "Kv": 0.4,
    "Kt": {"road": 210.0},
    "mass_kg": 1919.0,
    "drivetrain_efficiency": 0.95,
    "regen_efficiency": 0.9,
    "auxiliary_power_w": 590.0,
    "cruise_speed_mps": 12.0,
}
MODEL = parse_vehicle(VEHICLE)


def _drive(seed, n=600, on_board_scale=0.98):
    """1 Hz drive: positions with 0.3 m noise, measured power, an on-board speed reading
    ``on_board_scale`` times the true speed."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=float)
    v = 11.0 + 5.0 * np.sin(2 * np.pi * t / 90.0) + 2.0 * np.sin(2 * np.pi * t / 23.0 + seed)
    a = np.gradient(v, t)
    s = np.cumsum(v) - 0.5 * v
    heading = 0.5 * np.sin(s / 500.0)
    step = np.r_[0.0, np.diff(s)]
    east = np.cumsum(step * np.cos(heading)) + rng.normal(0, 0.3, n)
    north = np.cumsum(step * np.sin(heading)) + rng.normal(0, 0.3, n)
    lat, lon, _ = enu_to_geodetic(east, north, origin=ORIGIN)
    power = battery_power(MODEL, v, a) + rng.normal(0, 50.0, n)
    return {
        "time_s": t.tolist(),
        "lat_deg": lat.tolist(),
        "lon_deg": lon.tolist(),
        "elevation_m": [200.0] * n,
        "power_w": power.tolist(),
        "speed_mps": (on_board_scale * v).tolist(),
    }


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(db_path=":memory:")) as c:
        yield c


def test_series_calibration_reports_its_speed_scale(client):
    body = {
        "series": [_drive(seed) for seed in range(4)],
        "vehicle": {"mass_kg": 1919.0, "drivetrain_efficiency": 0.95},
        "speed_source": "speed",
    }
    r = client.post("/v1/calibrations", json=body)
    assert r.status_code == 200, r.text
    scale = r.json()["gnss_speed_scale"]
    assert scale == pytest.approx(0.98, rel=5e-3)
    r = client.post("/v1/calibrations", json={**body, "speed_source": "gnss"})
    assert r.status_code == 200, r.text
    assert r.json()["gnss_speed_scale"] is None
    r = client.post(
        "/v1/calibrations",
        json={"trials": [{"mean_speed_mps": v, "mean_power_w": 20 * v, "terrain": "x"}
                         for v in (0.3, 0.6, 0.9)]},
    )  # fmt: skip
    assert r.status_code == 200, r.text
    assert r.json()["gnss_speed_scale"] is None


def test_estimate_applies_speed_scale_like_the_library(client):
    tr = _drive(7)
    body = {"trace": tr, "vehicle": VEHICLE, "include_series": False}
    plain = client.post("/v1/estimates", json=body)
    scaled = client.post("/v1/estimates", json={**body, "speed_scale": 0.98})
    assert plain.status_code == 200 and scaled.status_code == 200, scaled.text
    assert plain.json()["speed_scale"] == 1.0 and scaled.json()["speed_scale"] == 0.98
    trace = Trace(
        np.array(tr["time_s"]), np.array(tr["lat_deg"]), np.array(tr["lon_deg"]),
        np.array(tr["elevation_m"]),
    )  # fmt: skip
    lib = estimate_trip_energy(trace, MODEL, speed_scale=0.98)
    assert scaled.json()["energy_wh"] == pytest.approx(lib.energy_wh, rel=1e-9)
    assert scaled.json()["distance_m"] == pytest.approx(0.98 * plain.json()["distance_m"])


@pytest.mark.parametrize("bad", [0.5, 2.0, 3.0, -1.0, "fast"])
def test_estimate_speed_scale_out_of_range(client, bad):
    body = {"trace": _drive(1, n=60), "vehicle": VEHICLE, "speed_scale": bad}
    r = client.post("/v1/estimates", json=body)
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert any(d["loc"][-1] == "speed_scale" for d in detail), detail


def test_uploaded_trace_takes_speed_scale_form_field(client):
    import json

    from energy_model.io.csv_trace import write_csv_trace

    tr = _drive(8, n=300)
    trace = Trace(
        np.array(tr["time_s"]), np.array(tr["lat_deg"]), np.array(tr["lon_deg"]),
        np.array(tr["elevation_m"]),
    )  # fmt: skip
    files = {"file": ("drive.csv", write_csv_trace(trace).encode(), "text/csv")}
    data = {"vehicle": json.dumps(VEHICLE), "speed_scale": "0.98", "include_series": "false"}
    r = client.post("/v1/estimates", files=files, data=data)
    assert r.status_code == 200, r.text
    lib = estimate_trip_energy(trace, MODEL, speed_scale=0.98)
    assert r.json()["speed_scale"] == 0.98
    assert r.json()["energy_wh"] == pytest.approx(lib.energy_wh, rel=1e-6)
    r = client.post("/v1/estimates", files=files, data={**data, "speed_scale": "9"})
    assert r.status_code == 422 and "speed_scale" in r.text
