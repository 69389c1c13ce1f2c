"""evplan fleet estimate|observe, evplan route-batch and evplan scenario run on Dask: the same
output in this process, on a local cluster and on an existing scheduler."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from api.cli import main
from energy_model.fleet import estimate_trips, read_table
from energy_model.io import write_csv_trace
from energy_model.studies.fleet_simulation import synthetic_vehicle_day
from planner import grid_network, grid_queries, plan_many

from ..dask_support import two_worker_cluster

EXAMPLES = Path(__file__).resolve().parents[2] / "scenarios" / "examples"
VEHICLE = {
    "Km": 2.78e-5,
    "Kv": 1.946,
    "Kt": {"farm_track": 1661.4},
    "mass_kg": 3200.0,
    "drivetrain_efficiency": 0.85,
    "regen_efficiency": 0.5,
    "auxiliary_power_w": 800.0,
    "cruise_speed_mps": 5.0,
}


@pytest.fixture(scope="module")
def cluster():
    with two_worker_cluster() as (client, cluster):
        yield client, cluster.scheduler_address


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("logs")
    for i in range(4):
        tr = synthetic_vehicle_day(i, day_s=1200.0, trip_s=(150, 250), gap_s=(120, 200))
        write_csv_trace(tr, root / f"tractor_{i}.csv")
    (root / "empty.csv").write_text("")
    vehicle = root.parent / "tractor.json"
    vehicle.write_text(json.dumps(VEHICLE))
    return root, vehicle


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_fleet_estimate_same_table_in_process_and_on_the_scheduler(logs, cluster, tmp_path, capsys):
    root, vehicle = logs
    client, address = cluster
    base = ["fleet", "estimate", root, "--vehicle", vehicle, "--json"]
    code, out, err = _run([*base, "--out", tmp_path / "a.parquet", "--workers", 0], capsys)
    assert code == 0, err
    summary = json.loads(out)
    code, out2, err = _run([*base, "--out", tmp_path / "b.parquet", "--scheduler", address], capsys)
    assert code == 0, err
    prefixes = client.run_on_scheduler(lambda dask_scheduler: sorted(dask_scheduler.task_prefixes))
    assert "estimate_source" in prefixes
    a, b = read_table(tmp_path / "a.parquet"), read_table(tmp_path / "b.parquet")
    assert a == b
    want = estimate_trips(root, VEHICLE)
    assert [r["energy_wh"] for r in a] == [r["energy_wh"] for r in want]
    assert summary["failed"] == 1 and "empty.csv" in summary["errors"][0]
    assert summary["trips"] == sum(1 for r in want if r["trip"] is not None)
    np.testing.assert_allclose(
        summary["energy_wh"], sum(r["energy_wh"] for r in want if not r["error"]), rtol=1e-12
    )
    assert json.loads(out2) == dict(summary, out=str(tmp_path / "b.parquet"))


def test_fleet_estimate_on_a_local_cluster_and_from_the_environment(
    logs, cluster, tmp_path, capsys, monkeypatch
):
    root, vehicle = logs
    _client, address = cluster
    args = ["fleet", "estimate", root, "--vehicle", vehicle, "--quiet"]
    code, _, err = _run([*args, "--out", tmp_path / "local.csv", "--workers", 1], capsys)
    assert code == 0, err
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", address)
    code, out, err = _run([*args, "--out", tmp_path / "env.csv"], capsys)
    assert code == 0, err
    assert "trips" in out
    assert (tmp_path / "local.csv").read_bytes() == (tmp_path / "env.csv").read_bytes()


def test_vehicles_map_and_bad_options_are_named(logs, tmp_path, capsys):
    root, vehicle = logs
    heavy = dict(VEHICLE, mass_kg=8000.0)
    (tmp_path / "map.json").write_text(json.dumps({"tractor_0": heavy, "tractor_1": "t.json"}))
    (tmp_path / "t.json").write_text(json.dumps(VEHICLE))
    out = tmp_path / "m.parquet"
    code, _, err = _run(
        ["fleet", "estimate", root, "--vehicles", tmp_path / "map.json", "--vehicle", vehicle,
         "--out", out, "--workers", 0, "--quiet"], capsys)  # fmt: skip
    assert code == 0, err
    rows = read_table(out)
    want = estimate_trips([root / "tractor_0.csv"], heavy)
    got = [r["energy_wh"] for r in rows if r["vehicle_id"] == "tractor_0"]
    np.testing.assert_allclose(got, [r["energy_wh"] for r in want], rtol=1e-12)
    cases = [
        (["--out", out], "--vehicle or --vehicles"),
        (["--vehicle", vehicle, "--out", out, "--gap-s", "0"], "--gap-s"),
        (["--vehicle", vehicle, "--out", out, "--workers", "-1"], "--workers"),
        (["--vehicle", vehicle, "--out", out, "--scheduler", "nohost"], "scheduler"),
        (["--vehicle", tmp_path / "missing.json", "--out", out], "--vehicle"),
    ]
    for extra, text in cases:
        code, _, err = _run(["fleet", "estimate", root, *extra], capsys)
        assert code == 2 and text in err and "Traceback" not in err


def test_fleet_observe_writes_records_the_planner_loads(cluster, tmp_path, capsys):
    from planner.fleet_observations import load_observations
    from planner.network import load_network

    from ..planner.test_fleet_observations import ROUTES, _drive, _square_network
    from ..planner.test_fleet_observations import VEHICLE as CAR

    spec = _square_network()
    net = load_network(spec)
    for v in range(3):
        tr = _drive(net, ROUTES[v % 2], 1000.0, np.random.default_rng(v))
        write_csv_trace(tr, tmp_path / f"car{v}.csv")
    (tmp_path / "net.json").write_text(json.dumps(spec))
    (tmp_path / "car.json").write_text(json.dumps(CAR))
    _client, address = cluster
    argv = ["fleet", "observe", tmp_path, "--network", tmp_path / "net.json",
            "--vehicle", tmp_path / "car.json", "--json"]  # fmt: skip
    code, out, err = _run([*argv, "--out", tmp_path / "obs.json", "--scheduler", address], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["traversals"] == 9 and summary["edges"] == 6
    code, _, err = _run([*argv, "--out", tmp_path / "serial.json", "--workers", 0], capsys)
    assert code == 0, err
    doc = json.loads((tmp_path / "obs.json").read_text())
    assert doc["records"] == json.loads((tmp_path / "serial.json").read_text())["records"]
    store = load_observations(tmp_path / "obs.json")
    assert len(store) == 6 and sum(r["count"] for r in doc["records"]) == 9
    # the file is the body of POST /v1/networks/{id}/observations; twice is the merge of both
    from fastapi.testclient import TestClient

    from api.app import create_app

    with TestClient(create_app(None)) as http:
        assert http.put("/v1/networks/sq", json=spec).status_code in (200, 201)
        for version in (1, 2):
            r = http.post("/v1/networks/sq/observations", json=doc)
            assert r.status_code == 200, r.text
            assert r.json()["traversals"] == 9 and r.json()["version"] == version
        stored = http.get("/v1/networks/sq/observations").json()["records"]
        bad = {"records": [dict(doc["records"][0], payload_bin_kg=100.0)]}
        r = http.post("/v1/networks/sq/observations", json=bad)
        assert r.status_code == 422 and "payload_bin_kg" in r.text
        r = http.post("/v1/networks/sq/observations", json={**doc, "traces": []})
        assert r.status_code == 422
    for a, b in zip(stored, doc["records"], strict=True):
        assert a["count"] == 2 * b["count"]
        np.testing.assert_allclose(a["mean_energy_wh"], b["mean_energy_wh"], rtol=1e-12)
        np.testing.assert_allclose(a["m2_wh2"], 2 * b["m2_wh2"], rtol=1e-9, atol=1e-9)


def test_route_batch_answers_each_line_in_order(cluster, tmp_path, capsys):
    spec = grid_network(10)
    (tmp_path / "grid.json").write_text(json.dumps(spec))
    vehicle = spec["vehicle"]
    queries = [
        {"id": k, "vehicle": vehicle, "origin": o, "destination": d}
        for k, (o, d) in enumerate(grid_queries(10, 30))
    ]
    lines = [json.dumps(q) for q in queries]
    lines.insert(4, "{not json")
    lines.insert(9, json.dumps({"vehicle": vehicle, "origin": "0", "destination": "nowhere"}))
    lines.insert(12, "[1, 2]")
    (tmp_path / "q.jsonl").write_text("\n".join(lines) + "\n\n")
    _client, address = cluster
    argv = ["route-batch", tmp_path / "q.jsonl", "--network", tmp_path / "grid.json", "--json"]
    code, out, err = _run([*argv, "--out", tmp_path / "a.jsonl", "--scheduler", address], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["queries"] == len(lines) and summary["errors"] == 3
    answers = [json.loads(x) for x in (tmp_path / "a.jsonl").read_text().splitlines()]
    assert len(answers) == len(lines)
    assert answers[4]["line"] == 5 and "not valid JSON" in answers[4]["error"]
    assert answers[9]["line"] == 10 and answers[9]["field"] == "destination"
    assert answers[12]["line"] == 13 and "expected a JSON object" in answers[12]["error"]
    good = [a for a in answers if "id" in a]
    assert [a["id"] for a in good] == list(range(len(queries)))
    assert good == plan_many(queries, spec)
    code, _, err = _run([*argv, "--out", tmp_path / "s.jsonl", "--workers", 0], capsys)
    assert code == 0, err
    assert (tmp_path / "s.jsonl").read_bytes() == (tmp_path / "a.jsonl").read_bytes()


def test_scenario_run_on_the_scheduler_equals_serial(cluster, tmp_path, capsys):
    _client, address = cluster
    farm = EXAMPLES / "farm.toml"
    code, out, err = _run(["scenario", "run", farm, "--out", tmp_path / "s", "--json"], capsys)
    assert code == 0, err
    argv = ["scenario", "run", farm, "--out", tmp_path / "d", "--json", "--scheduler", address]
    code, out2, err = _run(argv, capsys)
    assert code == 0, err
    assert json.loads(out)["rows"] == json.loads(out2)["rows"]
    a = (tmp_path / "s" / "results.csv").read_bytes()
    assert a == (tmp_path / "d" / "results.csv").read_bytes()
