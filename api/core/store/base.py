"""The store interface shared by the backends: documents, errors and the abstract :class:`Store`.

Every backend (:mod:`~api.core.store.sqlite`, :mod:`~api.core.store.postgres`) has the same
semantics, checked by one test suite run against each:

- documents are JSON text keyed by ``(kind, id)`` with a per-document ``version`` (1 on
  creation, +1 on every replacement) and a store-wide ``revision`` that never repeats, so a
  cache keyed by ``(id, revision)`` can never serve a deleted-and-recreated document's old
  content;
- every write is one transaction; ``expected_version`` and ``precondition`` (the HTTP
  ``If-Match`` / ``If-None-Match``) are checked inside it, so of two racing conditional writes
  exactly one wins, across threads, processes and service instances;
- :meth:`Store.update` is an atomic read-modify-write (no lost updates);
- :meth:`Store.list` reads a page and the collection's total in one consistent snapshot.

A database that cannot be reached raises :class:`StoreUnavailable` (HTTP 503), a write whose
conditions fail :class:`VersionConflict` (HTTP 412).
"""

from __future__ import annotations

import abc
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["Document", "Store", "StoreError", "StoreUnavailable", "VersionConflict"]


class StoreError(RuntimeError):
    """The database could not be opened or written."""


class StoreUnavailable(StoreError):
    """The database server cannot be reached now (down, restarting, out of connections).

    The request may be retried later; the service answers 503 with ``Retry-After``.
    """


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
    body_bytes : int
        Size of the body as UTF-8 [bytes].
    """

    kind: str
    id: str
    version: int
    revision: int
    body: str
    summary: dict
    created_at: float
    updated_at: float
    body_bytes: int = 0

    def json(self) -> Any:
        """The body parsed from JSON."""
        return json.loads(self.body)


def check_conditions(
    kind: str,
    doc_id: str,
    current: int,
    expected_version: int | None,
    precondition: Callable[[int], bool] | None,
) -> None:
    """Raise :class:`VersionConflict` unless the stored version ``current`` (0: absent)
    satisfies ``expected_version`` and then ``precondition``."""
    if expected_version is not None and current != expected_version:
        raise VersionConflict(kind, doc_id, expected_version, current)
    if precondition is not None and not precondition(current):
        raise VersionConflict(kind, doc_id, None, current)


def check_page(limit: int, offset: int) -> None:
    """``ValueError`` for a negative page size or offset."""
    if limit < 0 or offset < 0:
        raise ValueError("limit and offset must be non-negative")


_OPENER: list[Callable[..., Store]] = []


def set_opener(opener: Callable[..., Store]) -> None:
    """Make ``Store(location)`` call ``opener(location)`` (:func:`api.core.store.open_store`,
    registered by the package)."""
    _OPENER[:] = [opener]


class _Dispatch(abc.ABCMeta):
    """``Store(location)`` opens the backend of ``location`` (:func:`api.core.store.open_store`)."""

    def __call__(cls, *args, **kwargs):
        if cls is Store:
            return _OPENER[0](*args, **kwargs)
        return super().__call__(*args, **kwargs)


class Store(metaclass=_Dispatch):
    """Repository of JSON documents: the interface of every backend.

    ``Store(location)`` is :func:`api.core.store.open_store`: a ``postgresql://`` URL opens
    :class:`~api.core.store.postgres.PostgresStore`, a file path (or ``None`` /
    ``":memory:"``) :class:`~api.core.store.sqlite.SQLiteStore`.

    Attributes
    ----------
    backend : str
        ``"memory"``, ``"sqlite"`` or ``"postgresql"``.
    location : str
        The file, ``":memory:"``, or the server URL without its password.
    schema_version : int
        Version of the database schema after the migrations run at opening.
    """

    backend: str
    location: str
    schema_version: int

    @abc.abstractmethod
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

    @abc.abstractmethod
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

    @abc.abstractmethod
    def get(self, kind: str, doc_id: str) -> Document | None:
        """The stored document, or ``None``."""

    @abc.abstractmethod
    def revision(self, kind: str, doc_id: str) -> int | None:
        """The document's store-wide revision without reading its body, or ``None``."""

    @abc.abstractmethod
    def revisions(self, keys: list[tuple[str, str]]) -> dict[tuple[str, str], int]:
        """Revisions of several documents in one query: ``{(kind, id): revision}`` of those
        that exist."""

    @abc.abstractmethod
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

    @abc.abstractmethod
    def delete_many(self, keys: list[tuple[str, str]]) -> int:
        """Delete several documents in one transaction; the number that existed."""

    @abc.abstractmethod
    def list(
        self, kind: str, *, limit: int = 50, offset: int = 0, bodies: bool = False
    ) -> tuple[list[Document], int]:
        """One page of a collection, ordered by id, and the collection's total.

        Parameters
        ----------
        kind : str
            Collection.
        limit, offset : int
            Page size and documents skipped (``ValueError`` if negative).
        bodies : bool
            Read the bodies too (otherwise ``body == ""``).

        Returns
        -------
        items : list of Document
        total : int
            Number of documents in the collection.
        """

    @abc.abstractmethod
    def close(self) -> None:
        """Close every connection this store opened."""

    def ping(self) -> None:
        """Check that the database answers (:class:`StoreUnavailable` if not)."""
        self.revision("network", "")
