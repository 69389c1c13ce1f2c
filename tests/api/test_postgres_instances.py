"""Two ``evplan serve`` processes on one PostgreSQL server, spoken to over HTTP.

A write through one instance is read through the other; racing conditional writes across the
two have exactly one winner per round; ``kill -9`` of one instance during concurrent writes
loses no acknowledged write; a PostgreSQL restart while serving gives clean 503 answers, then
the instance recovers without a restart of its own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from tests.live_server import ServeProcess, free_port
from tests.pg_server import server_or_skip

ROOT = Path(__file__).resolve().parents[2]


class Instance(ServeProcess):
    """``evplan serve --db URL`` in a subprocess on a free loopback port, with a client."""

    def __init__(self, db_url: str):
        super().__init__(db_url, deadline_s=90.0)
        self.client = httpx.Client(base_url=self.url, timeout=30)

    def stop(self) -> None:
        self.client.close()
        super().stop()


def vehicle(mass_kg: float = 3200.0) -> dict:
    return {
        "Km": 2.78e-5,
        "Kv": 1.946,
        "Kt": {"yard": 738.4, "farm_track": 1661.4},
        "mass_kg": mass_kg,
        "drivetrain_efficiency": 0.85,
        "cruise_speed_mps": 5.0,
    }


def network(length_m: float = 500.0) -> dict:
    return {
        "nodes": [
            {"id": "a", "x_m": 0.0, "y_m": 0.0, "elevation_m": 0.0},
            {"id": "b", "x_m": length_m, "y_m": 0.0, "elevation_m": 0.0},
            {"id": "c", "x_m": length_m, "y_m": length_m, "elevation_m": 5.0},
        ],
        "edges": [
            {"source": "a", "target": "b", "terrain": "yard"},
            {"source": "b", "target": "c", "terrain": "farm_track"},
        ],
    }


def route_query() -> dict:
    return {
        "network_id": "yard",
        "vehicle_id": "ute",
        "battery": {"capacity_wh": 20000, "soc_initial": 0.9, "soc_min": 0.1, "soc_max": 1.0},
        "origin": "a",
        "destination": "c",
        "objective": "time",
    }


@pytest.fixture
def pair(pg_url):
    """Two instances on one fresh database."""
    started = []
    try:
        started.append(Instance(pg_url))
        started.append(Instance(pg_url))
        yield started
    finally:
        for inst in started:
            inst.stop()


def test_write_through_one_read_through_the_other(pair):
    a, b = pair[0].client, pair[1].client
    assert a.get("/healthz").json()["database"] == "postgresql"
    put = a.put("/v1/vehicles/ute", json=vehicle())
    assert put.status_code == 201
    got = b.get("/v1/vehicles/ute")
    assert got.status_code == 200 and got.headers["etag"] == put.headers["etag"] == '"1"'
    assert got.json()["vehicle"]["mass_kg"] == 3200.0
    assert b.put("/v1/networks/yard", json=network()).status_code == 201
    first = [c.post("/v1/routes", json=route_query()) for c in (a, b)]
    assert [r.status_code for r in first] == [200, 200]
    assert first[0].json() == first[1].json() and first[0].json()["feasible"]
    # a replacement through one is seen by the other's next route (no stale cache)
    assert b.put("/v1/vehicles/ute", json=vehicle(6400.0)).status_code == 200
    heavier = a.post("/v1/routes", json=route_query()).json()
    assert heavier["energy_wh"] > first[0].json()["energy_wh"]
    assert heavier == b.post("/v1/routes", json=route_query()).json()
    listed = b.get("/v1/vehicles", params={"limit": 10}).json()
    assert [item["id"] for item in listed["items"]] == ["ute"] and listed["total"] == 1
    assert a.delete("/v1/vehicles/ute").status_code == 200
    assert b.get("/v1/vehicles/ute").status_code == 404


def _race(clients, requests_):
    """Send ``requests_[k]`` through ``clients[k]`` at the same moment; the responses."""
    start = threading.Barrier(len(clients))
    out = [None] * len(clients)

    def send(k):
        method, path, body, headers = requests_[k]
        start.wait(10)
        out[k] = clients[k].request(method, path, json=body, headers=headers)

    threads = [threading.Thread(target=send, args=(k,)) for k in range(len(clients))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    return out


def test_racing_conditional_writes_have_one_winner(pair):
    clients = [inst.client for inst in pair]
    assert clients[0].put("/v1/vehicles/shared", json=vehicle()).status_code == 201
    for round_ in range(12):
        etag = clients[round_ % 2].get("/v1/vehicles/shared").headers["etag"]
        masses = [1000.0 + 10 * round_, 2000.0 + 10 * round_]
        reqs = [("PUT", "/v1/vehicles/shared", vehicle(m), {"If-Match": etag}) for m in masses]
        out = _race(clients, reqs)
        codes = sorted(r.status_code for r in out)
        assert codes == [200, 412], [r.text for r in out]
        winner = masses[[r.status_code for r in out].index(200)]
        for c in clients:
            got = c.get("/v1/vehicles/shared")
            assert got.json()["vehicle"]["mass_kg"] == winner
            assert got.headers["etag"] == f'"{int(etag.strip(chr(34))) + 1}"'
        # create-only on a fresh id: one 201, one 412
        reqs = [
            ("PUT", f"/v1/vehicles/new-{round_}", vehicle(m), {"If-None-Match": "*"})
            for m in masses
        ]
        out = _race(clients, reqs)
        assert sorted(r.status_code for r in out) == [201, 412], [r.text for r in out]


def test_kill_9_loses_no_acknowledged_write(pair):
    a, b = pair
    acked: dict[str, float] = {}
    lock = threading.Lock()
    stop = threading.Event()

    def writer(inst, name):
        client = httpx.Client(base_url=inst.url, timeout=10)
        k = 0
        while not stop.is_set():
            doc_id = f"{name}-{k}"
            mass = 1000.0 + k
            try:
                r = client.put(f"/v1/vehicles/{doc_id}", json=vehicle(mass))
            except httpx.TransportError:
                if inst.proc.poll() is not None:
                    break  # the instance is gone; nothing was acknowledged
                continue
            if r.status_code == 201:
                with lock:
                    acked[doc_id] = mass
            k += 1
        client.close()

    threads = [
        threading.Thread(target=writer, args=(inst, f"{tag}{j}"))
        for inst, tag in ((a, "a"), (b, "b"))
        for j in range(3)
    ]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 30
    while len(acked) < 60 and time.monotonic() < deadline:
        time.sleep(0.05)
    a.kill()  # in the middle of its writes
    killed_at = len(acked)
    time.sleep(0.5)
    stop.set()
    for t in threads:
        t.join(30)
    assert killed_at >= 60 and any(k.startswith("a") for k in acked)
    # every acknowledged write, through either instance, is there, with what was written
    listed = b.client.get("/v1/vehicles", params={"limit": 1000}).json()
    stored = {item["id"] for item in listed["items"]}
    assert set(acked) <= stored
    for doc_id in sorted(acked)[:: max(1, len(acked) // 40)]:
        got = b.client.get(f"/v1/vehicles/{doc_id}")
        assert got.status_code == 200 and got.json()["vehicle"]["mass_kg"] == acked[doc_id]
    # and the killed instance left no lock behind: its last ids are writable at once
    last = max((k for k in acked if k.startswith("a0-")), key=lambda k: int(k.split("-")[1]))
    n = int(last.split("-")[1])
    for doc_id in (f"a0-{n}", f"a0-{n + 1}"):
        r = b.client.put(f"/v1/vehicles/{doc_id}", json=vehicle(), headers={"If-Match": "*"})
        assert r.status_code in (200, 412)


@pytest.fixture
def own_server():
    """A PostgreSQL server of this test alone (it is stopped and started again)."""
    server = server_or_skip()
    try:
        yield server
    finally:
        server.stop()


def test_postgres_restart_gives_503_then_recovers(own_server):
    url = own_server.create_database("evplan")
    inst = Instance(url)
    try:
        c = inst.client
        assert c.put("/v1/vehicles/ute", json=vehicle()).status_code == 201
        assert c.put("/v1/networks/yard", json=network()).status_code == 201
        before = c.post("/v1/routes", json=route_query()).json()
        own_server.stop(remove=False)
        down = [
            c.get("/v1/vehicles/ute"),
            c.put("/v1/vehicles/other", json=vehicle()),
            c.get("/v1/vehicles"),
            c.get("/healthz"),
        ]
        for r in down:
            assert r.status_code == 503, r.text
            assert r.headers["retry-after"] == "1"
            detail = r.json()["detail"]
            assert detail[0]["type"] == "database_unavailable"
            assert "unavailable" in detail[0]["msg"] and "Traceback" not in r.text
        assert inst.proc.poll() is None  # still serving
        own_server.start()
        deadline = time.monotonic() + 60
        while c.get("/healthz").status_code != 200:
            assert time.monotonic() < deadline, "no recovery within 60 s"
            time.sleep(0.2)
        got = c.get("/v1/vehicles/ute")
        assert got.status_code == 200 and got.json()["vehicle"]["mass_kg"] == 3200.0
        assert c.put("/v1/vehicles/other", json=vehicle()).status_code == 201
        assert json.dumps(c.post("/v1/routes", json=route_query()).json()) == json.dumps(before)
    finally:
        inst.stop()


def test_serve_names_an_unreachable_server_and_exits_2():
    port = free_port()  # nothing listens there
    env = {k: v for k, v in os.environ.items() if not k.startswith("EVPLAN_")}
    url = f"postgresql://evplan:s3cret@127.0.0.1:{port}/evplan"
    done = subprocess.run(
        [sys.executable, "-m", "api.cli", "serve", "--port", str(free_port()), "--db", url],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert f"--db: cannot connect to PostgreSQL at postgresql://evplan:***@127.0.0.1:{port}" in (
        done.stderr
    )
    assert "s3cret" not in done.stderr + done.stdout and "Traceback" not in done.stderr
