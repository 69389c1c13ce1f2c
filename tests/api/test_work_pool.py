"""The bounded worker pool: with every worker busy on slow route queries, a real server on
loopback still answers ``/healthz``, ``/readyz`` and cheap requests; a full queue and a
request over its budget get 503 naming the limit; the pool's own unit behaviour."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
import uvicorn

import api.routes.routes
from api.app import create_app
from api.core.errors import Overloaded
from api.core.work import WorkPool
from tests.api.test_app import small_network, vehicle

ROUTE = {"network_id": "farm", "vehicle_id": "ute", "origin": "A", "destination": "F"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(app):
    port = _free_port()
    config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning")
    srv = uvicorn.Server(config)
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not srv.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the server did not start")
        time.sleep(0.05)
    return srv, thread, f"http://127.0.0.1:{port}"


@pytest.fixture
def saturated(monkeypatch):
    """A server with 2 workers and 1 queue place, route work blocked until released."""
    app = create_app(None, work_workers=2, work_queue=1, work_budget_s=30.0)
    srv, thread, url = _serve(app)
    release = threading.Event()
    running = threading.Semaphore(0)
    original = api.routes.routes.plan_route

    def slow(repository, req):
        running.release()
        release.wait(30)
        return original(repository, req)

    with httpx.Client(base_url=url, timeout=30) as c:
        assert c.put("/v1/networks/farm", json=small_network()).status_code == 201
        assert c.put("/v1/vehicles/ute", json=vehicle()).status_code == 201
        assert c.post("/v1/routes", json=ROUTE).status_code == 200
    monkeypatch.setattr(api.routes.routes, "plan_route", slow)
    try:
        yield app, url, release, running
    finally:
        release.set()
        srv.should_exit = True
        thread.join(10)


def test_health_and_cheap_requests_answer_while_the_pool_is_saturated(saturated):
    app, url, release, running = saturated
    with ThreadPoolExecutor(3) as clients, httpx.Client(base_url=url, timeout=30) as c:
        slow = [clients.submit(httpx.post, url + "/v1/routes", json=ROUTE, timeout=60)]
        slow.append(clients.submit(httpx.post, url + "/v1/routes", json=ROUTE, timeout=60))
        assert running.acquire(timeout=10) and running.acquire(timeout=10)  # both workers busy
        slow.append(clients.submit(httpx.post, url + "/v1/routes", json=ROUTE, timeout=60))
        deadline = time.monotonic() + 10
        while app.state.work.pending < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert app.state.work.pending == 3  # 2 running, 1 queued: the pool is full
        for _ in range(20):
            h = c.get("/healthz")
            assert h.status_code == 200 and h.json()["status"] == "ok"
            assert c.get("/v1/vehicles/ute").status_code == 200
            assert c.get("/v1/networks").json()["total"] == 1
            assert c.get("/readyz").status_code in (200, 503)
        # one more computation is refused at once, naming the limits
        busy = c.post("/v1/routes", json=ROUTE)
        assert busy.status_code == 503, busy.text
        assert "busy" in busy.json()["detail"][0]["msg"]
        assert busy.headers["retry-after"] == "1"
        # the health checks came back while the slow queries were still being computed
        assert not any(f.done() for f in slow)
        release.set()
        answers = [f.result(60) for f in slow]
    assert [a.status_code for a in answers] == [200, 200, 200]
    assert all(a.json()["feasible"] for a in answers)


def test_a_request_over_its_budget_is_503_naming_the_budget(monkeypatch):
    app = create_app(None, work_workers=1, work_queue=0, work_budget_s=0.5)
    srv, thread, url = _serve(app)
    release = threading.Event()
    original = api.routes.routes.plan_route

    def slow(repository, req):
        release.wait(30)
        return original(repository, req)

    try:
        with httpx.Client(base_url=url, timeout=30) as c:
            assert c.put("/v1/networks/farm", json=small_network()).status_code == 201
            assert c.put("/v1/vehicles/ute", json=vehicle()).status_code == 201
            monkeypatch.setattr(api.routes.routes, "plan_route", slow)
            r = c.post("/v1/routes", json=ROUTE)
            assert r.status_code == 503, r.text
            msg = r.json()["detail"][0]["msg"]
            assert "work budget of 0.5 s" in msg and "EVPLAN_WORK_BUDGET_S" in msg
            assert c.get("/healthz").status_code == 200
            release.set()
            deadline = time.monotonic() + 10
            while app.state.work.pending and time.monotonic() < deadline:
                time.sleep(0.01)
            monkeypatch.setattr(api.routes.routes, "plan_route", original)
            assert c.post("/v1/routes", json=ROUTE).status_code == 200  # the slot is free again
    finally:
        release.set()
        srv.should_exit = True
        thread.join(10)


# --------------------------------------------------------------------------------------------
# the pool itself
# --------------------------------------------------------------------------------------------
def test_the_pool_runs_at_most_its_workers_at_once():
    pool = WorkPool(workers=3, queue=100, budget_s=30)
    lock = threading.Lock()
    state = {"now": 0, "most": 0}

    def work(i):
        with lock:
            state["now"] += 1
            state["most"] = max(state["most"], state["now"])
        time.sleep(0.01)
        with lock:
            state["now"] -= 1
        return i * i

    async def main():
        return await asyncio.gather(*(pool.run(work, i) for i in range(30)))

    assert asyncio.run(main()) == [i * i for i in range(30)]
    assert state["most"] == 3
    assert pool.pending == 0
    pool.shutdown()


def test_the_pool_passes_exceptions_through_and_refuses_past_its_queue():
    pool = WorkPool(workers=1, queue=0, budget_s=30)
    gate = threading.Event()

    async def main():
        with pytest.raises(ZeroDivisionError):
            await pool.run(lambda: 1 / 0)
        first = asyncio.ensure_future(pool.run(gate.wait, 10))
        while pool.pending == 0:
            await asyncio.sleep(0.001)
        with pytest.raises(Overloaded) as info:
            await pool.run(lambda: 1)
        assert info.value.status_code == 503
        gate.set()
        assert await first is True

    asyncio.run(main())
    pool.shutdown()


def test_a_stored_document_is_parsed_and_validated_in_the_pool(monkeypatch):
    import api.services.documents as documents

    app = create_app(None, work_workers=1, work_queue=0, work_budget_s=30.0)
    srv, thread, url = _serve(app)
    release, inside = threading.Event(), threading.Event()
    original = documents.Documents.put

    def slow_put(self, *args, **kwargs):
        inside.set()
        release.wait(30)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(documents.Documents, "put", slow_put)
    try:
        with ThreadPoolExecutor(1) as clients, httpx.Client(base_url=url, timeout=30) as c:
            put = clients.submit(
                httpx.put, url + "/v1/networks/big", json=small_network(), timeout=60
            )
            assert inside.wait(10)
            assert app.state.work.pending == 1  # the write runs on the pool's worker
            assert c.get("/healthz").status_code == 200
            assert c.post("/v1/routes", json=ROUTE).status_code == 503  # pool full
            assert not put.done()
            release.set()
            assert put.result(60).status_code == 201
    finally:
        release.set()
        srv.should_exit = True
        thread.join(10)


# --------------------------------------------------------------------------------------------
# a computation past its budget stops, and its worker is free at once
# --------------------------------------------------------------------------------------------
CURVED_BATTERY = {"capacity_wh": 10000.0, "soc_initial": 0.12, "soc_min": 0.10, "soc_max": 1.0}


def curved_grid(n: int) -> tuple[dict, dict]:
    """The benchmark grid with a curved charger on every third node (as
    ``benchmarks/planner_curved.py``), and its vehicle: corner-to-corner time-optimal queries
    must charge several times, a long search in the charging-function propagation."""
    from planner.grid import grid_network

    net = grid_network(n)
    car = net.pop("vehicle")
    chargers = []
    for k, node in enumerate(nd["id"] for nd in net["nodes"][::3]):
        p = (150e3, 50e3, 22e3)[k % 3]
        chargers.append(
            {
                "node": node,
                "power_w": p,
                "curve": [[0.0, p], [0.5, p], [0.8, 0.6 * p], [1.0, 0.2 * p]],
            }
        )
    net["chargers"] = chargers
    return net, car


def test_a_curved_search_past_its_budget_stops_and_frees_its_worker(monkeypatch):
    import planner.budget

    app = create_app(None, work_workers=1, work_queue=0, work_budget_s=120.0)
    srv, thread, url = _serve(app)
    net, car = curved_grid(100)
    ids = [nd["id"] for nd in net["nodes"]]
    long_query = {
        "network_id": "grid",
        "vehicle": car,
        "battery": CURVED_BATTERY,
        "origin": ids[0],
        "destination": ids[-1],
        "objective": "time",
    }
    try:
        with httpx.Client(base_url=url, timeout=300) as c:
            assert c.put("/v1/networks/grid", json=net).status_code == 201
            assert c.put("/v1/networks/farm", json=small_network()).status_code == 201
            assert c.put("/v1/vehicles/ute", json=vehicle()).status_code == 201
            first = c.post("/v1/routes", json=long_query)  # loads the network into the cache
            assert first.status_code == 200, first.text
            assert "exact" in first.json()["reason"]
            # the search made slower, whatever the speed of the machine and of the search: each
            # budget check (every 256 labels) waits 50 ms before checking
            checks = []
            real_check = planner.budget.check

            def slow_check():
                checks.append(time.perf_counter())
                time.sleep(0.05)
                real_check()

            monkeypatch.setattr(planner.budget, "check", slow_check)
            t0 = time.perf_counter()
            assert c.post("/v1/routes", json=long_query).status_code == 200
            unbounded_s = time.perf_counter() - t0
            # long enough to tell a stopped search from a finished one
            assert len(checks) >= 4 and unbounded_s > 0.3

            app.state.work.budget_s = 0.1
            t0 = time.perf_counter()
            over = c.post("/v1/routes", json=long_query)
            answered_s = time.perf_counter() - t0
            assert over.status_code == 503, over.text
            (item,) = over.json()["detail"]
            assert "work budget of 0.1 s" in item["msg"] and "--work-budget-s" in item["msg"]
            assert item["type"] == "overloaded" and over.headers["retry-after"] == "1"
            assert answered_s < unbounded_s
            # the search stopped at its next budget check (every 256 labels): the worker is
            # free within 0.1 s of the answer, well before the unbounded search would end
            deadline = t0 + answered_s + 0.1
            while app.state.work.pending and time.perf_counter() < deadline:
                time.sleep(0.005)
            assert app.state.work.pending == 0
            assert time.perf_counter() - t0 < unbounded_s
            cheap = c.post("/v1/routes", json=ROUTE)  # one worker, no queue: served at once
            assert cheap.status_code == 200, cheap.text
            assert cheap.json()["feasible"]
            assert app.state.work.pending == 0
    finally:
        srv.should_exit = True
        thread.join(10)


# --------------------------------------------------------------------------------------------
# computations in worker processes (run_isolated)
# --------------------------------------------------------------------------------------------
def where_am_i(repository, tag: str) -> dict:
    """A computation of the tests below: the worker's process id and the stored vehicle."""
    import os

    return {"pid": os.getpid(), "tag": tag, "Km": repository.vehicle(None, "ute").Km}


def fails(repository, kind: str):
    """A computation that fails as ``kind`` says."""
    import planner.budget
    from api.core.errors import NotFound

    if kind == "not_found":
        raise NotFound("vehicle", "ghost", ("body", "vehicle_id"))
    if kind == "value":
        raise ValueError("the trace is too short")
    if kind == "budget":
        with planner.budget.within(0.001):
            time.sleep(0.01)
            planner.budget.check()
    raise LookupError("a bug")


@pytest.fixture
def process_pool(tmp_path):
    from fastapi.testclient import TestClient

    from api.core.config import Settings

    settings = Settings.from_values(db_path=str(tmp_path / "pool.sqlite"), warm_up=False)
    assert create_app(settings).state.work.process_settings is None  # in-process: threads
    app = create_app(settings, worker_processes=True)
    assert app.state.work.process_settings is not None  # as evplan serve, a file database
    with TestClient(app) as c:
        assert c.put("/v1/vehicles/ute", json=vehicle()).status_code == 201
    pool = WorkPool(1, 4, 60.0, repository=None, process_settings=settings.model_dump())
    yield pool
    pool.shutdown()


def test_isolated_computations_run_in_another_process_with_the_same_database(process_pool):
    import os

    async def main():
        process_pool.start_processes()
        a = await process_pool.run_isolated(where_am_i, "a")
        b = await process_pool.run_isolated(where_am_i, "b")
        return a, b

    a, b = asyncio.run(main())
    assert a["pid"] != os.getpid() and a["pid"] == b["pid"]  # one worker process, kept
    assert (a["tag"], b["tag"]) == ("a", "b") and a["Km"] == vehicle()["Km"]
    assert process_pool.pending == 0


def test_isolated_errors_are_answered_as_in_the_application(process_pool):
    from starlette.exceptions import HTTPException

    async def outcome(kind):
        try:
            await process_pool.run_isolated(fails, kind)
        except HTTPException as exc:
            return exc.status_code, exc.detail, exc.headers
        except RuntimeError as exc:
            return "failed", str(exc), None
        raise AssertionError("no error")

    async def main():
        return [await outcome(k) for k in ("not_found", "value", "budget", "bug")]

    not_found, value, over, bug = asyncio.run(main())
    assert not_found[0] == 404 and not_found[1][0]["loc"] == ["body", "vehicle_id"]
    assert value[:2] == (
        422,
        [{"loc": ["body"], "msg": "the trace is too short", "type": "value_error"}],
    )
    assert over[0] == 503 and "work budget of 0.001 s" in over[1][0]["msg"] and over[2]
    assert bug[0] == "failed" and "LookupError: a bug" in bug[1]
    assert process_pool.pending == 0


def test_without_a_database_file_isolated_work_runs_in_the_threads():
    import os

    from fastapi.testclient import TestClient

    app = create_app(None, warm_up=False)
    assert app.state.work.process_settings is None
    with TestClient(app) as c:
        assert c.put("/v1/vehicles/ute", json=vehicle()).status_code == 201
    result = asyncio.run(app.state.work.run_isolated(where_am_i, "t"))
    assert result["pid"] == os.getpid() and result["Km"] == vehicle()["Km"]
    app.state.work.shutdown()
