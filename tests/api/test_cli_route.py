"""``evplan route`` and ``evplan scenario`` on small inputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from api.cli import main

VEHICLE = {
    "Km": 1e-4,
    "Kv": 0.5,
    "Kt": {"track": 900.0, "grass": 1800.0},
    "mass_kg": 2000.0,
    "drivetrain_efficiency": 0.9,
    "regen_efficiency": 0.6,
    "auxiliary_power_w": 300.0,
}
# A square A-B-C-D with a hill at C and a slow charger at B.
NETWORK = {
    "nodes": [
        {"id": "A", "x_m": 0.0, "y_m": 0.0, "elevation_m": 0.0},
        {"id": "B", "x_m": 1000.0, "y_m": 0.0, "elevation_m": 5.0},
        {"id": "C", "x_m": 1000.0, "y_m": 1000.0, "elevation_m": 40.0},
        {"id": "D", "x_m": 0.0, "y_m": 1000.0, "elevation_m": 10.0},
    ],
    "edges": [
        {"source": s, "target": t, "length_m": 1000.0, "terrain": terr, "speed_mps": v}
        for a, b, terr, v in (
            ("A", "B", "track", 8.0),
            ("B", "C", "track", 6.0),
            ("C", "D", "grass", 3.0),
            ("D", "A", "grass", 3.0),
        )
        for s, t in ((a, b), (b, a))
    ],
    "chargers": [{"node": "B", "power_w": 7000.0}],
}


def _query(**kw):
    q = {
        "vehicle": VEHICLE,
        "battery": {"capacity_wh": 2000.0, "soc_initial": 0.9, "soc_min": 0.1},
        "origin": "A",
        "destination": "C",
        "objective": "time",
        "payload_kg": 100.0,
    }
    q.update(kw)
    return q


@pytest.fixture
def files(tmp_path):
    net = tmp_path / "net.json"
    net.write_text(json.dumps(NETWORK))
    return tmp_path, net


def _write(path: Path, obj) -> Path:
    path.write_text(json.dumps(obj))
    return path


@pytest.mark.parametrize(
    ("query_kw", "feasible", "stops"),
    [
        ({}, True, 0),
        ({"objective": "energy"}, True, 0),
        ({"battery": {"capacity_wh": 1000.0, "soc_initial": 0.45, "soc_min": 0.1}}, True, 1),
        ({"battery": {"capacity_wh": 50.0, "soc_initial": 0.5, "soc_min": 0.4}}, False, 0),
    ],
)
def test_route_json_equals_library(files, capsys, query_kw, feasible, stops):
    from planner import load_network, plan

    tmp, net = files
    q = _query(**query_kw)
    qfile = _write(tmp / "q.json", q)
    expected = plan(q, network=load_network(NETWORK)).model_dump()
    assert expected["feasible"] is feasible and len(expected["charging_stops"]) == stops
    rc = 0 if expected["feasible"] else 1
    assert main(["route", str(qfile), "--network", str(net), "--json"]) == rc
    out = json.loads(capsys.readouterr().out)
    assert out == json.loads(json.dumps(expected))
    # the network inline and as a path relative to the query give the same answer
    _write(tmp / "q2.json", dict(q, network=NETWORK))
    assert main(["route", str(tmp / "q2.json"), "--json"]) == rc
    assert json.loads(capsys.readouterr().out) == out
    _write(tmp / "q3.json", dict(q, network="net.json"))
    assert main(["route", str(tmp / "q3.json"), "--json"]) == rc
    assert json.loads(capsys.readouterr().out) == out


def test_route_human_output(files, capsys):
    tmp, net = files
    q = _query(battery={"capacity_wh": 1000.0, "soc_initial": 0.45, "soc_min": 0.1})
    qfile = _write(tmp / "q.json", q)
    assert main(["route", str(qfile), "--network", str(net)]) == 0
    out = capsys.readouterr().out
    from planner import load_network, plan

    ans = plan(q, network=load_network(NETWORK))
    assert ans.feasible and [s.node for s in ans.charging_stops] == ["B"]
    assert " -> ".join(ans.path) in out
    assert f"Energy drawn  {ans.energy_wh / 1000:.3f} kWh" in out
    assert "Charging stops:" in out and "SoC in" in out
    assert any(line.split()[:1] == ["B"] for line in out.splitlines())


@pytest.mark.parametrize(
    ("change", "expect"),
    [
        ({"origin": "Z"}, "unknown node 'Z'"),
        ({"vehicle": dict(VEHICLE, Kt={"track": 900.0})}, "terrain 'grass'"),
        ({"payload_kg": -5.0}, "payload_kg"),
        ({"objective": "fastest"}, "objective"),
        ({"vehicle": {k: v for k, v in VEHICLE.items() if k != "Km"}}, "vehicle.Km"),
    ],
)
def test_route_errors_are_one_line_exit_2(files, capsys, change, expect):
    tmp, net = files
    qfile = _write(tmp / "q.json", _query(**change))
    assert main(["route", str(qfile), "--network", str(net)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert err.startswith("evplan route: error: ")
    assert expect in err


@pytest.mark.parametrize(
    ("setup", "expect"),
    [
        (lambda tmp: tmp / "absent.json", "query file not found"),
        (
            lambda tmp: (
                (tmp / "bad.json").write_text('{"origin": "A",\n  oops}') and tmp / "bad.json"
            ),
            "bad.json:2: invalid JSON",
        ),
        (lambda tmp: _write(tmp / "nonet.json", _query()), "the query has no network"),
    ],
)
def test_route_bad_files(tmp_path, capsys, setup, expect):
    qfile = setup(tmp_path)
    assert main(["route", str(qfile)]) == 2
    err = capsys.readouterr().err
    assert expect in err and err.count("\n") == 1


def test_route_bad_network_file(files, capsys):
    tmp, _ = files
    qfile = _write(tmp / "q.json", _query())
    bad = _write(
        tmp / "badnet.json",
        {
            "nodes": [{"id": "A", "x_m": 0, "y_m": 0}],
            "edges": [{"source": "A", "target": "Q", "length_m": 1.0, "terrain": "track"}],
        },
    )
    assert main(["route", str(qfile), "--network", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "badnet.json" in err and "'Q'" in err


def test_scenario_cli_json_and_errors(tmp_path, capsys):
    from tests.scenarios.test_scenario import SCENARIO

    (tmp_path / "net.json").write_text(json.dumps(NETWORK))
    text = SCENARIO.replace('destination = "C"', 'destination = "C"').replace(
        "[vehicle.Kt]\ntrack = 900.0", "[vehicle.Kt]\ntrack = 900.0\ngrass = 1800.0"
    )
    scen = tmp_path / "s.toml"
    scen.write_text(text)
    out_dir = tmp_path / "out"
    assert main(["scenario", "run", str(scen), "--out", str(out_dir), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["rows"]) == 8
    assert Path(data["files"]["csv"]).exists()
    assert json.loads((out_dir / "results.json").read_text())["rows"] == data["rows"]
    assert main(["scenario", "check", str(scen)]) == 0
    assert "8 plans" in capsys.readouterr().out
    scen.write_text(text.replace("soc_initial = [0.3, 0.9]", "soc_initial = [0.3, 'x']"))
    assert main(["scenario", "run", str(scen), "--out", str(out_dir)]) == 2
    err = capsys.readouterr().err
    line = next(i for i, s in enumerate(scen.read_text().splitlines(), 1) if "'x'" in s)
    assert err.startswith(f"evplan scenario: error: s.toml:{line}: sweep.soc_initial: ")


def test_bundled_route_example(capsys):
    from planner import load_network, plan

    scen = Path(__file__).resolve().parents[2] / "scenarios" / "examples"
    assert main(["route", str(scen / "mine_route.json"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    q = json.loads((scen / "mine_route.json").read_text())
    q.pop("network")
    expected = plan(q, network=load_network(scen / "mine_network.json")).model_dump()
    assert out == json.loads(json.dumps(expected))
    # loaded out of the pit from 25 % SoC (reserve 20 %): a top-up at the pit charger
    assert out["feasible"] and [s["node"] for s in out["charging_stops"]] == ["pit"]
    assert out["path"][0] == "pit" and out["path"][-1] == "crusher"
