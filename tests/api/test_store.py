"""The SQLite document store: versions, paging, atomicity, concurrency, persistence."""

from __future__ import annotations

import json
import multiprocessing
import sqlite3
import threading

import pytest

from api.core.store import Store, VersionConflict


@pytest.fixture(params=["memory", "file"])
def store(request, tmp_path):
    st = Store(None if request.param == "memory" else tmp_path / "db.sqlite")
    yield st
    st.close()


def test_put_get_versions_and_revisions(store):
    a1 = store.put("network", "a", '{"x": 1}', summary={"nodes": 3})
    assert (a1.version, a1.created_at == a1.updated_at) == (1, True)
    a2 = store.put("network", "a", '{"x": 2}', summary={"nodes": 4})
    b1 = store.put("vehicle", "a", '{"y": 1}')  # same id, other kind: independent
    assert a2.version == 2 and b1.version == 1
    assert a1.revision < a2.revision < b1.revision
    got = store.get("network", "a")
    assert got.json() == {"x": 2} and got.summary == {"nodes": 4} and got.version == 2
    assert got.created_at == a1.created_at
    assert store.revision("network", "a") == a2.revision
    assert store.get("network", "zz") is None and store.revision("network", "zz") is None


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


def test_paging(store):
    for i in range(7):
        store.put("vehicle", f"v{i}", json.dumps(i))
    store.put("network", "other", "{}")
    pages = [store.list("vehicle", limit=3, offset=o) for o in (0, 3, 6, 9)]
    assert [p[1] for p in pages] == [7, 7, 7, 7]
    ids = [d.id for p in pages for d in p[0]]
    assert ids == [f"v{i}" for i in range(7)]
    assert all(d.body == "" for p in pages for d in p[0])
    with pytest.raises(ValueError, match="non-negative"):
        store.list("vehicle", limit=-1)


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


def _process_worker(path, n):
    st = Store(path)
    for _ in range(n):
        st.update("observations", "n", _increment)
    st.close()


def test_concurrent_processes_lose_nothing(tmp_path):
    path = str(tmp_path / "db.sqlite")
    Store(path).close()
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_process_worker, args=(path, 20)) for _ in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0, 0, 0]
    assert Store(path).get("observations", "n").json()["count"] == 60


def test_persists_across_reopen_and_uses_wal(tmp_path):
    path = tmp_path / "db.sqlite"
    st = Store(path)
    st.put("vehicle", "v", '{"Km": 1}')
    st.close()
    st2 = Store(path)
    assert st2.get("vehicle", "v").json() == {"Km": 1}
    st2.close()
    mode = sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone()[0]
    assert mode == "wal"


def test_uncommitted_write_is_absent_after_crash(tmp_path):
    """A writer that dies inside its transaction leaves no partial row behind."""
    path = tmp_path / "db.sqlite"
    Store(path).put("vehicle", "keep", "1")
    code = (
        "import os, sqlite3, sys\n"
        "c = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
        "c.execute('BEGIN IMMEDIATE')\n"
        "c.execute(\"INSERT INTO documents VALUES ('vehicle','lost',1,99,'x','{}',0,0)\")\n"
        "c.execute(\"UPDATE documents SET body='corrupt' WHERE id='keep'\")\n"
        "os._exit(0)\n"  # dies without COMMIT
    )
    import subprocess
    import sys

    subprocess.run([sys.executable, "-c", code, str(path)], check=True, timeout=30)
    st = Store(path)
    assert st.get("vehicle", "lost") is None
    assert st.get("vehicle", "keep").body == "1"


def test_missing_directory_is_a_clear_error(tmp_path):
    from api.core.store import StoreError

    with pytest.raises(StoreError, match="directory does not exist"):
        Store(tmp_path / "nope" / "db.sqlite")


def test_revisions_in_one_query(store):
    a = store.put("network", "n", "{}")
    b = store.put("vehicle", "v", "{}")
    keys = [("vehicle", "v"), ("network", "n"), ("observations", "n"), ("network", "zz")]
    assert store.revisions(keys) == {("network", "n"): a.revision, ("vehicle", "v"): b.revision}
    assert store.revisions([]) == {}
    assert {k: store.revision(*k) for k in keys[:2]} == store.revisions(keys[:2])
