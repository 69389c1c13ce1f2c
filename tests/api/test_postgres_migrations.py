"""Schema versions and migrations of the store, on SQLite and on PostgreSQL.

A database written by the previous schema (the releases before versioning: ``documents`` and
the revision counter, no ``schema_version``) is upgraded at opening and keeps its networks,
vehicles and observations, which the service then reads and plans on.
"""

from __future__ import annotations

import json
import sqlite3
import threading

import pytest
from fastapi.testclient import TestClient

from api.app import create_app
from api.core.store import StoreError, open_store
from api.core.store import migrations as mig

#: The schema the previous release created, verbatim (SQLite).
PREVIOUS_SQLITE = """
CREATE TABLE IF NOT EXISTS documents (
    kind        TEXT    NOT NULL,
    id          TEXT    NOT NULL,
    version     INTEGER NOT NULL,
    revision    INTEGER NOT NULL,
    body        TEXT    NOT NULL,
    summary     TEXT    NOT NULL DEFAULT '{}',
    created_at  REAL    NOT NULL,
    updated_at  REAL    NOT NULL,
    PRIMARY KEY (kind, id)
);
CREATE TABLE IF NOT EXISTS counters (
    name  TEXT PRIMARY KEY,
    value INTEGER NOT NULL
);
INSERT OR IGNORE INTO counters (name, value) VALUES ('revision', 0);
"""

#: The same schema on PostgreSQL (schema 1).
PREVIOUS_POSTGRES = [
    """CREATE TABLE documents (
        kind TEXT COLLATE "C" NOT NULL, id TEXT COLLATE "C" NOT NULL,
        version BIGINT NOT NULL, revision BIGINT NOT NULL, body TEXT NOT NULL,
        summary TEXT NOT NULL DEFAULT '{}', created_at DOUBLE PRECISION NOT NULL,
        updated_at DOUBLE PRECISION NOT NULL, PRIMARY KEY (kind, id))""",
    "CREATE SEQUENCE revisions",
]

VEHICLE = {
    "Km": 2.78e-5,
    "Kv": 1.946,
    "Kt": {"yard": 738.4},
    "mass_kg": 3200.0,
    "drivetrain_efficiency": 0.85,
    "cruise_speed_mps": 5.0,
}
NETWORK = {
    "nodes": [
        {"id": "a", "x_m": 0.0, "y_m": 0.0, "elevation_m": 0.0},
        {"id": "b", "x_m": 800.0, "y_m": 0.0, "elevation_m": 4.0},
    ],
    "edges": [{"source": "a", "target": "b", "terrain": "yard"}],
}
OBSERVATIONS = {"records": []}

#: (kind, id, version, revision, body, summary, created_at, updated_at) as the old store wrote
ROWS = [
    ("network", "pit", 3, 7, json.dumps(NETWORK), '{"nodes": 2, "edges": 1}', 100.0, 300.0),
    ("vehicle", "ute", 1, 8, json.dumps(VEHICLE), "{}", 200.0, 200.0),
    ("observations", "pit", 2, 9, json.dumps(OBSERVATIONS), "{}", 250.0, 260.0),
    ("vehicle", "\u00e9t\u00e9", 1, 5, '{"name": "\u2603"}', "{}", 50.0, 50.0),
]


def _write_previous_sqlite(path) -> None:
    conn = sqlite3.connect(path)
    conn.executescript(PREVIOUS_SQLITE)
    conn.executemany("INSERT INTO documents VALUES (?, ?, ?, ?, ?, ?, ?, ?)", ROWS)
    conn.execute("UPDATE counters SET value = 9 WHERE name = 'revision'")
    conn.commit()
    conn.close()


def _write_previous_postgres(url) -> None:
    import psycopg

    with psycopg.connect(url) as conn:
        for sql in PREVIOUS_POSTGRES:
            conn.execute(sql)
        conn.cursor().executemany(
            "INSERT INTO documents VALUES (%s, %s, %s, %s, %s, %s, %s, %s)", ROWS
        )
        conn.execute("SELECT setval('revisions', 9)")


@pytest.fixture(params=["sqlite", "postgresql"])
def previous(request, tmp_path):
    """A database written by the previous schema, with networks, vehicles, observations."""
    if request.param == "sqlite":
        location = str(tmp_path / "old.sqlite")
        _write_previous_sqlite(location)
    else:
        location = request.getfixturevalue("pg_url")
        _write_previous_postgres(location)
    return location


def _versions(store) -> list[int]:
    if store.backend == "postgresql":
        with store.pool.connection() as conn:
            rows = conn.execute("SELECT version FROM schema_version ORDER BY version").fetchall()
    else:
        conn = store._connect()
        rows = conn.execute("SELECT version FROM schema_version ORDER BY version").fetchall()
    return [r[0] for r in rows]


def test_upgrade_keeps_every_document(previous):
    store = open_store(previous)
    try:
        assert store.schema_version == mig.LATEST == 2
        assert _versions(store) == [1, 2]
        for kind, doc_id, version, rev, body, summary, created, updated in ROWS:
            doc = store.get(kind, doc_id)
            assert (doc.version, doc.revision, doc.body) == (version, rev, body)
            assert doc.summary == json.loads(summary)
            assert (doc.created_at, doc.updated_at) == (created, updated)
            assert doc.body_bytes == len(body.encode())  # backfilled by migration 2
        # the revision counter goes on above the old one; versions go on per document
        new = store.put("network", "pit", json.dumps(NETWORK))
        assert new.version == 4 and new.revision > 9
        assert [d.id for d in store.list("vehicle")[0]] == ["ute", "\u00e9t\u00e9"]
    finally:
        store.close()
    # opening again migrates nothing more
    again = open_store(previous)
    try:
        assert _versions(again) == [1, 2] and again.get("network", "pit").version == 4
    finally:
        again.close()


def test_service_reads_and_plans_on_an_upgraded_database(previous):
    app = create_app(previous)
    with TestClient(app) as client:
        got = client.get("/v1/vehicles/ute")
        assert got.status_code == 200 and got.headers["etag"] == '"1"'
        assert got.json()["vehicle"]["mass_kg"] == 3200.0
        assert client.get("/v1/networks/pit").headers["etag"] == '"3"'
        query = {
            "network_id": "pit",
            "vehicle_id": "ute",
            "battery": {"capacity_wh": 20000, "soc_initial": 0.9, "soc_min": 0.1},
            "origin": "a",
            "destination": "b",
            "objective": "time",
        }
        answer = client.post("/v1/routes", json=query)
        assert answer.status_code == 200 and answer.json()["path"] == ["a", "b"]
        obs = client.get("/v1/networks/pit/observations")
        assert obs.status_code == 200
    app.state.repository.store.close()


def test_a_newer_schema_is_refused(previous):
    open_store(previous).close()
    if previous.startswith("postgresql://"):
        import psycopg

        with psycopg.connect(previous) as conn:
            conn.execute("INSERT INTO schema_version VALUES (99, 0)")
    else:
        with sqlite3.connect(previous) as conn:
            conn.execute("INSERT INTO schema_version VALUES (99, 0)")
    with pytest.raises(StoreError, match="schema version 99 is newer than this evplan's"):
        open_store(previous)


def test_a_failed_migration_leaves_the_database_as_it_was(previous, monkeypatch):
    for steps in (mig.SQLITE, mig.POSTGRES):
        monkeypatch.setitem(steps, 2, [*steps[2], "THIS IS NOT SQL"])
    with pytest.raises(StoreError):
        open_store(previous)
    monkeypatch.undo()
    if previous.startswith("postgresql://"):
        import psycopg

        with psycopg.connect(previous) as conn:
            row = conn.execute("SELECT to_regclass('schema_version')").fetchone()
            cols = {
                r[0]
                for r in conn.execute(
                    "SELECT column_name FROM information_schema.columns"
                    " WHERE table_name = 'documents'"
                )
            }
        assert row[0] is None
    else:
        with sqlite3.connect(previous) as conn:
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master")}
            cols = {r[1] for r in conn.execute("PRAGMA table_info(documents)")}
        assert "schema_version" not in tables
    assert "body_bytes" not in cols
    store = open_store(previous)  # and the real migration still succeeds afterwards
    try:
        assert store.schema_version == 2 and store.get("vehicle", "ute").version == 1
    finally:
        store.close()


def test_instances_starting_together_migrate_once(pg_url):
    _write_previous_postgres(pg_url)
    opened, errors = [], []
    start = threading.Barrier(4)

    def open_one():
        start.wait(10)
        try:
            opened.append(open_store(pg_url))
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=open_one) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    try:
        assert errors == [] and len(opened) == 4
        assert {s.schema_version for s in opened} == {2}
        assert _versions(opened[0]) == [1, 2]
        assert opened[3].get("network", "pit").version == 3
    finally:
        for s in opened:
            s.close()


def test_an_empty_database_gets_the_latest_schema(tmp_path, pg_url):
    for location in (str(tmp_path / "new.sqlite"), pg_url):
        store = open_store(location)
        try:
            assert store.schema_version == 2 and _versions(store) == [1, 2]
            assert store.list("network") == ([], 0)
        finally:
            store.close()
