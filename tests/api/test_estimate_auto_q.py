"""``auto_q``: the estimate's queue size chosen against the trace's own speed channel.

JSON traces with ``speed_mps``, NMEA uploads whose RMC speed over ground becomes that channel,
and ``evplan estimate --auto-q``: each compared with the library
(``estimate_trip_energy(..., q_reference="speed_mps")``), the 422 / exit-code errors with their
text, and the unchanged default.
"""

from __future__ import annotations

import datetime as dt
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from api.app import create_app
from api.cli import main
from energy_model.gnss import enu_to_geodetic
from energy_model.io.nmea import read_nmea
from energy_model.trace import Trace
from energy_model.trip_energy import estimate_trip_energy
from energy_model.vehicle import parse_vehicle

KNOT_MPS = 1852.0 / 3600.0
ORIGIN = (48.12, 11.52, 0.0)
T0 = dt.datetime(2024, 5, 1, 8, 0, 0, tzinfo=dt.timezone.utc)
VEHICLE = {
    "Km": 6.6e-4,
    "Kv": 0.8,
    "Kt": {"haul_road": 436.0},
    "mass_kg": 2000.0,
    "drivetrain_efficiency": 0.9,
    "regen_efficiency": 0.6,
    "auxiliary_power_w": 400.0,
    "cruise_speed_mps": 8.0,
}
MODEL = parse_vehicle(VEHICLE)


def _drive(n=400, seed=0, sigma_white=3.0, speed_sigma=0.2):
    """1 Hz drive, varying speed and heading, white position noise [m] and an independent
    speed measurement (white noise [m/s], folded at 0): (t, lat, lon, speed, true speed)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=float)
    tf = np.linspace(0.0, n - 1.0, 20 * (n - 1) + 1)
    vf = 9.0 + 4.0 * np.sin(2 * np.pi * tf / 70.0) + 2.0 * np.sin(2 * np.pi * tf / 19.0)
    hf = 0.8 * np.sin(2 * np.pi * tf / 150.0)
    h = tf[1] - tf[0]
    cols = []
    for comp in (vf * np.cos(hf), vf * np.sin(hf)):
        cols.append(np.r_[0.0, np.cumsum(0.5 * (comp[1:] + comp[:-1]) * h)][::20])
    east, north = np.array(cols) + rng.normal(0.0, sigma_white, (2, n))
    lat, lon, _ = enu_to_geodetic(east, north, origin=ORIGIN)
    v_true = vf[::20]
    speed = np.abs(v_true + rng.normal(0.0, speed_sigma, n))
    return t, lat, lon, speed, v_true


def _json_trace(with_speed=True, **kw):
    t, lat, lon, speed, _ = _drive(**kw)
    out = {"time_s": t.tolist(), "lat_deg": lat.tolist(), "lon_deg": lon.tolist()}
    if with_speed:
        out["speed_mps"] = speed.tolist()
    return out


def _checksum(body: str) -> str:
    c = 0
    for ch in body.encode():
        c ^= ch
    return f"${body}*{c:02X}"


def _dm(value: float, hemis: str) -> tuple[str, str]:
    a = abs(value)
    deg = int(a)
    width = 2 if hemis == "NS" else 3
    return f"{deg:0{width}d}{(a - deg) * 60.0:09.6f}", hemis[0] if value >= 0 else hemis[1]


def _nmea(with_rmc_speed=True, **kw) -> bytes:
    """GGA + RMC per 1 s epoch (RMC speed over ground in knots, 3 decimals)."""
    t, lat, lon, speed, _ = _drive(**kw)
    lines = []
    for ti, a, b, v in zip(t, lat, lon, speed, strict=True):
        stamp = T0 + dt.timedelta(seconds=float(ti))
        hms = stamp.strftime("%H%M%S.00")
        la, ns = _dm(a, "NS")
        lo, ew = _dm(b, "EW")
        lines.append(_checksum(f"GPGGA,{hms},{la},{ns},{lo},{ew},1,08,0.9,545.4,M,46.9,M,,"))
        sog = f"{v / KNOT_MPS:.3f}" if with_rmc_speed else ""
        rmc = f"GPRMC,{hms},A,{la},{ns},{lo},{ew},{sog},54.7,{stamp:%d%m%y},,,A"
        lines.append(_checksum(rmc))
    return ("\n".join(lines) + "\n").encode()


def _gpx() -> bytes:
    t, lat, lon, _, _ = _drive()
    pts = "".join(
        f'<trkpt lat="{float(a)!r}" lon="{float(b)!r}"><time>'
        f"{(T0 + dt.timedelta(seconds=float(ti))).strftime('%Y-%m-%dT%H:%M:%SZ')}</time></trkpt>"
        for ti, a, b in zip(t, lat, lon, strict=True)
    )
    return (
        '<?xml version="1.0"?><gpx version="1.1" creator="test" '
        'xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>' + pts + "</trkseg></trk></gpx>"
    ).encode()


def _errors(r) -> list[dict]:
    assert r.status_code == 422, r.text
    return r.json()["detail"]


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(None)) as c:
        yield c


@pytest.fixture(scope="module")
def library():
    """The library's estimates of the JSON drive: default and speed-referenced."""
    tr = _json_trace()
    trace = Trace(
        tr["time_s"], tr["lat_deg"], tr["lon_deg"], channels={"speed_mps": tr["speed_mps"]}
    )
    return {
        "noise": estimate_trip_energy(trace, MODEL),
        "speed": estimate_trip_energy(trace, MODEL, q_reference="speed_mps"),
    }


# --------------------------------------------------------------------------------------------
# JSON
# --------------------------------------------------------------------------------------------
def test_json_speed_choice_equals_library(client, library):
    body = {"trace": _json_trace(), "vehicle": VEHICLE, "auto_q": "speed"}
    r = client.post("/v1/estimates", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    lib = library["speed"]
    assert out["q_rule"] == "speed" and lib.q_rule == "reference"
    assert out["Q"] == lib.Q
    np.testing.assert_allclose(out["energy_wh"], lib.energy_wh, rtol=1e-12)
    np.testing.assert_allclose(out["series"]["speed_mps"], lib.speed_mps, rtol=1e-12)
    # 3 m of white noise: the noise-only target asks for a longer queue than the speed does
    assert library["noise"].Q > lib.Q


def test_speed_choice_is_closer_to_the_true_speed(library):
    """What the choice is for: the true speed RMSE of the speed-referenced estimate is below
    the noise-only one's on this drive (3 m white noise)."""
    v_true = _drive()[4]
    rmse = {k: float(np.sqrt(np.mean((e.speed_mps[25:-5] - v_true[25:-5]) ** 2)))
            for k, e in library.items()}  # fmt: skip
    assert rmse["speed"] < rmse["noise"]


def test_json_default_unchanged(client, library):
    """No auto_q (or "noise"): the noise-only choice; the speed channel is not read."""
    with_speed = client.post("/v1/estimates", json={"trace": _json_trace(), "vehicle": VEHICLE})
    bare = client.post(
        "/v1/estimates",
        json={"trace": _json_trace(with_speed=False), "vehicle": VEHICLE, "auto_q": "noise"},
    )
    for r in (with_speed, bare):
        assert r.status_code == 200, r.text
        assert r.json()["q_rule"] == "noise"
        assert r.json()["Q"] == library["noise"].Q
        assert r.json()["energy_wh"] == pytest.approx(library["noise"].energy_wh, rel=1e-12)
    assert with_speed.json() == bare.json()
    given = client.post(
        "/v1/estimates",
        json={"trace": _json_trace(), "vehicle": VEHICLE, "Q": 3, "include_series": False},
    )
    assert given.status_code == 200 and given.json()["q_rule"] == "given"
    assert given.json()["Q"] == 3


@pytest.mark.parametrize(
    "extra, msg",
    [
        ({"Q": 4}, 'give Q=4 or auto_q "speed", not both'),
        ({"method": "two_point"}, 'method "two_point" has Q = 1'),
    ],
)
def test_json_conflicts_are_422_at_auto_q(client, extra, msg):
    body = {"trace": _json_trace(), "vehicle": VEHICLE, "auto_q": "speed", **extra}
    (err,) = _errors(client.post("/v1/estimates", json=body))
    assert err["loc"] == ["body", "auto_q"]
    assert msg in err["msg"]


def test_json_missing_speed_channel_is_422(client):
    body = {"trace": _json_trace(with_speed=False), "vehicle": VEHICLE, "auto_q": "speed"}
    (err,) = _errors(client.post("/v1/estimates", json=body))
    assert err["loc"] == ["body", "auto_q"]
    assert "the trace has no speed_mps channel" in err["msg"]
    assert "give the trace's speed_mps samples" in err["msg"]
    body["auto_q"] = "doppler"
    (err,) = _errors(client.post("/v1/estimates", json=body))
    assert err["loc"] == ["body", "auto_q"] and "'noise' or 'speed'" in err["msg"]


def test_openapi_documents_auto_q_and_q_rule(client):
    schema = client.get("/openapi.json").json()
    comps = schema["components"]["schemas"]
    assert comps["EstimateRequest"]["properties"]["auto_q"]["enum"] == ["noise", "speed"]
    assert comps["EstimateRequest"]["properties"]["auto_q"]["default"] == "noise"
    rule = comps["EstimateResponse"]["properties"]["q_rule"]
    assert set(rule["enum"]) == {"given", "noise", "speed", "none"}
    assert "q_rule" in comps["EstimateResponse"]["required"]
    form = schema["paths"]["/v1/estimates"]["post"]["requestBody"]["content"]
    assert form["multipart/form-data"]["schema"]["properties"]["auto_q"]["enum"] == [
        "noise",
        "speed",
    ]


# --------------------------------------------------------------------------------------------
# uploads
# --------------------------------------------------------------------------------------------
def test_nmea_upload_uses_rmc_speed(client):
    log = _nmea()
    trace = read_nmea(log)
    assert "speed_mps" in trace.channels
    # the reader's RMC speed is the simulated speed to the knot rounding
    np.testing.assert_allclose(trace.channels["speed_mps"], _drive()[3], atol=0.001 * KNOT_MPS)
    lib = estimate_trip_energy(trace, MODEL, q_reference="speed_mps")
    form = {"vehicle": json.dumps(VEHICLE), "auto_q": "speed", "include_series": "false"}
    r = client.post("/v1/estimates", files={"file": ("drive.nmea", log)}, data=form)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["q_rule"] == "speed" and out["Q"] == lib.Q
    np.testing.assert_allclose(out["energy_wh"], lib.energy_wh, rtol=1e-12)
    default = client.post(
        "/v1/estimates", files={"file": ("drive.nmea", log)}, data={"vehicle": json.dumps(VEHICLE)}
    )
    assert default.status_code == 200, default.text
    assert default.json()["q_rule"] == "noise"
    assert default.json()["Q"] == estimate_trip_energy(trace, MODEL).Q


@pytest.mark.parametrize(
    "name, payload, msg",
    [
        ("drive.gpx", _gpx, "GPX has no speed"),
        ("drive.nmea", lambda: _nmea(with_rmc_speed=False), "an NMEA log with an RMC speed"),
    ],
)
def test_upload_without_speed_is_422(client, name, payload, msg):
    form = {"vehicle": json.dumps(VEHICLE), "auto_q": "speed"}
    (err,) = _errors(client.post("/v1/estimates", files={"file": (name, payload())}, data=form))
    assert err["loc"] == ["body", "auto_q"]
    assert "the trace has no speed_mps channel" in err["msg"] and msg in err["msg"]


def test_upload_csv_speed_column_checked(client):
    t, lat, lon, speed, _ = _drive()
    speed = speed.copy()
    speed[7] = -1.0
    rows = "".join(
        ",".join(repr(float(x)) for x in row) + "\n" for row in zip(t, lat, lon, speed, strict=True)
    )
    csv = ("time_s,lat_deg,lon_deg,speed_mps\n" + rows).encode()
    form = {"vehicle": json.dumps(VEHICLE), "auto_q": "speed"}
    (err,) = _errors(client.post("/v1/estimates", files={"file": ("d.csv", csv)}, data=form))
    assert err["loc"] == ["body", "auto_q"] and "sample 7 is -1.0" in err["msg"]
    form["Q"] = "5"
    (err,) = _errors(client.post("/v1/estimates", files={"file": ("d.csv", csv)}, data=form))
    assert err["loc"] == ["body", "auto_q"] and "not both" in err["msg"]


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------
@pytest.fixture
def files(tmp_path):
    veh = tmp_path / "vehicle.json"
    veh.write_text(json.dumps(VEHICLE))
    nmea = tmp_path / "drive.nmea"
    nmea.write_bytes(_nmea())
    gpx = tmp_path / "drive.gpx"
    gpx.write_bytes(_gpx())
    return veh, nmea, gpx


def test_cli_auto_q_speed(files, capsys):
    veh, nmea, _ = files
    code = main(["estimate", str(nmea), "--vehicle", str(veh), "--auto-q", "speed", "--json"])
    out = capsys.readouterr().out
    assert code == 0
    res = json.loads(out)
    lib = estimate_trip_energy(read_nmea(nmea), MODEL, q_reference="speed_mps")
    assert res["q_rule"] == "speed" and res["Q"] == lib.Q
    np.testing.assert_allclose(res["energy_wh"], lib.energy_wh, rtol=1e-12)
    assert main(["estimate", str(nmea), "--vehicle", str(veh)]) == 0
    text = capsys.readouterr().out
    assert f"(Q = {estimate_trip_energy(read_nmea(nmea), MODEL).Q}, noise)" in text


@pytest.mark.parametrize(
    "which, extra, msg",
    [
        ("gpx", [], "--auto-q speed needs a speed_mps channel in drive.gpx"),
        ("nmea", ["--Q", "3"], "give --Q 3 or --auto-q speed, not both"),
        ("nmea", ["--method", "two_point"], "--method two_point has Q = 1"),
        ("nmea", ["--method", "can_speed"], "--method can_speed has none"),
    ],
)
def test_cli_auto_q_errors(files, capsys, which, extra, msg):
    veh, nmea, gpx = files
    path = gpx if which == "gpx" else nmea
    code = main(["estimate", str(path), "--vehicle", str(veh), "--auto-q", "speed", *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert msg in err and err.startswith("evplan estimate: error:")
