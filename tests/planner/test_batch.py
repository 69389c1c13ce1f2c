"""Batch routing: plan_many equals plan per query, in order, serially and on a Dask cluster."""

from __future__ import annotations

import pytest

from planner import grid_network, grid_queries, plan, plan_many
from planner.batch import answer_entry
from planner.network import load_network

from ..dask_support import two_worker_cluster

N = 12


@pytest.fixture(scope="module")
def client():
    with two_worker_cluster() as (c, _cluster):
        yield c


@pytest.fixture(scope="module")
def spec():
    return grid_network(N)


@pytest.fixture(scope="module")
def queries(spec):
    vehicle = spec["vehicle"]
    low = {"capacity_wh": 2000.0, "soc_initial": 0.2, "soc_min": 0.1, "soc_max": 0.9}
    qs = []
    for k, (o, d) in enumerate(grid_queries(N, 40)):
        q = {"id": f"q{k}", "vehicle": vehicle, "origin": o, "destination": d}
        q["objective"] = "energy" if k % 3 == 0 else "time"
        if k % 4 == 1:
            q["battery"] = low  # some short of energy: infeasible answers
        qs.append(q)
    bad = [
        {"id": "bad-node", "vehicle": vehicle, "origin": "nowhere", "destination": "1"},
        {
            "id": "bad-payload",
            "vehicle": vehicle,
            "origin": "1",
            "destination": "2",
            "payload_kg": -5.0,
        },  # fmt: skip
        "not a query",
        {
            "id": "bad-terrain",
            "vehicle": dict(vehicle, Kt={"haul_road": 400.0}),
            "origin": "1",
            "destination": "30",
        },  # fmt: skip
    ]
    for i, b in enumerate(bad):
        qs.insert(3 + 7 * i, b)
    return qs


@pytest.fixture(scope="module")
def serial(spec, queries):
    return plan_many(queries, spec)


def test_serial_answers_equal_plan_per_query_in_order(spec, queries, serial):
    net = load_network(spec)
    assert len(serial) == len(queries)
    for q, entry in zip(queries, serial, strict=True):
        if isinstance(q, dict) and "id" in q:
            assert entry["id"] == q["id"]
        if "error" in entry:
            continue
        want = plan({k: v for k, v in q.items() if k != "id"}, network=net)
        assert {k: v for k, v in entry.items() if k != "id"} == want.model_dump(mode="json")
    assert sum(1 for e in serial if "error" not in e and e["feasible"]) >= 20
    assert any("error" not in e and not e["feasible"] for e in serial)


@pytest.mark.parametrize(
    "qid, field, text",
    [
        ("bad-node", "origin", "unknown node 'nowhere'"),
        ("bad-payload", "payload_kg", "greater than or equal to 0"),
        ("bad-terrain", "edges", "has no Kt"),
    ],
)
def test_bad_query_is_answered_by_its_error_in_its_place(queries, serial, qid, field, text):
    i = next(k for k, q in enumerate(queries) if isinstance(q, dict) and q.get("id") == qid)
    entry = serial[i]
    assert entry["id"] == qid and entry["feasible"] is False
    assert entry["field"].startswith(field.split(".")[0]) and text in entry["error"]
    i = queries.index("not a query")
    assert serial[i]["field"] == "query" and "expected an object" in serial[i]["error"]


class _Recording:
    """A client that records its scatter calls and passes everything on."""

    def __init__(self, client):
        self._client = client
        self.scatters = []

    def scatter(self, data, **kwargs):
        self.scatters.append((type(data).__name__, kwargs))
        return self._client.scatter(data, **kwargs)

    def __getattr__(self, name):
        return getattr(self._client, name)


@pytest.mark.parametrize("chunk_size", [None, 1, 7])
def test_cluster_answers_equal_serial_with_the_network_sent_once(
    client, spec, queries, serial, chunk_size
):
    rec = _Recording(client)
    got = plan_many(queries, spec, client=rec, chunk_size=chunk_size)
    assert got == serial
    assert rec.scatters == [("Network", {"broadcast": True, "hash": False})]


def test_a_loaded_network_is_scattered_once_for_many_batches(client, spec, queries, serial):
    """The broadcast copy stays on the workers for the next batch on the same network and
    client; another network is sent again."""
    rec = _Recording(client)
    net = load_network(spec)
    half = len(queries) // 2
    got = plan_many(queries[:half], net, client=rec) + plan_many(queries[half:], net, client=rec)
    assert got == serial
    assert len(rec.scatters) == 1
    other = load_network(spec)
    assert plan_many(queries[:5], other, client=rec) == serial[:5]
    assert len(rec.scatters) == 2


def test_answer_entry_and_empty_batch(client, spec):
    net = load_network(spec)
    assert plan_many([], spec) == []
    q = {"vehicle": spec["vehicle"], "origin": "0", "destination": str(N * N - 1)}
    assert answer_entry(q, net) == plan(q, network=net).model_dump(mode="json")
    with pytest.raises(ValueError, match="chunk_size"):
        plan_many([q], spec, client=client, chunk_size=0)
