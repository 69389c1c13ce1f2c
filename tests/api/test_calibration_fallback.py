"""One answer through every door: the trials of ``evplan reproduce`` sent to
``POST /v1/calibrations`` and to ``evplan calibrate --trials`` give the reproduction's fit (Km
fixed at the fallback when the trials do not identify it, with the same note); trials whose
plain fit succeeds give that fit and no note; the shipped ``examples/trials.json`` gives the
example tractor back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose

from api.app import create_app
from api.cli import main
from api.services.calibrations import FALLBACK_KM_SOURCE
from energy_model.identification import identify_parameters
from energy_model.studies.reproduce import TABLE_FIT_KM, run_reproduction
from energy_model.vehicle import read_vehicle_file
from tests.api.test_app import calibration_request

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def reproduction():
    """The chapter-5 reproduction at the default seed: its per-trial means and its fit."""
    rep = run_reproduction()
    trials = [
        {
            "mean_speed_mps": t["mean_speed_mps"],
            "mean_power_w": t["power_w"]["electrical"],
            "terrain": t["terrain"],
        }
        for t in rep.trials
    ]
    return trials, rep.tables["5.2"]


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(None)) as c:
        yield c


@pytest.fixture(scope="module")
def http_reproduction(reproduction, client):
    trials, _ = reproduction
    r = client.post("/v1/calibrations", json={"trials": trials, "fallback_Km": TABLE_FIT_KM})
    assert r.status_code == 200, r.text
    return r.json()


def _cli_json(capsys, *argv) -> tuple[int, dict]:
    capsys.readouterr()
    code = main(["calibrate", *argv, "--json"])
    return code, json.loads(capsys.readouterr().out)


def _without_ids(doc: dict) -> dict:
    return {k: v for k, v in doc.items() if k not in ("vehicle_id", "version")}


def test_reproduction_trials_over_http_give_the_reproductions_fit(reproduction, http_reproduction):
    _, table = reproduction
    out = http_reproduction
    # the default seed's trials do not identify Km: the reproduction fixed it (Table 5.1 fit)
    assert table["Km"] == TABLE_FIT_KM and table["fit"].startswith("full fit failed")
    assert_allclose(out["Km"], table["Km"], rtol=1e-9)
    assert_allclose(out["Kv"], table["Kv"], rtol=1e-9)
    assert set(out["Kt"]) == set(table["Kt"])
    for terrain, kt in table["Kt"].items():
        assert_allclose(out["Kt"][terrain], kt, rtol=1e-9)
    for name, pair in table["confidence_intervals"].items():
        assert_allclose(out["confidence_intervals"][name], pair, rtol=1e-9)
    assert_allclose(out["residual_rms_w"], table["rmse_w"], rtol=1e-9)
    # the answer says Km was fixed: its interval is a point and `fixed` names it
    assert out["confidence_intervals"]["Km"] == [TABLE_FIT_KM, TABLE_FIT_KM]
    assert out["fixed"] == {"Km": TABLE_FIT_KM}
    # the same note, but for where the Km came from
    assert out["note"].replace(FALLBACK_KM_SOURCE, "fit of Table 5.1") == table["fit"]
    assert "not identifiable" in out["note"] and f"Km fixed at {TABLE_FIT_KM:.6g}" in out["note"]
    assert out["trials"] == 54 and len(out["residuals_w"]) == 54


def test_reproduction_trials_on_the_command_line_give_the_http_answer(
    reproduction, http_reproduction, tmp_path, capsys
):
    trials, _ = reproduction
    path = tmp_path / "trials.json"
    path.write_text(json.dumps({"trials": trials}), encoding="utf-8")
    code, cli = _cli_json(capsys, "--trials", str(path), "--fallback-km", repr(TABLE_FIT_KM))
    assert code == 0
    assert cli == _without_ids(http_reproduction)


def test_reproduction_trials_without_a_fallback_km_say_which_field_to_give(reproduction, client):
    trials, _ = reproduction
    r = client.post("/v1/calibrations", json={"trials": trials})
    assert r.status_code == 422
    (error,) = r.json()["detail"]
    assert error["loc"] == ["body", "fallback_Km"]
    assert "maximum number of function evaluations" in error["msg"]
    assert "give fallback_Km" in error["msg"] and f"{TABLE_FIT_KM:.6g}" in error["msg"]


def test_trials_whose_plain_fit_succeeds_have_no_note(client, tmp_path, capsys):
    body = calibration_request(noise_w=0.5)
    trials = body["trials"]
    plain = identify_parameters(
        [t["mean_speed_mps"] for t in trials],
        [t["mean_power_w"] for t in trials],
        [t["terrain"] for t in trials],
    )
    # a fallback Km far from the truth changes nothing when it is not needed
    r = client.post("/v1/calibrations", json={**body, "fallback_Km": 5.0})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["note"] is None and out["fixed"] is None
    assert_allclose([out["Km"], out["Kv"]], [plain.Km, plain.Kv], rtol=1e-12)
    for terrain, kt in plain.Kt.items():
        assert_allclose(out["Kt"][terrain], kt, rtol=1e-12)
    for name, pair in plain.confidence_intervals.items():
        assert_allclose(out["confidence_intervals"][name], pair, rtol=1e-12)
    assert out["confidence_intervals"]["Km"][0] < out["confidence_intervals"]["Km"][1]
    path = tmp_path / "trials.json"
    path.write_text(json.dumps(body), encoding="utf-8")
    code, cli = _cli_json(capsys, "--trials", str(path), "--fallback-km", "5")
    assert code == 0 and cli == _without_ids(out)


def test_shipped_example_trials_give_the_example_tractor_back(client, tmp_path, capsys):
    body = json.loads((EXAMPLES / "trials.json").read_text(encoding="utf-8"))
    tractor, _ = read_vehicle_file(EXAMPLES / "tractor.json")
    r = client.post("/v1/calibrations", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["note"] is None and out["fixed"] is None
    assert out["vehicle_id"] == body["store_as"] and out["version"] == 1
    ci = out["confidence_intervals"]
    # the tractor the trials were made from lies inside every 95 % interval
    assert ci["Km"][0] <= tractor.Km <= ci["Km"][1]
    assert ci["Kv"][0] <= tractor.Kv <= ci["Kv"][1]
    for terrain, kt in tractor.Kt.items():
        assert ci[f"Kt[{terrain}]"][0] <= kt <= ci[f"Kt[{terrain}]"][1]
    # and the calibrated vehicle's power over the trials' speeds is the tractor's within 2 %
    vehicle = out["vehicle"]
    assert vehicle["mass_kg"] == body["vehicle"]["mass_kg"]
    speeds = np.linspace(1.0, 5.0, 9)
    for terrain, kt in tractor.Kt.items():
        f_true = tractor.Kv * speeds**2 + kt
        f_fit = vehicle["Kv"] * speeds**2 + vehicle["Kt"][terrain]
        p_true = tractor.Km * f_true**2 + f_true * speeds
        p_fit = vehicle["Km"] * f_fit**2 + f_fit * speeds
        assert_allclose(p_fit, p_true, rtol=0.02)
    # the command line reads the same file (store_as ignored) and answers the same
    code, cli = _cli_json(capsys, "--trials", str(EXAMPLES / "trials.json"))
    assert code == 0
    assert cli == _without_ids(out)
    out_path = tmp_path / "vehicle.json"
    assert (
        main(["calibrate", "--trials", str(EXAMPLES / "trials.json"), "--out", str(out_path)]) == 0
    )
    assert read_vehicle_file(out_path)[0].Kt == out["vehicle"]["Kt"]


def test_fallback_km_is_checked_and_is_for_trials_only(client):
    trials = calibration_request()["trials"]
    r = client.post("/v1/calibrations", json={"trials": trials, "fallback_Km": -1.0})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"][-1] == "fallback_Km"
    series = {"time_s": [0, 1, 2], "lat_deg": [0, 0, 0], "lon_deg": [0, 1e-5, 2e-5]}
    series["power_w"] = [1.0, 1.0, 1.0]
    r = client.post(
        "/v1/calibrations",
        json={
            "series": [series],
            "vehicle": {"mass_kg": 50, "drivetrain_efficiency": 0.8},
            "fallback_Km": 0.1,
        },
    )
    assert r.status_code == 422
    assert "fallback_Km applies to trials" in r.text


def test_unidentifiable_trials_on_the_command_line_are_one_json_error(tmp_path, capsys):
    # one speed per terrain: no fallback Km separates Kv from Kt
    trials = [
        {"mean_speed_mps": 0.5, "mean_power_w": p, "terrain": t}
        for t, p in (("grass", 80.0), ("grass", 81.0), ("gravel", 60.0), ("gravel", 61.0))
    ]
    path = tmp_path / "trials.json"
    path.write_text(json.dumps({"trials": trials, "fallback_Km": 0.5}), encoding="utf-8")
    code, err = _cli_json(capsys, "--trials", str(path))
    assert code == 2 and err["command"] == "calibrate"
    assert "not identifiable" in err["error"] and "fallback" in err["error"]
    code, err = _cli_json(capsys, "--trials", str(tmp_path / "missing.json"))
    assert code == 2 and "no such file" in err["error"]
    code, err = _cli_json(capsys, "--trials", str(path), "--lab")
    assert code == 2 and "--lab" in err["error"]
