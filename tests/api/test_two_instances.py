"""Two ``evplan serve`` processes on one SQLite file (what ``--workers 2`` runs, with each
process reachable on its own port here): a write through one is read through the other, and
the other's caches (parsed vehicles, loaded networks) follow the stored version."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest

from tests.api.test_app import small_network, vehicle
from tests.live_server import ServeProcess, server_env

ROUTE = {"network_id": "n", "vehicle_id": "v", "origin": "A", "destination": "F"}


def _serve(db: Path, *args: str) -> ServeProcess:
    env = server_env(EVPLAN_WARM_UP="false")
    return ServeProcess(db, env, deadline_s=90.0, args=["--no-access-log", *args])


@pytest.fixture
def pair(tmp_path):
    db = tmp_path / "shared.sqlite3"
    a = _serve(db)
    try:
        b = _serve(db)
    except BaseException:
        a.stop()
        raise
    try:
        with (
            httpx.Client(base_url=a.url, timeout=30) as ca,
            httpx.Client(base_url=b.url, timeout=30) as cb,
        ):
            yield ca, cb
    finally:
        a.stop()
        b.stop()


def test_a_write_through_one_is_read_and_planned_through_the_other(pair):
    a, b = pair
    assert a.put("/v1/networks/n", json=small_network()).status_code == 201
    assert a.put("/v1/vehicles/v", json=vehicle()).status_code == 201
    assert b.get("/v1/vehicles/v").json()["vehicle"]["mass_kg"] == 2000.0
    first = b.post("/v1/routes", json=ROUTE).json()  # b parses and caches version 1
    assert first["feasible"]

    heavier = {**vehicle(), "mass_kg": 4000.0}
    r = a.put("/v1/vehicles/v", json=heavier, headers={"If-Match": '"1"'})
    assert r.status_code == 200 and r.headers["etag"] == '"2"'
    got = b.get("/v1/vehicles/v")
    assert got.headers["etag"] == '"2"' and got.json()["vehicle"]["mass_kg"] == 4000.0
    second = b.post("/v1/routes", json=ROUTE).json()
    assert second["energy_wh"] > first["energy_wh"]  # b's cache followed version 2

    net = small_network()
    for e in net["edges"]:
        e["length_m"] = 2 * e["length_m"]
    assert a.put("/v1/networks/n", json=net).status_code == 200
    third = b.post("/v1/routes", json=ROUTE).json()
    assert third["drive_time_s"] == pytest.approx(2 * second["drive_time_s"])

    assert b.delete("/v1/vehicles/v").status_code == 200
    assert a.get("/v1/vehicles/v").status_code == 404
    assert a.post("/v1/routes", json=ROUTE).status_code == 404


def _instances_answering(url: str, want: int, within_s: float = 90.0) -> dict:
    """Fresh connections to ``url``'s /healthz until ``want`` processes have answered (the
    server's processes start one after the other), or ``within_s`` has passed."""
    seen: dict[str, httpx.Response] = {}
    deadline = time.monotonic() + within_s
    while len(seen) < want and time.monotonic() < deadline:
        with httpx.Client(base_url=url, timeout=30) as c:  # a new connection each time
            r = c.get("/healthz")
        seen.setdefault(r.json()["instance"], r)
        time.sleep(0.01)
    return seen


def _read_through_each(url: str, path: str, instances: int, tries: int = 400) -> dict:
    """GET ``path`` over fresh connections until every one of ``instances`` processes has
    answered it (each request's process named by a /healthz on the same connection)."""
    got: dict[str, httpx.Response] = {}
    for _ in range(tries):
        with httpx.Client(base_url=url, timeout=30) as c:
            who = c.get("/healthz").json()["instance"]
            got.setdefault(who, c.get(path))
        if len(got) >= instances:
            break
    return got


def test_serve_workers_2_reads_one_workers_write_through_the_other(tmp_path):
    """``evplan serve --workers 2``: two processes on one port and one database file; a
    write answered by one is read by the other, and both caches follow the stored version."""
    srv = _serve(tmp_path / "evplan.sqlite3", "--workers", "2")
    url = srv.url
    try:
        seen = _instances_answering(url, 2)
        assert len(seen) == 2, f"only {list(seen)} answered"

        with httpx.Client(base_url=url, timeout=30) as c:
            writer = c.get("/healthz").json()["instance"]
            assert c.put("/v1/networks/n", json=small_network()).status_code == 201
            assert c.put("/v1/vehicles/v", json=vehicle()).status_code == 201
        reads = _read_through_each(url, "/v1/vehicles/v", 2)
        assert set(reads) == set(seen)
        assert any(who != writer for who in reads)  # read by the process that did not write
        for r in reads.values():
            assert r.status_code == 200 and r.json()["vehicle"]["mass_kg"] == 2000.0

        energies = {}
        for _ in range(400):  # every process plans (and caches) version 1
            with httpx.Client(base_url=url, timeout=30) as c:
                who = c.get("/healthz").json()["instance"]
                energies.setdefault(who, c.post("/v1/routes", json=ROUTE).json()["energy_wh"])
            if len(energies) == 2:
                break
        assert len(energies) == 2 and len(set(energies.values())) == 1

        heavier = {**vehicle(), "mass_kg": 4000.0}
        with httpx.Client(base_url=url, timeout=30) as c:
            r = c.put("/v1/vehicles/v", json=heavier, headers={"If-Match": '"1"'})
            assert r.status_code == 200 and r.headers["etag"] == '"2"'
        after = {}
        for _ in range(400):  # both caches follow version 2
            with httpx.Client(base_url=url, timeout=30) as c:
                who = c.get("/healthz").json()["instance"]
                after.setdefault(who, c.post("/v1/routes", json=ROUTE).json()["energy_wh"])
            if len(after) == 2:
                break
        assert len(after) == 2
        base = next(iter(energies.values()))
        assert all(e > base for e in after.values())
        assert len(set(after.values())) == 1
    finally:
        srv.stop()
