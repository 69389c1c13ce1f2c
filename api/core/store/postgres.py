"""The PostgreSQL backend of the store: one database shared by several service instances.

psycopg 3 with a connection pool (psycopg_pool): every connection is checked when it is taken
from the pool, without a round trip (a socket the server closed is readable), so the pool
drops the connections of a PostgreSQL server that restarted and opens new ones; while the
server cannot be reached every operation raises :class:`~api.core.store.base.StoreUnavailable`
(the service answers 503) after at most ``timeout_s`` (0.5 s once the server was found
unreachable), and the store recovers by itself when the server is back.

The semantics are those of :class:`~api.core.store.base.Store` (the same test suite runs on
both backends):

- revisions come from the sequence ``revisions``: unique, never reused, increasing in the
  order writes start;
- a conditional write (``expected_version``, ``precondition``), :meth:`PostgresStore.update`
  and a delete take a transaction-level advisory lock on each ``(kind, id)`` they touch (in
  sorted order, so two writers never deadlock), then read, check and write in the same
  transaction: of two racing conditional writes, from any instance, exactly one wins, even when
  the document does not exist yet (``If-None-Match: *``);
- an unconditional put is one ``INSERT ... ON CONFLICT DO UPDATE`` statement (atomic alone);
- a write is acknowledged only after its ``COMMIT`` returned, with PostgreSQL's default
  ``synchronous_commit = on``: an acknowledged write survives the crash of the service or of the
  database server;
- :meth:`PostgresStore.list` reads the page and the total in one ``REPEATABLE READ``
  snapshot.

The schema is migrated at opening (:mod:`api.core.store.migrations`).
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable, Iterable
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from .base import (
    Document,
    Store,
    StoreError,
    StoreUnavailable,
    check_conditions,
    check_page,
)
from .migrations import migrate_postgres

__all__ = ["PostgresStore", "is_postgres_url", "redact_url"]

_COLUMNS = "version, revision, body, summary, created_at, updated_at, body_bytes"

_UPSERT = (
    "INSERT INTO documents (kind, id, version, revision, body, summary, created_at, updated_at,"
    " body_bytes) VALUES (%s, %s, 1, nextval('revisions'), %s, %s, %s, %s, %s)"
    " ON CONFLICT (kind, id) DO UPDATE SET version = documents.version + 1,"
    " revision = EXCLUDED.revision, body = EXCLUDED.body, summary = EXCLUDED.summary,"
    " updated_at = EXCLUDED.updated_at, body_bytes = EXCLUDED.body_bytes"
    " RETURNING version, revision, created_at"
)

#: Wait for a pooled connection while the server is known to be unreachable [s].
_DOWN_TIMEOUT_S = 0.5

_KEYS = "(kind, id) IN (SELECT k, i FROM unnest(%s::text[], %s::text[]) AS t(k, i))"


def is_postgres_url(location: object) -> bool:
    """Whether ``location`` is a ``postgresql://`` (or ``postgres://``) URL."""
    return isinstance(location, str) and location.lower().startswith(
        ("postgresql://", "postgres://")
    )


def redact_url(url: str) -> str:
    """The URL with its password replaced by ``***`` (for messages and logs)."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    host = parts.hostname or ""
    if ":" in host:
        host = f"[{host}]"
    netloc = f"{parts.username or ''}:***@{host}"
    if parts.port is not None:
        netloc += f":{parts.port}"
    return urlunsplit((parts.scheme, netloc, parts.path, parts.query, parts.fragment))


class PostgresStore(Store):
    """PostgreSQL repository of JSON documents (:class:`api.core.store.Store`).

    Parameters
    ----------
    url : str
        ``postgresql://USER[:PASSWORD]@HOST:PORT/DB`` (libpq's URL form; query parameters such
        as ``?sslmode=require`` are passed to libpq).
    timeout_s : float
        Longest wait for a pooled connection before :class:`StoreUnavailable` [s]; once the
        server was found unreachable, at most 0.5 s until a connection succeeds again.
    connect_timeout_s : float
        Longest wait for one new connection to the server [s].
    pool_min, pool_max : int
        Connections kept open, and the most opened at once, by this store [connections].

    Raises
    ------
    StoreError
        The server refuses the connection at opening (wrong user, password or database) or
        the schema cannot be migrated.
    StoreUnavailable
        The server cannot be reached at opening.
    """

    backend = "postgresql"

    def __init__(
        self,
        url: str,
        *,
        timeout_s: float = 5.0,
        connect_timeout_s: float = 5.0,
        pool_min: int = 2,
        pool_max: int = 10,
    ):
        import psycopg
        from psycopg_pool import ConnectionPool

        self._psycopg = psycopg
        self.url = url
        self.location = redact_url(url)
        self.timeout_s = float(timeout_s)
        kwargs = {"autocommit": True, "connect_timeout": max(1, round(connect_timeout_s))}
        try:
            with psycopg.connect(url, **kwargs) as conn:
                self.schema_version = migrate_postgres(conn, self.location)
        except psycopg.OperationalError as exc:
            msg = f"cannot connect to PostgreSQL at {self.location}: {_first_line(exc)}"
            if _refused_by_server(exc):
                raise StoreError(msg) from exc
            raise StoreUnavailable(msg) from exc
        except psycopg.Error as exc:  # a malformed URL, a failed migration
            raise StoreError(f"cannot open {self.location}: {_first_line(exc)}") from exc
        self.pool = ConnectionPool(
            url,
            min_size=pool_min,
            max_size=pool_max,
            kwargs=kwargs,
            timeout=self.timeout_s,
            open=False,
            name="evplan-store",
        )
        self._down = False
        self.pool.open(wait=False)

    # -- connections -----------------------------------------------------------------------
    @contextlib.contextmanager
    def _conn(self):
        from psycopg_pool import PoolTimeout

        pg = self._psycopg
        # While the server is known to be down, wait only briefly for a connection: the
        # clients get their 503 at once instead of after the whole timeout.
        timeout = min(self.timeout_s, _DOWN_TIMEOUT_S) if self._down else self.timeout_s
        try:
            conn = self._checked_out(timeout)
            self._down = False
            try:
                yield conn
            finally:
                self.pool.putconn(conn)
        except PoolTimeout as exc:
            self._down = True
            raise StoreUnavailable(
                f"PostgreSQL at {self.location} is unavailable: no connection within {timeout:g} s"
            ) from exc
        except (pg.OperationalError, pg.InterfaceError) as exc:
            self._down = True
            raise StoreUnavailable(
                f"PostgreSQL at {self.location} is unavailable: {_first_line(exc)}"
            ) from exc

    def _checked_out(self, timeout: float):
        """A pooled connection the server has not closed; those it closed (a restart, an
        administrator's termination) are discarded without waiting, and the pool replaces
        them."""
        for _ in range(self.pool.max_size):
            conn = self.pool.getconn(timeout=timeout)
            if not _server_closed(conn):
                return conn
            conn.close()
            self.pool.putconn(conn)  # a closed connection: the pool opens a new one
        return self.pool.getconn(timeout=timeout)

    def close(self) -> None:
        """Close the pool and every connection in it."""
        self.pool.close()

    @staticmethod
    def _lock(conn, keys: Iterable[tuple[str, str]]) -> None:
        """Advisory locks on these ``(kind, id)`` until the transaction ends (sorted)."""
        for kind, doc_id in sorted(set(keys)):
            conn.execute(
                "SELECT pg_advisory_xact_lock(hashtextextended(%s, 0))", (f"{kind}\x1f{doc_id}",)
            )

    def _write(self, keys: Iterable[tuple[str, str]], fn: Callable[[Any], Any]) -> Any:
        with self._conn() as conn, conn.transaction():
            self._lock(conn, keys)
            return fn(conn)

    @staticmethod
    def _current(conn, kind: str, doc_id: str) -> int:
        row = conn.execute(
            "SELECT version FROM documents WHERE kind = %s AND id = %s", (kind, doc_id)
        ).fetchone()
        return 0 if row is None else int(row[0])

    @staticmethod
    def _upsert(conn, kind, doc_id, body, summary) -> Document:
        now = time.time()
        size = len(body.encode("utf-8", "surrogatepass"))
        summary = dict(summary or {})
        version, rev, created = conn.execute(
            _UPSERT, (kind, doc_id, body, json.dumps(summary), now, now, size)
        ).fetchone()
        return Document(kind, doc_id, version, rev, body, summary, created, now, size)

    @staticmethod
    def _get_conn(conn, kind, doc_id) -> Document | None:
        row = conn.execute(
            f"SELECT {_COLUMNS} FROM documents WHERE kind = %s AND id = %s", (kind, doc_id)
        ).fetchone()
        if row is None:
            return None
        return Document(kind, doc_id, *row[:3], json.loads(row[3]), *row[4:])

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
        if expected_version is None and precondition is None:
            with self._conn() as conn:
                return self._upsert(conn, kind, doc_id, body, summary)

        def op(conn):
            current = self._current(conn, kind, doc_id)
            check_conditions(kind, doc_id, current, expected_version, precondition)
            return self._upsert(conn, kind, doc_id, body, summary)

        return self._write([(kind, doc_id)], op)

    def update(
        self,
        kind: str,
        doc_id: str,
        fn: Callable[[Document | None], tuple[str, dict | None]],
    ) -> Document:
        """Read-modify-write one document atomically (:meth:`Store.update`)."""

        def op(conn):
            body, summary = fn(self._get_conn(conn, kind, doc_id))
            return self._upsert(conn, kind, doc_id, body, summary)

        return self._write([(kind, doc_id)], op)

    def get(self, kind: str, doc_id: str) -> Document | None:
        """The stored document, or ``None``."""
        with self._conn() as conn:
            return self._get_conn(conn, kind, doc_id)

    def revision(self, kind: str, doc_id: str) -> int | None:
        """The document's store-wide revision without reading its body, or ``None``."""
        with self._conn() as conn:
            row = conn.execute(
                "SELECT revision FROM documents WHERE kind = %s AND id = %s", (kind, doc_id)
            ).fetchone()
        return None if row is None else row[0]

    def revisions(self, keys: list[tuple[str, str]]) -> dict[tuple[str, str], int]:
        """Revisions of several documents in one query (:meth:`Store.revisions`)."""
        if not keys:
            return {}
        kinds, ids = [k for k, _ in keys], [i for _, i in keys]
        with self._conn() as conn:
            rows = conn.execute(
                f"SELECT kind, id, revision FROM documents WHERE {_KEYS}", (kinds, ids)
            ).fetchall()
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
            if expected_version is not None or precondition is not None:
                current = self._current(conn, kind, doc_id)
                check_conditions(kind, doc_id, current, expected_version, precondition)
            first = self._delete_keys(conn, [(kind, doc_id)])
            n = first + self._delete_keys(conn, list(cascade))
            if n:
                conn.execute("SELECT nextval('revisions')")
            return first > 0

        return self._write([(kind, doc_id), *cascade], op)

    @staticmethod
    def _delete_keys(conn, keys: list[tuple[str, str]]) -> int:
        if not keys:
            return 0
        kinds, ids = [k for k, _ in keys], [i for _, i in keys]
        return conn.execute(f"DELETE FROM documents WHERE {_KEYS}", (kinds, ids)).rowcount

    def delete_many(self, keys: list[tuple[str, str]]) -> int:
        """Delete several documents in one transaction; the number that existed."""

        def op(conn):
            n = self._delete_keys(conn, list(keys))
            if n:
                conn.execute("SELECT nextval('revisions')")
            return n

        return self._write(keys, op)

    def list(
        self, kind: str, *, limit: int = 50, offset: int = 0, bodies: bool = False
    ) -> tuple[list[Document], int]:
        """One page of a collection, ordered by id, and its total (:meth:`Store.list`)."""
        check_page(limit, offset)
        body = "body" if bodies else "''"
        with self._conn() as conn, conn.transaction():
            conn.execute("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
            total = conn.execute(
                "SELECT COUNT(*) FROM documents WHERE kind = %s", (kind,)
            ).fetchone()[0]
            rows = conn.execute(
                f"SELECT id, version, revision, {body}, summary, created_at, updated_at,"
                ' body_bytes FROM documents WHERE kind = %s ORDER BY id COLLATE "C"'
                " LIMIT %s OFFSET %s",
                (kind, limit, offset),
            ).fetchall()
        items = [Document(kind, *r[:4], json.loads(r[4]), *r[5:]) for r in rows]
        return items, int(total)


def _server_closed(conn) -> bool:
    """Whether the server closed (or is closing) an idle connection, without a round trip:
    an idle connection has nothing to read, so a readable socket means the server sent its
    termination message or closed it."""
    import select

    if conn.closed or conn.broken:
        return True
    readable, _, _ = select.select([conn.fileno()], [], [], 0)
    return bool(readable)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _refused_by_server(exc: BaseException) -> bool:
    """Whether a connection failure is the server's answer (authentication, unknown
    database or role) rather than the server being unreachable."""
    text = str(exc).lower()
    return any(
        word in text
        for word in ("authentication", "password", "does not exist", "no pg_hba.conf", "role")
    )
