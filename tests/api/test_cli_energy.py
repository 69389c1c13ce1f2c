"""`evplan validate`, `evplan estimate`, `evplan calibrate` on a small MOTIVES subset."""

from __future__ import annotations

import json

import pytest

from api.cli import main

METHODS = ("gnss_proposed", "gnss_two_point", "gnss_unbiased", "can_speed", "wh_per_km")


def _run(capsys, argv):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def vehicle_file(motives_dir, tmp_path_factory):
    path = tmp_path_factory.mktemp("veh") / "vehicle.json"
    code = main(["calibrate", "--motives", str(motives_dir), "--trips", "3", "--out", str(path)])
    assert code == 0
    return path


def test_validate_motives_json_shape(capsys, motives_dir, tmp_path):
    png = tmp_path / "val.png"
    argv = ["validate", "motives", "--data", str(motives_dir), "--json", "--trips", "4"]
    argv += ["--folds", "2", "--no-source-comparison", "--plot", str(png)]
    code, out, _ = _run(capsys, argv)
    assert code == 0
    lines = out.strip().splitlines()
    assert len(lines) == 1  # exactly one JSON object
    res = json.loads(lines[0])
    assert res["trips"] == 4 and res["folds"] == 2
    assert set(METHODS) <= set(res["methods"])
    for name in METHODS:
        assert set(res["methods"][name]) >= {
            "median_accuracy_pct",
            "mean_accuracy_pct",
            "worst_accuracy_pct",
        }
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_validate_needs_data(capsys, monkeypatch, tmp_path):
    monkeypatch.delenv("EVPLAN_MOTIVES", raising=False)
    code, _, err = _run(capsys, ["validate", "motives", "--json"])
    assert code == 2 and "--data DIR is required" in err and "EVPLAN_MOTIVES" in err
    code, _, err = _run(capsys, ["validate", "gsdc", "--data", str(tmp_path / "nope")])
    assert code == 2 and "not a directory" in err
    code, _, err = _run(capsys, ["validate", "motives", "--data", str(tmp_path)])
    assert code == 2 and "trips" in err


def test_calibrate_writes_planner_vehicle(vehicle_file, capsys, motives_dir):
    from energy_model.vehicle import Vehicle, parse_vehicle

    data = json.loads(vehicle_file.read_text())
    assert set(data) == {
        "Km",
        "Kv",
        "Kt",
        "mass_kg",
        "drivetrain_efficiency",
        "regen_efficiency",
        "auxiliary_power_w",
        "rotating_mass_factor",
        "cruise_speed_mps",
    }
    assert set(data["Kt"]) == {"road"} and data["mass_kg"] == 1919.0
    assert data["rotating_mass_factor"] == 1.0 and data["cruise_speed_mps"] == 10.0
    # The file is the one Vehicle, as every interface reads it.
    assert isinstance(parse_vehicle(data), Vehicle)
    assert parse_vehicle(data).model_dump(exclude_none=True) == data
    code, out, _ = _run(capsys, ["calibrate", "--motives", str(motives_dir), "--trips", "2",
                                 "--json"])  # fmt: skip
    assert code == 0
    res = json.loads(out)
    assert res["source"] == "road" and res["n_units"] == 2
    assert set(res["ci95"]) == set(res["parameters"])
    assert "mass_kg" in res["identifiability"]


def test_calibrate_errors(capsys, monkeypatch, tmp_path):
    monkeypatch.delenv("EVPLAN_MOTIVES", raising=False)
    code, _, err = _run(capsys, ["calibrate"])
    assert code == 2 and "--motives DIR is required" in err
    code, _, err = _run(capsys, ["calibrate", "--motives", str(tmp_path), "--lab"])
    assert code == 2 and "lab" in err


def test_estimate_trip(vehicle_file, capsys, motives_dir):
    trip = motives_dir / "trips" / "050.csv.gz"
    code, out, _ = _run(
        capsys, ["estimate", str(trip), "--vehicle", str(vehicle_file), "--json",
                 "--gnss-lag-s", "0.13"]
    )  # fmt: skip
    assert code == 0
    res = json.loads(out)
    measured = 1975.0  # manifest energy_wh_vi of trip 050
    assert abs(res["energy_wh"] - measured) / measured < 0.15
    assert res["method"] == "proposed" and res["Q"] >= 1
    assert res["average_power_w"] == pytest.approx(res["energy_wh"] * 3600 / res["duration_s"])
    code, out, _ = _run(capsys, ["estimate", str(trip), "--vehicle", str(vehicle_file)])
    assert code == 0 and "energy" in out and "Wh" in out
    for method in ("proposed", "unbiased", "two_point", "can_speed"):
        argv = ["estimate", str(trip), "--vehicle", str(vehicle_file), "--json"]
        code, out, _ = _run(capsys, [*argv, "--motives-settings", "--method", method])
        assert code == 0
        res = json.loads(out)
        assert res["method"] == method
        if method != "two_point":
            assert abs(res["energy_wh"] - measured) / measured < 0.10, method


def test_estimate_errors(vehicle_file, capsys, motives_dir, tmp_path):
    trip = motives_dir / "trips" / "050.csv.gz"
    code, _, err = _run(capsys, ["estimate", str(tmp_path / "x.csv"), "--vehicle",
                                 str(vehicle_file)])  # fmt: skip
    assert code == 2 and "TRACE: file not found" in err
    code, _, err = _run(capsys, ["estimate", str(trip), "--vehicle", str(tmp_path / "v.json")])
    assert code == 2 and f"{tmp_path / 'v.json'}: vehicle file not found" in err
    bad = tmp_path / "bad.json"
    bad.write_text('{"Km": 1e-4, "Kv": 0.4}')
    code, _, err = _run(capsys, ["estimate", str(trip), "--vehicle", str(bad)])
    assert code == 2 and f"{bad}: vehicle.Kt: Field required (and 2 more problems)" in err
    bad.write_text(json.dumps({**json.loads(vehicle_file.read_text()), "Km": float("nan")}))
    code, _, err = _run(capsys, ["estimate", str(trip), "--vehicle", str(bad)])
    assert code == 2 and f"{bad}: vehicle.Km: Input should be a finite number" in err
    bad.write_text("{not json")
    code, _, err = _run(capsys, ["estimate", str(trip), "--vehicle", str(bad)])
    assert code == 2 and f"{bad}: not valid JSON" in err
    code, _, err = _run(capsys, ["estimate", str(trip), "--vehicle", str(vehicle_file),
                                 "--Q", "0"])  # fmt: skip
    assert code == 2 and "--Q" in err


def test_calibrate_lab_json(capsys, motives_dir):
    code, out, _ = _run(capsys, ["calibrate", "--motives", str(motives_dir), "--lab", "--json"])
    assert code == 0
    res = json.loads(out)
    assert res["source"] == "lab" and res["n_units"] == 34
    # The dynamometer's aerodynamic road-load coefficient C = 0.0235 N/(km/h)^2 at the wheel.
    kv_wheel = res["parameters"]["Kv"] * res["parameters"]["drivetrain_efficiency"]
    assert kv_wheel == pytest.approx(0.0235 * 3.6**2, rel=0.10)


def test_validate_gsdc_json(capsys, gsdc_dir):
    code, out, _ = _run(capsys, ["validate", "gsdc", "--data", str(gsdc_dir), "--json"])
    assert code == 0
    lines = out.strip().splitlines()
    assert len(lines) == 1
    res = json.loads(lines[0])
    assert res["pairs"] >= 1 and res["results"]


def test_calibration_result_carries_its_speed_scale(capsys, motives_dir, tmp_path):
    """`calibrate --json` reports gnss_speed_scale; as --vehicle it is applied by estimate,
    equal to passing --speed-scale by hand and to the library call with speed_scale."""
    from energy_model.calibration import calibrate
    from energy_model.io.motives import list_motives_trips, read_motives_trip
    from energy_model.trip_energy import MOTIVES_SETTINGS, estimate_trip_energy

    code, out, _ = _run(capsys, ["calibrate", "--motives", str(motives_dir), "--trips", "3",
                                 "--json"])  # fmt: skip
    assert code == 0
    res = json.loads(out)
    files = list(list_motives_trips(motives_dir).values())[:3]
    cal = calibrate([read_motives_trip(p) for p in files])
    assert res["gnss_speed_scale"] == pytest.approx(cal.gnss_speed_scale, rel=1e-12)
    assert 0.97 < res["gnss_speed_scale"] < 1.0
    full = tmp_path / "calibration.json"
    full.write_text(out)
    trip = motives_dir / "trips" / "050.csv.gz"
    argv = ["estimate", str(trip), "--json", "--motives-settings"]
    code, out, _ = _run(capsys, [*argv, "--vehicle", str(full)])
    assert code == 0
    auto = json.loads(out)
    assert auto["speed_scale"] == pytest.approx(cal.gnss_speed_scale)
    code, out, _ = _run(capsys, [*argv, "--vehicle", str(full), "--speed-scale", "1"])
    plain = json.loads(out)
    assert plain["speed_scale"] == 1.0 and plain["energy_wh"] != auto["energy_wh"]
    lib = estimate_trip_energy(
        read_motives_trip(trip), cal.vehicle, speed_scale=cal.gnss_speed_scale, **MOTIVES_SETTINGS
    )
    assert auto["energy_wh"] == pytest.approx(lib.energy_wh, rel=1e-9)
    code, _, err = _run(capsys, [*argv, "--vehicle", str(full), "--speed-scale", "3"])
    assert code == 2 and "--speed-scale" in err
    code, _, err = _run(capsys, ["estimate", str(trip), "--vehicle", str(full), "--method",
                                 "can_speed", "--speed-scale", "0.98"])  # fmt: skip
    assert code == 2 and "can_speed" in err
