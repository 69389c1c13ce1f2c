"""Faults, on loopback: ``kill -9`` of a real ``evplan serve`` (SQLite file) while four
clients write; after a restart every acknowledged write is there with its body, and the
database passes ``PRAGMA integrity_check``."""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

import httpx
import pytest

from tests.api.test_app import vehicle
from tests.live_server import ServeProcess, server_env

ROUNDS = 3
CLIENTS = 4


def _serve(db: Path) -> ServeProcess:
    return ServeProcess(db, server_env(EVPLAN_WARM_UP="false"), args=["--no-access-log"])


@pytest.mark.parametrize("round_", range(ROUNDS))
def test_kill_9_during_writes_loses_no_acknowledged_write(tmp_path, round_):
    db = tmp_path / "evplan.sqlite3"
    srv = _serve(db)
    url = srv.url
    acknowledged: dict[str, float] = {}
    lock = threading.Lock()
    stop = threading.Event()

    def writer(k: int):
        with httpx.Client(base_url=url, timeout=5) as c:
            i = 0
            while not stop.is_set():
                doc_id = f"c{k}-{i}"
                body = {**vehicle(), "mass_kg": 1000.0 + i}
                try:
                    r = c.put(f"/v1/vehicles/{doc_id}", json=body)
                except httpx.HTTPError:
                    return  # the server is gone: this write was never acknowledged
                if r.status_code == 201:
                    with lock:
                        acknowledged[doc_id] = body["mass_kg"]
                i += 1

    threads = [threading.Thread(target=writer, args=(k,)) for k in range(CLIENTS)]
    for th in threads:
        th.start()
    deadline = time.monotonic() + 30
    while len(acknowledged) < 20 * (round_ + 1) and time.monotonic() < deadline:
        time.sleep(0.01)
    srv.kill()  # mid-write: the clients are still sending
    stop.set()
    for th in threads:
        th.join(10)
    assert len(acknowledged) >= 20

    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    srv = _serve(db)
    try:
        with httpx.Client(base_url=srv.url, timeout=10) as c:
            for doc_id, mass in acknowledged.items():
                r = c.get(f"/v1/vehicles/{doc_id}")
                assert r.status_code == 200, (doc_id, r.text)
                assert r.json()["vehicle"]["mass_kg"] == mass
            total = c.get("/v1/vehicles", params={"limit": 1}).json()["total"]
            assert total >= len(acknowledged)  # at most the writes in flight are extra
            assert total <= len(acknowledged) + CLIENTS
    finally:
        srv.stop()
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
