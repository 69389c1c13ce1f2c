"""Versioned database schema of the store, migrated forward when a store opens.

Each backend has the same numbered list of migrations; :data:`LATEST` is the version this
code writes. The version applied is recorded in the table ``schema_version`` (one row per
migration, with its Unix time [s]); a database without that table but with ``documents`` was
written by schema 1 (the releases before versioning), one with neither is empty.

Migrations run at opening inside one transaction that holds the database's write lock
(SQLite ``BEGIN IMMEDIATE``; PostgreSQL a transaction-level advisory lock), so several service
instances starting together migrate once, and a failed migration leaves the database as it
was. A database whose version is newer than :data:`LATEST` (written by a later release) is
refused rather than written with the old schema.

Versions:

1. ``documents`` (``kind``, ``id``, ``version``, ``revision``, ``body``, ``summary``,
   ``created_at``, ``updated_at``) and the store-wide revision counter (SQLite: the
   ``counters`` row; PostgreSQL: the sequence ``revisions``). Ids are ordered by their bytes
   on both (SQLite's ``BINARY``, PostgreSQL's ``"C"`` collation).
2. ``documents.body_bytes``: the UTF-8 size of the body [bytes], backfilled for stored
   documents, so that sizes are listed without reading bodies.
"""

from __future__ import annotations

import time

from .base import StoreError

__all__ = ["LATEST", "POSTGRES", "SQLITE", "migrate_postgres", "migrate_sqlite"]

LATEST = 2
"""Schema version written by this code."""

SQLITE: dict[int, list[str]] = {
    1: [
        """CREATE TABLE IF NOT EXISTS documents (
            kind        TEXT    NOT NULL,
            id          TEXT    NOT NULL,
            version     INTEGER NOT NULL,
            revision    INTEGER NOT NULL,
            body        TEXT    NOT NULL,
            summary     TEXT    NOT NULL DEFAULT '{}',
            created_at  REAL    NOT NULL,
            updated_at  REAL    NOT NULL,
            PRIMARY KEY (kind, id)
        )""",
        """CREATE TABLE IF NOT EXISTS counters (
            name  TEXT PRIMARY KEY,
            value INTEGER NOT NULL
        )""",
        "INSERT OR IGNORE INTO counters (name, value) VALUES ('revision', 0)",
    ],
    2: [
        "ALTER TABLE documents ADD COLUMN body_bytes INTEGER NOT NULL DEFAULT 0",
        "UPDATE documents SET body_bytes = length(CAST(body AS BLOB))",
    ],
}
"""SQLite statements of each version."""

POSTGRES: dict[int, list[str]] = {
    1: [
        """CREATE TABLE IF NOT EXISTS documents (
            kind        TEXT COLLATE "C" NOT NULL,
            id          TEXT COLLATE "C" NOT NULL,
            version     BIGINT           NOT NULL,
            revision    BIGINT           NOT NULL,
            body        TEXT             NOT NULL,
            summary     TEXT             NOT NULL DEFAULT '{}',
            created_at  DOUBLE PRECISION NOT NULL,
            updated_at  DOUBLE PRECISION NOT NULL,
            PRIMARY KEY (kind, id)
        )""",
        "CREATE SEQUENCE IF NOT EXISTS revisions",
    ],
    2: [
        "ALTER TABLE documents ADD COLUMN body_bytes BIGINT NOT NULL DEFAULT 0",
        "UPDATE documents SET body_bytes = octet_length(body)",
    ],
}
"""PostgreSQL statements of each version."""

_VERSION_TABLE = {
    "sqlite": "CREATE TABLE IF NOT EXISTS schema_version "
    "(version INTEGER PRIMARY KEY, applied_at REAL NOT NULL)",
    "postgresql": "CREATE TABLE IF NOT EXISTS schema_version "
    "(version INTEGER PRIMARY KEY, applied_at DOUBLE PRECISION NOT NULL)",
}

#: Key of the PostgreSQL advisory lock held while migrating ("evplan" in ASCII).
MIGRATION_LOCK = 0x657670_6C616E


def _apply(execute, backend: str, steps: dict[int, list[str]], found, where: str) -> int:
    """Run the migrations after the version found (``(version, recorded)``: recorded in
    ``schema_version`` or inferred from the tables) through ``execute(sql, params)``; the new
    version."""
    current, recorded = found
    if current > LATEST:
        raise StoreError(
            f"{where}: database schema version {current} is newer than this evplan's "
            f"({LATEST}); upgrade evplan instead of opening it with an older release"
        )
    execute(_VERSION_TABLE[backend], ())
    if current and not recorded:  # a database of the releases before versioning: record what it has
        execute("INSERT INTO schema_version (version, applied_at) VALUES (1, 0)", ())
    for version in range(current + 1, LATEST + 1):
        for sql in steps[version]:
            execute(sql, ())
        execute(
            "INSERT INTO schema_version (version, applied_at) VALUES (%s, %s)".replace(
                "%s", "?" if backend == "sqlite" else "%s"
            ),
            (version, time.time()),
        )
    return max(current, LATEST)


def migrate_sqlite(conn, where: str) -> int:
    """Bring a SQLite database (connection in autocommit mode) to :data:`LATEST`.

    Parameters
    ----------
    conn : sqlite3.Connection
        With ``isolation_level=None``; the migrations run in one ``BEGIN IMMEDIATE``.
    where : str
        The database, for messages.

    Returns
    -------
    int
        The schema version after migrating.
    """
    conn.execute("BEGIN IMMEDIATE")
    try:
        found = _sqlite_version(conn)
        version = _apply(
            lambda sql, params: conn.execute(sql, params), "sqlite", SQLITE, found, where
        )
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    conn.execute("COMMIT")
    return version


def _sqlite_version(conn) -> tuple[int, bool]:
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if "schema_version" in tables:
        row = conn.execute("SELECT MAX(version) FROM schema_version").fetchone()
        return int(row[0] or 0), True
    return (1 if "documents" in tables else 0), False


def migrate_postgres(conn, where: str) -> int:
    """Bring a PostgreSQL database to :data:`LATEST` in one transaction.

    Parameters
    ----------
    conn : psycopg.Connection
        Not in a transaction; one is opened, holding the advisory lock
        :data:`MIGRATION_LOCK` so that instances starting together migrate once.
    where : str
        The database, for messages.

    Returns
    -------
    int
        The schema version after migrating.
    """
    with conn.transaction():
        conn.execute("SELECT pg_advisory_xact_lock(%s)", (MIGRATION_LOCK,))
        found = _postgres_version(conn)
        return _apply(
            lambda sql, params: conn.execute(sql, params), "postgresql", POSTGRES, found, where
        )


def _postgres_version(conn) -> tuple[int, bool]:
    row = conn.execute(
        "SELECT to_regclass('schema_version') IS NOT NULL, to_regclass('documents') IS NOT NULL"
    ).fetchone()
    if row[0]:
        got = conn.execute("SELECT MAX(version) FROM schema_version").fetchone()
        return int(got[0] or 0), True
    return (1 if row[1] else 0), False
