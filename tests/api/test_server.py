"""A real uvicorn server (``evplan serve``) on loopback, spoken to over HTTP with httpx."""

from __future__ import annotations

import os
import signal
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from energy_model.vehicle import Vehicle
from tests.api.test_app import (
    line_drive,
    line_network,
    one_terrain,
    small_network,
    straight_trace,
    vehicle,
)
from tests.live_server import ServeProcess, child_pids, is_alive

ROOT = Path(__file__).resolve().parents[2]
KEY = "server-test-key"


class Server(ServeProcess):
    """``evplan serve`` in a subprocess; ``stop()`` ends it and waits."""

    def __init__(self, db: Path, api_key: str | None = None):
        env = dict(os.environ)
        env.pop("EVPLAN_DB", None)
        if api_key is None:
            env.pop("EVPLAN_API_KEY", None)
        else:
            env["EVPLAN_API_KEY"] = api_key  # from the environment, as documented
        super().__init__(db, env, deadline_s=60.0)


@pytest.fixture
def db(tmp_path) -> Path:
    return tmp_path / "evplan.sqlite"


def test_serve_write_restart_read_back(db):
    auth = {"X-API-Key": KEY}
    server = Server(db, api_key=KEY)
    try:
        with httpx.Client(base_url=server.url, timeout=30) as c:
            health = c.get("/healthz").json()
            assert health["status"] == "ok" and health["database"] == "sqlite"
            assert c.put("/v1/vehicles/ute", json=vehicle()).status_code == 401
            assert c.put("/v1/vehicles/ute", json=vehicle(), headers=auth).status_code == 201
            r = c.put("/v1/networks/farm", json=small_network(), headers=auth)
            assert r.status_code == 201, r.text
            query = {"network_id": "farm", "vehicle_id": "ute", "origin": "A", "destination": "F"}
            first = c.post("/v1/routes", json=query)
            assert first.status_code == 200, first.text
            assert first.json()["feasible"] is True
            assert first.json()["path"][0] == "A" and first.json()["path"][-1] == "F"
            r = c.post("/v1/routes", json={**query, "origin": "nowhere"})
            assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "origin"]
    finally:
        server.stop()
    assert server.proc.returncode is not None

    server = Server(db, api_key=KEY)  # same file, new process
    try:
        with httpx.Client(base_url=server.url, timeout=30) as c:
            # the stored vehicle is the validated one: the given fields and the defaults
            stored = Vehicle.model_validate(vehicle()).model_dump(exclude_none=True)
            assert c.get("/v1/vehicles/ute").json()["vehicle"] == stored
            doc = c.get("/v1/networks/farm").json()
            assert doc["version"] == 1 and len(doc["network"]["edges"]) == 14
            again = c.post("/v1/routes", json=query)
            assert again.json() == first.json()
    finally:
        server.stop()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_sigterm_after_work_in_processes_ends_cleanly(db):
    """SIGTERM, what a service manager sends, after an estimate ran in the worker processes:
    a graceful shutdown, the worker processes end with the server, and nothing is left behind to
    warn of (the pool is shut down and waited for; it had left semaphores to the resource
    tracker, which warned of them on every stop)."""
    server = Server(db)
    try:
        body = {"trace": straight_trace(2000), "vehicle": vehicle(), "terrain": "paddock"}
        r = httpx.post(server.url + "/v1/estimates", json=body, timeout=60)
        assert r.status_code == 200, r.text
        children = child_pids(server.proc.pid)
        assert len(children) >= 2  # the worker processes (and multiprocessing's helpers)
        server.proc.terminate()
        server.proc.wait(30)
        # uvicorn shuts down gracefully, then raises the signal again for its parent to see
        assert server.proc.returncode in (0, -signal.SIGTERM), server.output()
        # what the children write as they end (the resource tracker's warnings) comes after
        deadline = time.monotonic() + 10
        while any(is_alive(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [c for c in children if is_alive(c)], server.output()
        out = server.output()
        assert "leaked" not in out and "Traceback" not in out and "Warning" not in out, out
    finally:
        server.stop()


def test_concurrent_writes_over_http_lose_nothing(db):
    server = Server(db)
    try:
        n_threads, per_thread = 8, 6

        def work(i):
            statuses = []
            with httpx.Client(base_url=server.url, timeout=60) as c:
                for j in range(per_thread):
                    statuses.append(c.put(f"/v1/vehicles/own-{i}-{j}", json=vehicle()).status_code)
                    statuses.append(c.put("/v1/vehicles/shared", json=vehicle()).status_code)
            return statuses

        with ThreadPoolExecutor(n_threads) as pool:
            statuses = [s for part in pool.map(work, range(n_threads)) for s in part]
        assert set(statuses) <= {200, 201} and statuses.count(201) == n_threads * per_thread + 1
        with httpx.Client(base_url=server.url, timeout=30) as c:
            shared = c.get("/v1/vehicles/shared").json()
            assert shared["version"] == n_threads * per_thread  # every replacement counted
            page = c.get("/v1/vehicles", params={"limit": 1000}).json()
            assert page["total"] == n_threads * per_thread + 1

            # parallel observation uploads on one network: every traversal is counted
            assert c.put("/v1/networks/line", json=line_network()).status_code == 201
            assert c.put("/v1/vehicles/ute", json=one_terrain()).status_code == 201

        def observe(seed):
            with httpx.Client(base_url=server.url, timeout=60) as c:
                body = {"traces": [line_drive(seed)], "vehicle_id": "ute"}
                r = c.post("/v1/networks/line/observations", json=body)
                assert r.status_code == 200, r.text
                return r.json()["traversals"]

        with ThreadPoolExecutor(6) as pool:
            counted = sum(pool.map(observe, range(6)))
        with httpx.Client(base_url=server.url, timeout=30) as c:
            doc = c.get("/v1/networks/line/observations").json()
            assert counted == 12
            assert doc["version"] == 6 and sum(x["count"] for x in doc["records"]) == counted
    finally:
        server.stop()
