"""The size of a multi-stop job is bounded before anything is built, its layered networks are
cached a few at a time, and its set-up stops at the budget.

A job searches ``via + 1`` copies of the network: 100 via stops on a 200 x 200 grid had built
16 M edges (9 GB, kept in an unbounded cache, one entry per via sequence), and the charger
tables of the copies (one object per charger per copy) took 14 s before the first budget
check.
"""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

import planner
import planner.jobs as jobs
from energy_model import budget
from planner.errors import BudgetExceeded, NetworkFormatError

from .test_jobs import line_job


def test_a_job_above_the_size_limit_is_refused_naming_via(monkeypatch):
    q = line_job()  # 6 edges, 2 via stops: 3 * 6 + 2 = 20 edges in the layered network
    monkeypatch.setattr(jobs, "MAX_JOB_EDGES", 19)
    with pytest.raises(
        NetworkFormatError,
        match=r"via: a job with 2 via stops .* \(20 edges\), above the limit of 19",
    ):
        planner.plan(q)
    monkeypatch.setattr(jobs, "MAX_JOB_EDGES", 20)
    assert planner.plan(q).feasible


def test_the_limit_over_http_is_a_422_at_via(monkeypatch):
    from api.app import create_app

    monkeypatch.setattr(jobs, "MAX_JOB_EDGES", 19)
    with TestClient(create_app(None)) as client:
        r = client.post("/v1/routes", json=line_job())
    assert r.status_code == 422, r.text
    (item,) = r.json()["detail"]
    assert item["loc"] == ["body", "via"]
    assert "plan it as shorter jobs" in item["msg"]


def test_layered_networks_are_cached_a_few_at_a_time():
    q = line_job()
    net = planner.load_network(q.pop("network"))
    sequences = [["d", "c"], ["c", "d"], ["b"], ["c"], ["d"], ["b", "c"], ["c", "b", "d"]]
    for via in sequences:
        planner.plan({**q, "via": via, "dwell_s": [0.0] * len(via)}, network=net)
    kept = net.cache()["layered"]
    assert len(kept) == jobs.LAYERED_CACHE_SIZE
    names = {tuple(net.node_ids[v] for v in key) for key in kept}
    assert names == {tuple(v) for v in sequences[-jobs.LAYERED_CACHE_SIZE :]}


def test_a_curved_job_shares_one_charger_table_per_curve_across_its_layers():
    from planner.profile_search import _charger_tables

    q = line_job()
    q["network"]["chargers"] = [
        {"node": "b", "power_w": 50_000.0, "curve": [[0.0, 50_000.0], [1.0, 10_000.0]]},
        {"node": "c", "power_w": 20_000.0, "curve": [[0.0, 20_000.0], [1.0, 5_000.0]]},
    ]
    net = planner.load_network(q["network"])
    chargers = planner.charger_table(net, 5000.0)
    layered = jobs.layered_network(net, [3, 2], [0.0, 0.0], *_costs(net, q), chargers, 0.0, 0, 0)
    ch, phis = _charger_tables(layered.chargers)
    assert len(ch) == 3 * net.n_nodes
    assert len({id(c) for c in ch if c is not None}) == 2  # one per curve, not per copy
    assert [c.cid for c in ch if c is not None] == [0, 1] * 3


def _costs(net, q):
    from energy_model.vehicle import Vehicle
    from planner.energy import edge_energy_wh, edge_time_s

    vehicle = Vehicle.model_validate(q["vehicle"])
    return edge_energy_wh(net, vehicle), edge_time_s(net, vehicle)


def test_the_set_up_of_a_job_stops_at_the_budget():
    q = line_job()
    with budget.within(1e-9), pytest.raises(BudgetExceeded):
        planner.plan(q)
