"""The document store on every backend: versions, paging, atomicity, concurrency, persistence.

Every test taking ``store`` (or ``location``) runs on SQLite in memory, on a SQLite file and on
a real PostgreSQL server (``tests/pg_server.py``): the backends have the same semantics.
"""

from __future__ import annotations

import json
import multiprocessing
import sqlite3
import subprocess
import sys
import threading

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from api.core.store import Store, StoreError, VersionConflict, open_store
from api.core.store.postgres import PostgresStore, redact_url
from api.core.store.sqlite import SQLiteStore

BACKENDS = ["memory", "sqlite", "postgresql"]


@pytest.fixture(params=BACKENDS)
def location(request, tmp_path):
    """Where a store of each backend lives (the PostgreSQL database is fresh and empty)."""
    if request.param == "memory":
        return None
    if request.param == "sqlite":
        return str(tmp_path / "db.sqlite")
    return request.getfixturevalue("pg_url")


@pytest.fixture
def store(location):
    st_ = open_store(location)
    yield st_
    st_.close()


@pytest.fixture(params=["sqlite", "postgresql"])
def shared_location(request, tmp_path):
    """A database that several stores (threads, processes) can open: file or server."""
    if request.param == "sqlite":
        return str(tmp_path / "db.sqlite")
    return request.getfixturevalue("pg_url")


def test_open_store_chooses_the_backend(location):
    st_ = Store(location)  # Store(location) is open_store(location)
    try:
        expected = {None: "memory"}.get(
            location,
            "postgresql" if location and location.startswith("postgresql://") else "sqlite",
        )
        assert st_.backend == expected
        assert isinstance(st_, PostgresStore if expected == "postgresql" else SQLiteStore)
        assert st_.schema_version == 2
        st_.ping()
    finally:
        st_.close()


def test_put_get_versions_and_revisions(store):
    a1 = store.put("network", "a", '{"x": 1}', summary={"nodes": 3})
    assert (a1.version, a1.created_at == a1.updated_at) == (1, True)
    a2 = store.put("network", "a", '{"x": 2}', summary={"nodes": 4})
    b1 = store.put("vehicle", "a", '{"y": 1}')  # same id, other kind: independent
    assert a2.version == 2 and b1.version == 1
    assert a1.revision < a2.revision < b1.revision
    got = store.get("network", "a")
    assert got.json() == {"x": 2} and got.summary == {"nodes": 4} and got.version == 2
    assert got.created_at == a1.created_at and got.updated_at == a2.updated_at
    assert got.body_bytes == len(b'{"x": 2}') == a2.body_bytes
    assert store.revision("network", "a") == a2.revision
    assert store.get("network", "zz") is None and store.revision("network", "zz") is None


def test_returned_document_equals_the_stored_one(store):
    body = json.dumps({"name": "Fahrzeug \u00e9\u00e8 \u2603", "n": [1, 2.5]})
    put = store.put("vehicle", "u", body, summary={"k": "\u2603"})
    assert store.get("vehicle", "u") == put
    assert put.body_bytes == len(body.encode())
    listed = store.list("vehicle", bodies=True)[0][0]
    assert listed == put


def test_revision_never_repeats_after_delete_and_recreate(store):
    first = store.put("network", "n", "{}")
    assert store.delete("network", "n") is True
    assert store.delete("network", "n") is False
    again = store.put("network", "n", "{}")
    assert again.version == 1
    assert again.revision > first.revision


def test_expected_version(store):
    store.put("vehicle", "v", "1", expected_version=0)
    with pytest.raises(VersionConflict, match="version 1, not the expected 0"):
        store.put("vehicle", "v", "2", expected_version=0)
    store.put("vehicle", "v", "2", expected_version=1)
    assert store.get("vehicle", "v").body == "2"
    with pytest.raises(VersionConflict) as info:
        store.put("vehicle", "w", "1", expected_version=3)
    assert (info.value.expected, info.value.current) == (3, 0)
    assert store.get("vehicle", "w") is None


def test_precondition_sees_the_stored_version(store):
    seen = []

    def only_absent(current):
        seen.append(current)
        return current == 0

    store.put("vehicle", "p", "1", precondition=only_absent)
    with pytest.raises(VersionConflict, match="is at version 1"):
        store.put("vehicle", "p", "2", precondition=only_absent)
    with pytest.raises(VersionConflict, match="is absent"):
        store.delete("vehicle", "q", precondition=lambda v: v > 0)
    assert seen == [0, 1] and store.get("vehicle", "p").body == "1"


def test_paging(store):
    for i in range(7):
        store.put("vehicle", f"v{i}", json.dumps(i))
    store.put("network", "other", "{}")
    pages = [store.list("vehicle", limit=3, offset=o) for o in (0, 3, 6, 9)]
    assert [p[1] for p in pages] == [7, 7, 7, 7]
    assert [len(p[0]) for p in pages] == [3, 3, 1, 0]
    ids = [d.id for p in pages for d in p[0]]
    assert ids == [f"v{i}" for i in range(7)]
    assert all(d.body == "" for p in pages for d in p[0])
    assert [d.json() for d in store.list("vehicle", limit=2, bodies=True)[0]] == [0, 1]
    assert store.list("vehicle", limit=0) == ([], 7)
    with pytest.raises(ValueError, match="non-negative"):
        store.list("vehicle", limit=-1)
    with pytest.raises(ValueError, match="non-negative"):
        store.list("vehicle", offset=-1)


def test_listing_orders_ids_by_their_bytes(store):
    ids = ["b", "B", "a-1", "a_1", "a.1", "Z9", "\u00e9", "aa", "a"]
    for doc_id in ids:
        store.put("vehicle", doc_id, "{}")
    listed = [d.id for d in store.list("vehicle", limit=100)[0]]
    assert listed == sorted(ids, key=lambda s: s.encode())


def test_failed_update_leaves_nothing(store):
    store.put("observations", "n", '{"count": 1}')

    def boom(doc):
        raise RuntimeError("fails half way")

    with pytest.raises(RuntimeError):
        store.update("observations", "n", boom)
    doc = store.get("observations", "n")
    assert doc.version == 1 and doc.json() == {"count": 1}
    # and the store is still writable (the transaction was rolled back, not left open)
    store.put("observations", "n", '{"count": 5}')
    assert store.get("observations", "n").version == 2


def test_delete_expected_version_and_cascade(store):
    store.put("network", "n", "{}")
    store.put("network", "n", "{}")
    store.put("observations", "n", '{"records": []}')
    with pytest.raises(VersionConflict):
        store.delete("network", "n", expected_version=1, cascade=[("observations", "n")])
    assert store.get("network", "n") is not None and store.get("observations", "n") is not None
    rev = store.revision("observations", "n")
    assert store.delete("network", "n", expected_version=2, cascade=[("observations", "n")])
    assert store.get("network", "n") is None and store.get("observations", "n") is None
    assert store.delete("network", "n", expected_version=0) is False
    store.put("vehicle", "v", "{}")
    assert store.revision("vehicle", "v") > rev


def test_delete_many(store):
    for i in range(4):
        store.put("vehicle", f"v{i}", "{}")
    assert store.delete_many([("vehicle", "v0"), ("vehicle", "v2"), ("vehicle", "nope")]) == 2
    assert [d.id for d in store.list("vehicle")[0]] == ["v1", "v3"]
    assert store.delete_many([]) == 0


def test_revisions_in_one_query(store):
    a = store.put("network", "n", "{}")
    b = store.put("vehicle", "v", "{}")
    keys = [("vehicle", "v"), ("network", "n"), ("observations", "n"), ("network", "zz")]
    assert store.revisions(keys) == {("network", "n"): a.revision, ("vehicle", "v"): b.revision}
    assert store.revisions([]) == {}
    assert {k: store.revision(*k) for k in keys[:2]} == store.revisions(keys[:2])


def _increment(doc):
    n = 0 if doc is None else doc.json()["count"]
    return json.dumps({"count": n + 1}), None


def test_concurrent_updates_lose_nothing(store):
    threads, per_thread = 8, 25
    errors = []

    def work():
        try:
            for _ in range(per_thread):
                store.update("observations", "n", _increment)
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    ts = [threading.Thread(target=work) for _ in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert errors == []
    doc = store.get("observations", "n")
    assert doc.json()["count"] == threads * per_thread
    assert doc.version == threads * per_thread


@pytest.mark.parametrize("existing", [False, True])
def test_racing_conditional_writes_one_winner(shared_location, existing):
    """Several stores (as several instances) race to write the same version: one wins."""
    stores = [open_store(shared_location) for _ in range(4)]
    try:
        if existing:
            stores[0].put("vehicle", "race", "0")
        for round_ in range(10):
            start = threading.Barrier(len(stores))
            base = 0 if not existing else stores[0].get("vehicle", "race").version
            outcome = [None] * len(stores)

            def work(k, base=base, start=start, round_=round_, outcome=outcome):
                start.wait(10)
                try:
                    outcome[k] = stores[k].put(
                        "vehicle", "race", json.dumps([round_, k]), expected_version=base
                    )
                except VersionConflict as exc:
                    outcome[k] = exc

            ts = [threading.Thread(target=work, args=(k,)) for k in range(len(stores))]
            for t in ts:
                t.start()
            for t in ts:
                t.join(30)
            wins = [o for o in outcome if not isinstance(o, VersionConflict)]
            assert len(wins) == 1, outcome
            assert wins[0].version == base + 1
            assert stores[1].get("vehicle", "race").body == wins[0].body
            if not existing:
                stores[0].delete("vehicle", "race")
    finally:
        for s in stores:
            s.close()


def _process_worker(location, n):
    st_ = open_store(location)
    for _ in range(n):
        st_.update("observations", "n", _increment)
    st_.close()


def test_concurrent_processes_lose_nothing(shared_location):
    open_store(shared_location).close()
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_process_worker, args=(shared_location, 20)) for _ in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0, 0, 0]
    st_ = open_store(shared_location)
    assert st_.get("observations", "n").json()["count"] == 60
    st_.close()


def test_persists_across_reopen(shared_location):
    st_ = open_store(shared_location)
    st_.put("vehicle", "v", '{"Km": 1}')
    st_.close()
    st2 = open_store(shared_location)
    assert st2.get("vehicle", "v").json() == {"Km": 1}
    assert st2.put("vehicle", "v", "{}").version == 2
    st2.close()


def test_sqlite_uses_wal(tmp_path):
    path = tmp_path / "db.sqlite"
    open_store(str(path)).close()
    mode = sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone()[0]
    assert mode == "wal"


def test_uncommitted_write_is_absent_after_crash(tmp_path):
    """A SQLite writer that dies inside its transaction leaves no partial row behind."""
    path = tmp_path / "db.sqlite"
    writer = open_store(str(path))
    writer.put("vehicle", "keep", "1")
    writer.close()
    code = (
        "import os, sqlite3, sys\n"
        "c = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
        "c.execute('BEGIN IMMEDIATE')\n"
        'c.execute("INSERT INTO documents (kind, id, version, revision, body, summary,'
        " created_at, updated_at) VALUES ('vehicle','lost',1,99,'x','{}',0,0)\")\n"
        "c.execute(\"UPDATE documents SET body='corrupt' WHERE id='keep'\")\n"
        "os._exit(0)\n"  # dies without COMMIT
    )
    subprocess.run([sys.executable, "-c", code, str(path)], check=True, timeout=30)
    st_ = open_store(str(path))
    assert st_.get("vehicle", "lost") is None
    assert st_.get("vehicle", "keep").body == "1"


def test_uncommitted_postgres_write_is_absent_after_crash(pg_url):
    """A PostgreSQL client killed inside its transaction leaves nothing behind."""
    writer = open_store(pg_url)
    writer.put("vehicle", "keep", "1")
    writer.close()
    code = (
        "import os, sys, psycopg\n"
        "c = psycopg.connect(sys.argv[1])\n"
        'c.execute("INSERT INTO documents (kind, id, version, revision, body, summary,'
        " created_at, updated_at) VALUES ('vehicle','lost',1,99,'x','{}',0,0)\")\n"
        "c.execute(\"UPDATE documents SET body='corrupt' WHERE id='keep'\")\n"
        "os.kill(os.getpid(), 9)\n"
    )
    done = subprocess.run([sys.executable, "-c", code, pg_url], timeout=60)
    assert done.returncode == -9
    st_ = open_store(pg_url)
    assert st_.get("vehicle", "lost") is None
    assert st_.get("vehicle", "keep").body == "1"
    st_.close()


def test_missing_directory_is_a_clear_error(tmp_path):
    with pytest.raises(StoreError, match="directory does not exist"):
        open_store(tmp_path / "nope" / "db.sqlite")


def test_unknown_postgres_database_is_a_clear_error(pg_server):
    url = pg_server.url("no_such_database")
    with pytest.raises(StoreError, match='cannot connect to PostgreSQL.*"no_such_database"'):
        open_store(url)


def test_redacted_url_hides_the_password():
    assert redact_url("postgresql://u:s3cret@db.example:5433/evplan?sslmode=require") == (
        "postgresql://u:***@db.example:5433/evplan?sslmode=require"
    )
    assert redact_url("postgresql://u@h/db") == "postgresql://u@h/db"


_key = st.sampled_from(["a", "b", "c"])
_op = st.one_of(
    st.tuples(st.just("put"), _key, st.none() | st.integers(0, 3)),
    st.tuples(st.just("delete"), _key, st.none() | st.integers(0, 3)),
)


@settings(
    max_examples=15,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(ops=st.lists(_op, max_size=12))
def test_backends_agree_on_any_sequence(pg_server, ops):
    """The same operations give the same versions, conflicts and listings on SQLite and on
    PostgreSQL (a peer implementation of the same semantics)."""
    url = pg_server.create_database()
    stores = [open_store(None), open_store(url)]
    try:
        results = []
        for st_ in stores:
            out = []
            for op, key, expected in ops:
                try:
                    if op == "put":
                        doc = st_.put(
                            "vehicle", key, json.dumps(len(out)), expected_version=expected
                        )
                        out.append(("put", doc.version, doc.body))
                    else:
                        out.append(("del", st_.delete("vehicle", key, expected_version=expected)))
                except VersionConflict as exc:
                    out.append(("conflict", exc.expected, exc.current))
            listed = [(d.id, d.version, d.body) for d in st_.list("vehicle", bodies=True)[0]]
            results.append((out, listed))
        assert results[0] == results[1]
    finally:
        for st_ in stores:
            st_.close()
        pg_server.drop_database(url)


def test_connections_ended_by_the_server_are_replaced(pg_url):
    """Pooled connections the server ended (a restart, an administrator) are dropped when
    taken from the pool: the next operations succeed without a 503."""
    import time

    import psycopg

    st_ = open_store(pg_url, pool_min=3)
    try:
        st_.put("vehicle", "v", "1")
        for _ in range(3):
            assert st_.get("vehicle", "v").body == "1"
        with psycopg.connect(pg_url, autocommit=True) as admin:
            ended = admin.execute(
                "SELECT count(*) FILTER (WHERE pg_terminate_backend(pid)) FROM pg_stat_activity"
                " WHERE datname = current_database() AND pid <> pg_backend_pid()"
            ).fetchone()[0]
        assert ended >= 1
        time.sleep(0.2)  # the terminations reach the sockets
        for k in range(6):
            assert st_.put("vehicle", "v", str(k)).version == k + 2
            assert st_.get("vehicle", "v").body == str(k)
    finally:
        st_.close()
