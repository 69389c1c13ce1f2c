"""Long work runs off the event loop: a real uvicorn server on loopback answers ``/healthz``
while a slow route query, estimate or calibration is being computed.

The server runs in a thread of the test process so that the library call behind each
operation can be slowed down (it sleeps in the worker thread before doing its work); the
requests go over HTTP with httpx, as in tests/api/test_server.py.
"""

from __future__ import annotations

import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
import uvicorn

from api.app import create_app
from tests.api.test_app import (
    calibration_request,
    one_terrain,
    small_network,
    straight_trace,
    vehicle,
)

SLOW_S = 2.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def server():
    """A uvicorn server of a fresh app on 127.0.0.1, in a thread; yields its base URL."""
    port = _free_port()
    config = uvicorn.Config(
        create_app(None), host="127.0.0.1", port=port, log_level="warning", lifespan="off"
    )
    srv = uvicorn.Server(config)
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not srv.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the server did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        srv.should_exit = True
        thread.join(10)


def _slowed(monkeypatch, module, name: str) -> threading.Event:
    """Make ``module.name`` sleep SLOW_S before its work; the event is set once it is inside."""
    original = getattr(module, name)
    inside = threading.Event()

    def slow(*args, **kwargs):
        inside.set()
        time.sleep(SLOW_S)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, slow)
    return inside


def _operations():
    import energy_model.identification
    import energy_model.trip_energy
    import planner

    route = {"network_id": "farm", "vehicle_id": "ute", "origin": "A", "destination": "F"}
    estimate = {"trace": straight_trace(100), "vehicle_id": "one", "include_series": False}
    return {
        "route": (planner, "plan", "/v1/routes", route),
        "estimate": (energy_model.trip_energy, "estimate_trip_energy", "/v1/estimates", estimate),
        "calibration": (
            energy_model.identification,
            "identify_parameters",
            "/v1/calibrations",
            calibration_request(),
        ),
    }


@pytest.mark.parametrize("operation", ["route", "estimate", "calibration"])
def test_health_answers_while_a_slow_operation_runs(server, monkeypatch, operation):
    module, name, path, body = _operations()[operation]
    with httpx.Client(base_url=server, timeout=30) as c:
        assert c.put("/v1/networks/farm", json=small_network()).status_code == 201
        assert c.put("/v1/vehicles/ute", json=vehicle()).status_code == 201
        assert c.put("/v1/vehicles/one", json=one_terrain()).status_code == 201
        assert c.post(path, json=body).status_code == 200  # warm: imports, compiled kernels
    inside = _slowed(monkeypatch, module, name)
    done = {}

    def slow_request():
        r = httpx.post(server + path, json=body, timeout=30)
        done["slow"] = time.monotonic()
        return r

    with ThreadPoolExecutor(1) as pool, httpx.Client(base_url=server, timeout=30) as c:
        slow = pool.submit(slow_request)
        assert inside.wait(10), "the slow operation never started"
        started = time.monotonic()
        health = c.get("/healthz")
        done["health"] = time.monotonic()
        assert health.status_code == 200 and health.json()["status"] == "ok"
        # the health check came back while the slow operation was still being computed
        assert not slow.done()
        r = slow.result(30)
    assert r.status_code == 200, r.text
    assert done["health"] < done["slow"]
    assert done["health"] - started < SLOW_S / 4  # not queued behind the slow one


def _post_while_probing_health(client, path: str, body: dict):
    """POST ``body`` to ``path`` and, while it is answered, ``GET /healthz`` again and again
    (each answered 200 "ok"): the response and how many health answers came before it."""
    with ThreadPoolExecutor(1) as pool:
        slow = pool.submit(client.post, path, json=body)
        answered_meanwhile = 0
        while not slow.done():
            h = client.get("/healthz")
            assert h.status_code == 200 and h.json()["status"] == "ok"
            answered_meanwhile += not slow.done()
        return slow.result(300), answered_meanwhile


def test_an_estimate_in_a_worker_process_answers_as_in_a_thread_while_health_answers(tmp_path):
    """With a database file, ``evplan serve`` computes estimates in worker processes: the
    answer is the one the threads give (an in-memory app), and ``/healthz`` keeps answering
    while a large trace is computed."""
    import os

    from fastapi.testclient import TestClient

    from tests.live_server import ServeProcess

    big = {"trace": straight_trace(150_000), "vehicle_id": "one", "include_series": False}
    small = {**big, "trace": straight_trace(300), "include_series": True}
    with TestClient(create_app(None, warm_up=False)) as local:
        assert local.put("/v1/vehicles/one", json=one_terrain()).status_code == 201
        in_thread = [local.post("/v1/estimates", json=b).json() for b in (small, big)]
    srv = ServeProcess(tmp_path / "db.sqlite", dict(os.environ))
    try:
        with httpx.Client(base_url=srv.url, timeout=300) as c:
            assert c.put("/v1/vehicles/one", json=one_terrain()).status_code == 201
            first = c.post("/v1/estimates", json=small)
            assert first.status_code == 200, first.text
            assert first.json() == in_thread[0]
            missing = c.post("/v1/estimates", json={**small, "vehicle_id": "ghost"})
            assert missing.status_code == 404
            assert missing.json()["detail"][0]["loc"] == ["body", "vehicle_id"]
            r, answered_meanwhile = _post_while_probing_health(c, "/v1/estimates", big)
        assert r.status_code == 200, r.text
        assert r.json() == in_thread[1]
        assert answered_meanwhile >= 3
    finally:
        srv.stop()


def _curved_grid(n: int) -> tuple[dict, dict]:
    """The benchmark grid (lengths from the node positions) with a curved charger on every
    third node, and its reference vehicle."""
    from planner.grid import grid_network

    net = grid_network(n)
    veh = net.pop("vehicle")
    for e in net["edges"]:
        e.pop("length_m", None)
    curve = [[0.0, 20000.0], [0.5, 20000.0], [0.8, 12000.0], [1.0, 4000.0]]
    ids = [node["id"] for node in net["nodes"]]
    net["chargers"] = [{"node": k, "power_w": 20000.0, "curve": curve} for k in ids[::3]]
    return net, veh


def test_a_route_with_curved_chargers_runs_in_a_worker_process_while_health_answers(tmp_path):
    """A search with curved chargers runs in Python (charging function propagation), so
    ``evplan serve`` gives it to a worker process, and a constant-power search stays in a
    worker thread (its compiled kernels release the interpreter): no worker process exists
    after the constant-power query, they exist after the curved one, both answers are the
    ones the threads of an in-memory app give, and ``/healthz`` answers while the curved
    job (eight via stops) is searched."""
    import os

    from fastapi.testclient import TestClient

    from tests.live_server import ServeProcess, child_pids

    curved, veh = _curved_grid(30)
    constant = {**curved, "chargers": [{"node": c["node"], "power_w": c["power_w"]}
                                       for c in curved["chargers"]]}  # fmt: skip
    ids = [node["id"] for node in curved["nodes"]]
    battery = {"capacity_wh": 3000.0, "soc_initial": 0.5, "soc_min": 0.1, "soc_max": 1.0}
    base = {"vehicle_id": "ref", "origin": ids[0], "destination": ids[-1], "battery": battery}
    plain = {**base, "network_id": "constant"}
    job = {**base, "network_id": "curved", "via": [ids[k] for k in range(37, 900, 110)]}

    def store(c):
        assert c.put("/v1/vehicles/ref", json=veh).status_code == 201
        assert c.put("/v1/networks/curved", json=curved).status_code == 201
        assert c.put("/v1/networks/constant", json=constant).status_code == 201

    with TestClient(create_app(None, warm_up=False)) as local:
        store(local)
        in_thread = [local.post("/v1/routes", json=q).json() for q in (plain, job)]
    assert in_thread[1]["feasible"] and len(in_thread[1]["legs"]) == 9
    srv = ServeProcess(tmp_path / "db.sqlite", dict(os.environ))
    try:
        with httpx.Client(base_url=srv.url, timeout=300) as c:
            store(c)
            r = c.post("/v1/routes", json=plain)
            assert r.status_code == 200 and r.json() == in_thread[0]
            assert child_pids(srv.proc.pid) == []  # answered in a thread
            r, answered_meanwhile = _post_while_probing_health(c, "/v1/routes", job)
            assert r.status_code == 200, r.text
            assert r.json() == in_thread[1]
            assert len(child_pids(srv.proc.pid)) >= 2  # the worker processes
            assert answered_meanwhile >= 3
    finally:
        srv.stop()
