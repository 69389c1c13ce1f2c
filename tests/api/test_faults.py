"""Faults, on loopback: ``kill -9`` of a real ``evplan serve`` (SQLite file) while four
clients write; after a restart every acknowledged write is there with its body, and the
database passes ``PRAGMA integrity_check``."""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from tests.api.test_app import vehicle

ROOT = Path(__file__).resolve().parents[2]
ROUNDS = 3
CLIENTS = 4


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(db: Path) -> tuple[subprocess.Popen, str]:
    port = _free_port()
    cmd = [sys.executable, "-m", "api.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    cmd += ["--db", str(db), "--log-level", "warning", "--no-access-log"]
    env = {**os.environ, "EVPLAN_WARM_UP": "false"}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.05)
    proc.kill()
    raise RuntimeError("evplan serve did not start")


@pytest.mark.parametrize("round_", range(ROUNDS))
def test_kill_9_during_writes_loses_no_acknowledged_write(tmp_path, round_):
    db = tmp_path / "evplan.sqlite3"
    proc, url = _serve(db)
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
    os.kill(proc.pid, signal.SIGKILL)  # mid-write: the clients are still sending
    proc.wait(10)
    stop.set()
    for th in threads:
        th.join(10)
    assert len(acknowledged) >= 20

    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    proc, url = _serve(db)
    try:
        with httpx.Client(base_url=url, timeout=10) as c:
            for doc_id, mass in acknowledged.items():
                r = c.get(f"/v1/vehicles/{doc_id}")
                assert r.status_code == 200, (doc_id, r.text)
                assert r.json()["vehicle"]["mass_kg"] == mass
            total = c.get("/v1/vehicles", params={"limit": 1}).json()["total"]
            assert total >= len(acknowledged)  # at most the writes in flight are extra
            assert total <= len(acknowledged) + CLIENTS
    finally:
        proc.terminate()
        proc.wait(20)
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
