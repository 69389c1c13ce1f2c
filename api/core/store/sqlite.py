"""The SQLite backend of the store: the embedded default, one file (or memory).

Durability and concurrency:

- one file, WAL journal, ``synchronous=FULL``: a committed write survives a crash or power loss,
  an interrupted one leaves no trace (every write is one transaction);
- one connection per thread (``check_same_thread`` stays on), ``BEGIN IMMEDIATE`` for every
  write so read-modify-write sequences (:meth:`SQLiteStore.update`) are serialised across
  threads and across processes on one machine, with a busy timeout instead of "database is
  locked" errors;
- ``":memory:"`` (or ``None``) keeps everything in one shared connection guarded by a lock, for
  tests and throw-away servers.

The schema is migrated at opening (:mod:`api.core.store.migrations`). The class knows nothing
of HTTP; :mod:`api.services` are its users in the service.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .base import (
    Document,
    Store,
    StoreError,
    StoreUnavailable,
    VersionConflict,
    check_conditions,
    check_page,
)
from .migrations import migrate_sqlite

__all__ = ["SQLiteStore", "VersionConflict"]

#: sqlite3.OperationalError messages that mean "try again later", not a programming error.
_TRANSIENT = ("locked", "busy", "unable to open", "disk i/o", "readonly", "full")


def _transient(exc: sqlite3.Error) -> bool:
    return isinstance(exc, sqlite3.OperationalError) and any(
        word in str(exc).lower() for word in _TRANSIENT
    )


class SQLiteStore(Store):
    """SQLite repository of JSON documents (:class:`api.core.store.Store`).

    Parameters
    ----------
    path : str or pathlib.Path or None
        Database file (created with its tables if absent); ``None`` or ``":memory:"`` for a
        private in-memory database.
    timeout_s : float
        How long a writer waits for another writer's lock before failing [s].
    """

    def __init__(self, path: str | Path | None = None, *, timeout_s: float = 30.0):
        self.path = ":memory:" if path in (None, ":memory:") else str(Path(path))
        self.timeout_s = float(timeout_s)
        self._local = threading.local()
        self._memory = self.path == ":memory:"
        self._lock = threading.RLock() if self._memory else None
        self._shared: sqlite3.Connection | None = None
        self._all: list[sqlite3.Connection] = []
        self._all_lock = threading.Lock()
        if not self._memory:
            parent = Path(self.path).parent
            if not parent.is_dir():
                raise StoreError(f"database directory does not exist: {parent}")
        self.backend = "memory" if self._memory else "sqlite"
        self.location = self.path
        conn = self._connect()
        with self._guard():
            try:
                self.schema_version = migrate_sqlite(conn, self.path)
            except sqlite3.Error as exc:
                raise StoreError(f"cannot migrate database {self.path}: {exc}") from exc

    # -- connections -----------------------------------------------------------------------
    def _open(self, check_same_thread: bool) -> sqlite3.Connection:
        try:
            conn = sqlite3.connect(
                self.path,
                timeout=self.timeout_s,
                isolation_level=None,  # explicit BEGIN / COMMIT only
                check_same_thread=check_same_thread,
            )
            if not self._memory:
                conn.execute("PRAGMA journal_mode=WAL")
                conn.execute("PRAGMA synchronous=FULL")
            conn.execute(f"PRAGMA busy_timeout={int(self.timeout_s * 1000)}")
        except sqlite3.Error as exc:
            raise StoreError(f"cannot open database {self.path}: {exc}") from exc
        with self._all_lock:
            self._all.append(conn)
        return conn

    def _connect(self) -> sqlite3.Connection:
        if self._memory:
            if self._shared is None:
                self._shared = self._open(check_same_thread=False)
            return self._shared
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = self._open(check_same_thread=True)
            self._local.conn = conn
        return conn

    def _guard(self):
        return self._lock if self._lock is not None else _NullLock()

    def close(self) -> None:
        """Close every connection this store opened."""
        with self._all_lock:
            conns, self._all = self._all, []
        for conn in conns:
            try:
                conn.close()
            except sqlite3.ProgrammingError:
                # A connection of another thread: sqlite closes it when that thread ends.
                pass
        self._shared = None
        self._local = threading.local()

    # -- transactions ----------------------------------------------------------------------
    def _write(self, fn: Callable[[sqlite3.Connection], Any]) -> Any:
        with self._guard():
            conn = self._connect()
            try:
                conn.execute("BEGIN IMMEDIATE")
            except sqlite3.Error as exc:
                raise self._unavailable(exc) from exc
            try:
                result = fn(conn)
                conn.execute("COMMIT")
            except BaseException as exc:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                if isinstance(exc, sqlite3.Error) and _transient(exc):
                    raise self._unavailable(exc) from exc
                raise
            return result

    def _unavailable(self, exc: sqlite3.Error) -> StoreError:
        if _transient(exc):
            return StoreUnavailable(f"database {self.path} is unavailable: {exc}")
        return StoreError(f"database {self.path}: {exc}")

    def _read(self, sql: str, params: tuple) -> list[tuple]:
        with self._guard():
            try:
                return self._connect().execute(sql, params).fetchall()
            except sqlite3.Error as exc:
                if _transient(exc):
                    raise self._unavailable(exc) from exc
                raise

    @staticmethod
    def _next_revision(conn: sqlite3.Connection) -> int:
        conn.execute("UPDATE counters SET value = value + 1 WHERE name = 'revision'")
        return conn.execute("SELECT value FROM counters WHERE name = 'revision'").fetchone()[0]

    @staticmethod
    def _put_locked(conn, kind, doc_id, body, summary) -> Document:
        now = time.time()
        rev = SQLiteStore._next_revision(conn)
        row = conn.execute(
            "SELECT version, created_at FROM documents WHERE kind = ? AND id = ?", (kind, doc_id)
        ).fetchone()
        summary_txt = json.dumps(summary or {})
        size = len(body.encode("utf-8", "surrogatepass"))
        if row is None:
            version, created = 1, now
            conn.execute(
                "INSERT INTO documents (kind, id, version, revision, body, summary, created_at,"
                " updated_at, body_bytes) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (kind, doc_id, version, rev, body, summary_txt, created, now, size),
            )
        else:
            version, created = row[0] + 1, row[1]
            conn.execute(
                "UPDATE documents SET version = ?, revision = ?, body = ?, summary = ?,"
                " updated_at = ?, body_bytes = ? WHERE kind = ? AND id = ?",
                (version, rev, body, summary_txt, now, size, kind, doc_id),
            )
        return Document(kind, doc_id, version, rev, body, dict(summary or {}), created, now, size)

    # -- public API ------------------------------------------------------------------------
    def put(
        self,
        kind: str,
        doc_id: str,
        body: str,
        *,
        summary: dict | None = None,
        expected_version: int | None = None,
        precondition: Callable[[int], bool] | None = None,
    ) -> Document:
        """Create or replace a document in one transaction (:meth:`Store.put`)."""

        def op(conn):
            self._check_locked(conn, kind, doc_id, expected_version, precondition)
            return self._put_locked(conn, kind, doc_id, body, summary)

        return self._write(op)

    @staticmethod
    def _check_locked(conn, kind, doc_id, expected_version, precondition) -> int:
        """The stored version (0 if absent) after checking the write's conditions."""
        if expected_version is None and precondition is None:
            return -1
        row = conn.execute(
            "SELECT version FROM documents WHERE kind = ? AND id = ?", (kind, doc_id)
        ).fetchone()
        current = 0 if row is None else int(row[0])
        check_conditions(kind, doc_id, current, expected_version, precondition)
        return current

    def update(
        self,
        kind: str,
        doc_id: str,
        fn: Callable[[Document | None], tuple[str, dict | None]],
    ) -> Document:
        """Read-modify-write one document atomically (:meth:`Store.update`): under the
        write lock of ``BEGIN IMMEDIATE``."""

        def op(conn):
            current = self._get_conn(conn, kind, doc_id)
            body, summary = fn(current)
            return self._put_locked(conn, kind, doc_id, body, summary)

        return self._write(op)

    @staticmethod
    def _get_conn(conn, kind, doc_id) -> Document | None:
        row = conn.execute(
            "SELECT version, revision, body, summary, created_at, updated_at, body_bytes"
            " FROM documents WHERE kind = ? AND id = ?",
            (kind, doc_id),
        ).fetchone()
        if row is None:
            return None
        return Document(kind, doc_id, *row[:3], json.loads(row[3]), *row[4:])

    def get(self, kind: str, doc_id: str) -> Document | None:
        """The stored document, or ``None``."""
        with self._guard():
            try:
                return self._get_conn(self._connect(), kind, doc_id)
            except sqlite3.Error as exc:
                if _transient(exc):
                    raise self._unavailable(exc) from exc
                raise

    def revision(self, kind: str, doc_id: str) -> int | None:
        """The document's store-wide revision without reading its body, or ``None``."""
        rows = self._read(
            "SELECT revision FROM documents WHERE kind = ? AND id = ?", (kind, doc_id)
        )
        return rows[0][0] if rows else None

    def revisions(self, keys: list[tuple[str, str]]) -> dict[tuple[str, str], int]:
        """Revisions of several documents in one query (:meth:`Store.revisions`)."""
        if not keys:
            return {}
        one = "SELECT kind, id, revision FROM documents WHERE kind = ? AND id = ?"
        params = tuple(x for key in keys for x in key)  # point lookups on the primary key
        rows = self._read(" UNION ALL ".join([one] * len(keys)), params)
        return {(r[0], r[1]): r[2] for r in rows}

    def delete(
        self,
        kind: str,
        doc_id: str,
        *,
        expected_version: int | None = None,
        precondition: Callable[[int], bool] | None = None,
        cascade: list[tuple[str, str]] | tuple = (),
    ) -> bool:
        """Delete a document (and ``cascade``) in one transaction (:meth:`Store.delete`)."""

        def op(conn):
            self._check_locked(conn, kind, doc_id, expected_version, precondition)
            cur = conn.execute("DELETE FROM documents WHERE kind = ? AND id = ?", (kind, doc_id))
            n = cur.rowcount
            for k, i in cascade:
                n += conn.execute(
                    "DELETE FROM documents WHERE kind = ? AND id = ?", (k, i)
                ).rowcount
            if n:
                self._next_revision(conn)
            return cur.rowcount > 0

        return self._write(op)

    def delete_many(self, keys: list[tuple[str, str]]) -> int:
        """Delete several documents in one transaction; the number that existed."""

        def op(conn):
            n = 0
            for kind, doc_id in keys:
                n += conn.execute(
                    "DELETE FROM documents WHERE kind = ? AND id = ?", (kind, doc_id)
                ).rowcount
            if n:
                self._next_revision(conn)
            return n

        return self._write(op)

    def list(
        self, kind: str, *, limit: int = 50, offset: int = 0, bodies: bool = False
    ) -> tuple[list[Document], int]:
        """One page of a collection, ordered by id, and its total (:meth:`Store.list`)."""
        check_page(limit, offset)
        with self._guard():
            conn = self._connect()
            # One read transaction so that the page and the total agree.
            try:
                conn.execute("BEGIN")
                try:
                    total = conn.execute(
                        "SELECT COUNT(*) FROM documents WHERE kind = ?", (kind,)
                    ).fetchone()[0]
                    body = "body" if bodies else "''"
                    rows = conn.execute(
                        f"SELECT id, version, revision, {body}, summary, created_at, updated_at,"
                        " body_bytes FROM documents WHERE kind = ? ORDER BY id LIMIT ? OFFSET ?",
                        (kind, limit, offset),
                    ).fetchall()
                finally:
                    conn.execute("COMMIT")
            except sqlite3.Error as exc:
                if _transient(exc):
                    raise self._unavailable(exc) from exc
                raise
        items = [Document(kind, *r[:4], json.loads(r[4]), *r[5:]) for r in rows]
        return items, total


class _NullLock:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
