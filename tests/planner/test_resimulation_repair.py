"""The re-simulation of a chosen walk repairs rounding at the reserve, however often it occurs.

A walk may arrive at the reserve at many chargers (every stop charging just enough for the
next stretch): each arrival can come out a rounding error below ``soc_min``. The repair raises
the stop before each such arrival by its deficit; it had repaired at most eight arrivals and
then refused a feasible walk (a 120 x 120 grid query with curved chargers failed with
"internal: the chosen walk failed its exact re-simulation"). A real deficit stays a fault of
the planner, answered as a server error, not as a fault of the request.
"""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

import planner
import planner.search as search
from energy_model.vehicle import Battery, Vehicle
from planner import charger_table, load_network
from planner.energy import edge_energy_wh, edge_time_s
from planner.errors import PlannerFault

N = 30  # nodes on the line, a charger on each


def _line():
    nodes = [{"id": f"n{i}", "x_m": 1000.0 * i, "y_m": 0.0} for i in range(N)]
    edges = [
        {"source": f"n{i}", "target": f"n{i + 1}", "terrain": "track", "speed_mps": 8.0}
        for i in range(N - 1)
    ]
    chargers = [{"node": f"n{i}", "power_w": 50_000.0} for i in range(N)]
    net = load_network({"nodes": nodes, "edges": edges, "chargers": chargers})
    vehicle = Vehicle(
        Km=1e-4, Kv=0.5, Kt={"track": 900.0}, mass_kg=2000.0, drivetrain_efficiency=0.9
    )
    battery = Battery(capacity_wh=3000.0, soc_initial=0.2, soc_min=0.1, soc_max=0.95)
    e, tau = edge_energy_wh(net, vehicle), edge_time_s(net, vehicle)
    edges_of_walk = [net.edge_index[(f"n{i}", f"n{i + 1}")] for i in range(N - 1)]
    return net, e, tau, charger_table(net, battery.capacity_wh), battery, edges_of_walk


def _just_short(e, battery, edges, short_wh):
    """Stops at every position charging to the reserve plus the next edge, less short_wh."""
    smin = battery.soc_min * battery.capacity_wh
    return {i: smin + float(e[k]) - short_wh for i, k in enumerate(edges)}


def test_many_arrivals_a_rounding_error_below_the_reserve_are_all_repaired():
    net, e, tau, chargers, battery, edges = _line()
    stops = _just_short(e, battery, edges, 1e-11)
    smin = battery.soc_min * battery.capacity_wh
    before = search.simulate_walk(net, e, tau, chargers, battery, edges, dict(stops))
    short = [i for i, s in enumerate(before["soc_wh"]) if s < smin]
    assert len(short) > 20  # far more than the eight the repair used to manage
    repaired = dict(stops)
    sim = search._repair_and_simulate(net, e, tau, chargers, battery, edges, repaired)
    assert sim["feasible"] and min(sim["soc_wh"]) >= smin
    raised = {p for p in stops if repaired[p] > stops[p]}
    assert raised == {i - 1 for i in short}  # the stop before each short arrival, no other
    assert max(repaired[p] - stops[p] for p in stops) < 1e-9 * battery.capacity_wh


def test_a_real_deficit_is_a_fault_of_the_planner():
    net, e, tau, chargers, battery, edges = _line()
    stops = _just_short(e, battery, edges, 1e-3 * battery.capacity_wh)
    with pytest.raises(PlannerFault, match="failed its exact re-simulation"):
        search._repair_and_simulate(net, e, tau, chargers, battery, edges, stops)


def test_a_fault_of_the_planner_is_a_server_error_over_http(monkeypatch):
    from api.app import create_app
    from tests.api.test_app import small_network, vehicle

    def broken(*args, **kwargs):
        raise PlannerFault("internal: the chosen walk failed its exact re-simulation")

    monkeypatch.setattr(search, "_repair_and_simulate", broken)
    monkeypatch.setattr(search, "simulate_walk", broken)
    query = {"network": small_network(), "vehicle": vehicle(), "origin": "A", "destination": "F"}
    with TestClient(create_app(None)) as client:
        r = client.post("/v1/routes", json=query)
    assert r.status_code == 500, r.text
    (item,) = r.json()["detail"]
    assert "fault of the planner, not of the request" in item["msg"]
    assert item["type"] == "internal_error"
    with pytest.raises(PlannerFault):
        planner.plan(query)


def test_a_fault_of_the_planner_exits_1_from_the_command_line(monkeypatch, tmp_path, capsys):
    import json

    from api.cli import main
    from tests.api.test_app import small_network, vehicle

    def broken(*args, **kwargs):
        raise PlannerFault("internal: the chosen walk failed its exact re-simulation")

    monkeypatch.setattr(search, "_repair_and_simulate", broken)
    monkeypatch.setattr(search, "simulate_walk", broken)
    q = tmp_path / "q.json"
    q.write_text(json.dumps({"network": small_network(), "vehicle": vehicle(),
                             "origin": "A", "destination": "F"}))  # fmt: skip
    capsys.readouterr()
    assert main(["route", str(q), "--json"]) == 1
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert doc["exit_code"] == 1 and "fault of the planner" in doc["error"]
    assert "internal error" in err and "Traceback" not in err
