"""Persistence of networks, vehicles and observations: one store interface, two backends.

- :class:`~api.core.store.sqlite.SQLiteStore`: one SQLite file (WAL, every write one
  transaction), the embedded default, or an in-memory database;
- :class:`~api.core.store.postgres.PostgresStore`: a PostgreSQL server through psycopg 3 and a
  connection pool, for several service instances sharing one database.

:func:`open_store` chooses by the location (``--db`` / ``EVPLAN_DB``): a
``postgresql://USER@HOST:PORT/DB`` URL opens PostgreSQL, anything else is a SQLite file
(``None`` or ``":memory:"``: in memory). Both have the semantics of :class:`Store`
(:mod:`~api.core.store.base`) and a versioned schema migrated at opening
(:mod:`~api.core.store.migrations`). The store knows nothing of HTTP; :mod:`api.services` are
its users in the service, :mod:`api.core.errors` maps :class:`StoreUnavailable` to 503 and
:class:`VersionConflict` is turned into 412 by the document service.
"""

from __future__ import annotations

import os

from .base import Document, Store, StoreError, StoreUnavailable, VersionConflict, set_opener
from .postgres import is_postgres_url, redact_url

__all__ = [
    "Document",
    "Store",
    "StoreError",
    "StoreUnavailable",
    "VersionConflict",
    "is_postgres_url",
    "open_store",
    "redact_url",
]


def open_store(location: str | os.PathLike | None = None, **options) -> Store:
    """Open the store at ``location``, creating or migrating its schema.

    Parameters
    ----------
    location : str, path-like or None
        ``postgresql://USER[:PASSWORD]@HOST:PORT/DB`` for PostgreSQL; a SQLite file path
        (created with its tables if absent); ``None`` or ``":memory:"`` for a private
        in-memory SQLite database.
    **options
        Backend options: ``timeout_s`` for both; ``connect_timeout_s``, ``pool_min``,
        ``pool_max`` for PostgreSQL.

    Returns
    -------
    Store

    Raises
    ------
    StoreError
        The database cannot be opened or migrated (:class:`StoreUnavailable` when a server
        cannot be reached).
    """
    if is_postgres_url(location):
        from .postgres import PostgresStore

        return PostgresStore(str(location), **options)
    from .sqlite import SQLiteStore

    return SQLiteStore(location, **options)


set_opener(open_store)
