"""Persistence of networks, vehicles and observations: a small SQLite document repository.

Documents are JSON text keyed by ``(kind, id)`` with a per-document ``version`` counter (1 on
creation, +1 on every replacement) and a store-wide ``revision`` that never repeats, so a cache
keyed by ``(id, revision)`` can never serve a deleted-and-recreated document's old content.

Durability and concurrency:

- one file, WAL journal, ``synchronous=FULL``: a committed write survives a crash or power loss,
  an interrupted one leaves no trace (every write is one transaction);
- one connection per thread (``check_same_thread`` stays on), ``BEGIN IMMEDIATE`` for every
  write so read-modify-write sequences (:meth:`Store.update`) are serialised across threads and
  across processes, with a busy timeout instead of "database is locked" errors;
- ``":memory:"`` (or ``None``) keeps everything in one shared connection guarded by a lock, for
  tests and throw-away servers.

The class knows nothing of HTTP; :mod:`api.services` are its users in the service.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Document", "Store", "StoreError", "VersionConflict"]

_SCHEMA = """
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


class StoreError(RuntimeError):
    """The database could not be opened or written."""


@dataclass(frozen=True)
class Document:
    """One stored document.

    Attributes
    ----------
    kind, id : str
        Collection (``"network"``, ``"vehicle"``, ``"observations"``) and key.
    version : int
        1 on creation, incremented by every replacement.
    revision : int
        Store-wide write counter at the last write; unique across all documents and deletions.
    body : str
        The document as JSON text.
    summary : dict
        Small metadata kept beside the body (listed without reading the body).
    created_at, updated_at : float
        Unix times [s].
    """

    kind: str
    id: str
    version: int
    revision: int
    body: str
    summary: dict
    created_at: float
    updated_at: float

    def json(self) -> Any:
        """The body parsed from JSON."""
        return json.loads(self.body)


class Store:
    """SQLite repository of JSON documents.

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
        conn = self._connect()
        with self._guard():
            conn.executescript(_SCHEMA)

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
            conn.execute("BEGIN IMMEDIATE")
            try:
                result = fn(conn)
            except BaseException:
                conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")
            return result

    def _read(self, sql: str, params: tuple) -> list[tuple]:
        with self._guard():
            return self._connect().execute(sql, params).fetchall()

    @staticmethod
    def _next_revision(conn: sqlite3.Connection) -> int:
        conn.execute("UPDATE counters SET value = value + 1 WHERE name = 'revision'")
        return conn.execute("SELECT value FROM counters WHERE name = 'revision'").fetchone()[0]

    @staticmethod
    def _put_locked(conn, kind, doc_id, body, summary) -> Document:
        now = time.time()
        rev = Store._next_revision(conn)
        row = conn.execute(
            "SELECT version, created_at FROM documents WHERE kind = ? AND id = ?", (kind, doc_id)
        ).fetchone()
        summary_txt = json.dumps(summary or {})
        if row is None:
            version, created = 1, now
            conn.execute(
                "INSERT INTO documents (kind, id, version, revision, body, summary, created_at,"
                " updated_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (kind, doc_id, version, rev, body, summary_txt, created, now),
            )
        else:
            version, created = row[0] + 1, row[1]
            conn.execute(
                "UPDATE documents SET version = ?, revision = ?, body = ?, summary = ?,"
                " updated_at = ? WHERE kind = ? AND id = ?",
                (version, rev, body, summary_txt, now, kind, doc_id),
            )
        return Document(kind, doc_id, version, rev, body, dict(summary or {}), created, now)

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
        """Create or replace a document in one transaction.

        Parameters
        ----------
        kind, doc_id : str
            Collection and key.
        body : str
            JSON text of the document (stored as given).
        summary : dict, optional
            Small JSON-serialisable metadata kept beside the body.
        expected_version : int, optional
            Replace only if the stored version equals this (0: only if absent); otherwise
            :class:`VersionConflict` is raised and nothing is written.
        precondition : callable, optional
            ``precondition(current_version) -> bool``, called inside the write transaction
            with the stored version (0 when absent); ``False`` raises :class:`VersionConflict`
            and nothing is written. Checked after ``expected_version``.

        Returns
        -------
        Document
            The stored document (``version == 1`` when it was created).
        """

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
        if expected_version is not None and current != expected_version:
            raise VersionConflict(kind, doc_id, expected_version, current)
        if precondition is not None and not precondition(current):
            raise VersionConflict(kind, doc_id, None, current)
        return current

    def update(
        self,
        kind: str,
        doc_id: str,
        fn: Callable[[Document | None], tuple[str, dict | None]],
    ) -> Document:
        """Read-modify-write one document atomically (no lost updates under concurrency).

        ``fn`` receives the current document (or ``None``) inside the write transaction and
        returns ``(body, summary)`` of the new content; an exception from ``fn`` rolls back.
        """

        def op(conn):
            current = self._get_conn(conn, kind, doc_id)
            body, summary = fn(current)
            return self._put_locked(conn, kind, doc_id, body, summary)

        return self._write(op)

    @staticmethod
    def _get_conn(conn, kind, doc_id) -> Document | None:
        row = conn.execute(
            "SELECT version, revision, body, summary, created_at, updated_at FROM documents"
            " WHERE kind = ? AND id = ?",
            (kind, doc_id),
        ).fetchone()
        if row is None:
            return None
        return Document(kind, doc_id, row[0], row[1], row[2], json.loads(row[3]), row[4], row[5])

    def get(self, kind: str, doc_id: str) -> Document | None:
        """The stored document, or ``None``."""
        with self._guard():
            return self._get_conn(self._connect(), kind, doc_id)

    def revision(self, kind: str, doc_id: str) -> int | None:
        """The document's store-wide revision without reading its body, or ``None``."""
        rows = self._read(
            "SELECT revision FROM documents WHERE kind = ? AND id = ?", (kind, doc_id)
        )
        return rows[0][0] if rows else None

    def revisions(self, keys: list[tuple[str, str]]) -> dict[tuple[str, str], int]:
        """Revisions of several documents in one query: ``{(kind, id): revision}`` of those
        that exist."""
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
        """Delete a document in one transaction; ``True`` if it existed.

        Parameters
        ----------
        kind, doc_id : str
            Collection and key.
        expected_version : int, optional
            Delete only if the stored version equals this (0: only if absent, a no-op);
            otherwise :class:`VersionConflict` is raised and nothing is deleted.
        precondition : callable, optional
            ``precondition(current_version) -> bool`` inside the transaction (0 when absent);
            ``False`` raises :class:`VersionConflict` and nothing is deleted.
        cascade : list of (str, str)
            Dependent documents ``(kind, id)`` deleted in the same transaction (whether or
            not the document itself existed), e.g. a network's observations.
        """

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
        """One page of a collection, ordered by id.

        Parameters
        ----------
        kind : str
            Collection.
        limit, offset : int
            Page size and documents skipped.
        bodies : bool
            Read the bodies too (otherwise ``body == ""``).

        Returns
        -------
        items : list of Document
        total : int
            Number of documents in the collection.
        """
        if limit < 0 or offset < 0:
            raise ValueError("limit and offset must be non-negative")
        with self._guard():
            conn = self._connect()
            # One read transaction so that the page and the total agree.
            conn.execute("BEGIN")
            try:
                total = conn.execute(
                    "SELECT COUNT(*) FROM documents WHERE kind = ?", (kind,)
                ).fetchone()[0]
                body = "body" if bodies else "''"
                rows = conn.execute(
                    f"SELECT id, version, revision, {body}, summary, created_at, updated_at"
                    " FROM documents WHERE kind = ? ORDER BY id LIMIT ? OFFSET ?",
                    (kind, limit, offset),
                ).fetchall()
            finally:
                conn.execute("COMMIT")
        items = [Document(kind, r[0], r[1], r[2], r[3], json.loads(r[4]), r[5], r[6]) for r in rows]
        return items, total


class VersionConflict(StoreError):
    """A write's ``expected_version`` or ``precondition`` did not hold.

    Attributes
    ----------
    expected : int or None
        The expected version (``None`` when a precondition failed).
    current : int
        The stored version at the time of the write (0: absent).
    """

    def __init__(self, kind: str, doc_id: str, expected: int | None, current: int):
        self.kind = kind
        self.id = doc_id
        self.expected = expected
        self.current = current
        if expected is None:
            state = "is absent" if current == 0 else f"is at version {current}"
            msg = f"{kind} {doc_id!r} {state}: the write's precondition does not hold"
        else:
            msg = f"{kind} {doc_id!r} is at version {current}, not the expected {expected}"
        super().__init__(msg)


class _NullLock:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
