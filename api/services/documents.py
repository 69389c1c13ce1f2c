"""Stored documents (networks, vehicles): one implementation of get, put, delete and list.

A :class:`DocumentKind` says what differs between the collections (the body's model, what is
listed beside it, what is loaded from it and what is deleted with it); :class:`Documents`
does the rest for any kind, with the conditions of :mod:`api.core.conditions` checked by the
store inside each write's transaction.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel

from energy_model.vehicle import Vehicle
from planner.models import NetworkSpec

from ..core.conditions import Conditions, not_modified, parse_etags
from ..core.errors import InvalidInput, NotFound
from ..core.store import Document, VersionConflict
from .repository import NETWORK, OBSERVATIONS, VEHICLE, Repository, stored_problem

__all__ = ["DocumentKind", "Documents", "NETWORKS", "VEHICLES", "page"]


@dataclass(frozen=True)
class DocumentKind:
    """What makes one collection of stored documents differ from another.

    Attributes
    ----------
    kind : str
        Store kind and the singular in messages (``"network"``).
    collection : str
        URL segment (``"networks"``).
    model : type
        Model of the body (PUT), stored as its JSON without nulls.
    summary : callable
        ``summary(body) -> dict`` of counts kept beside the body and listed with it.
    summary_fields : tuple of str
        The keys of ``summary``, shown in every response beside id and version.
    load : callable
        ``load(body) -> object`` the library's object of a body (cached per revision), or
        validation beyond the model's; its exceptions reject the write.
    list_bodies : bool
        Pages carry the bodies too (vehicles: small) or not (networks).
    put_returns_body : bool
        The PUT response carries the stored body.
    dependents : tuple of str
        Store kinds under the same id deleted with the document (a network's observations).
    """

    kind: str
    collection: str
    model: type[BaseModel]
    summary: Callable[[Any], dict] = field(default=lambda body: {})
    summary_fields: tuple[str, ...] = ()
    load: Callable[[Any], Any] = field(default=lambda body: body)
    list_bodies: bool = False
    put_returns_body: bool = False
    dependents: tuple[str, ...] = ()

    @property
    def id_name(self) -> str:
        """The path parameter of an id: ``"network_id"``."""
        return f"{self.kind}_id"


def _load_network(spec: NetworkSpec):
    from planner.network import load_network

    return load_network(spec)  # validates references, terrains, geometry


NETWORKS = DocumentKind(
    kind=NETWORK,
    collection="networks",
    model=NetworkSpec,
    summary=lambda spec: {
        "nodes": len(spec.nodes),
        "edges": len(spec.edges),
        "chargers": len(spec.chargers),
    },
    summary_fields=("nodes", "edges", "chargers"),
    load=_load_network,
    dependents=(OBSERVATIONS,),
)

VEHICLES = DocumentKind(
    kind=VEHICLE,
    collection="vehicles",
    model=Vehicle,
    list_bodies=True,
    put_returns_body=True,
)


def page(total: int, limit: int, offset: int, count: int) -> dict:
    """The paging fields of a list response."""
    nxt = offset + count
    return {
        "total": total,
        "limit": limit,
        "offset": offset,
        "next_offset": nxt if nxt < total and count > 0 else None,
    }


class Documents:
    """Get, put, delete and list the documents of one :class:`DocumentKind`.

    Parameters
    ----------
    repository : Repository
        The store and its caches.
    kind : DocumentKind
    """

    def __init__(self, repository: Repository, kind: DocumentKind):
        self.repository = repository
        self.kind = kind

    def _loc(self) -> tuple[str, str]:
        return ("path", self.kind.id_name)

    # -- reads -------------------------------------------------------------------------------
    def get(self, doc_id: str, if_none_match: str | None = None) -> tuple[Document, bool]:
        """The stored document and whether ``If-None-Match`` matches it (304).

        Raises
        ------
        NotFound
            No such id (a malformed ``If-None-Match`` is 422 in any case).
        InvalidInput
            The stored body is not valid any more (stored by an older version, e.g. with a
            NaN stored as null): 422 at the id, naming the stored field.
        """
        doc = self.repository.store.get(self.kind.kind, doc_id)
        if doc is None:
            parse_etags(if_none_match, "if-none-match")
            raise NotFound(self.kind.kind, doc_id, self._loc())
        problem = stored_problem(self.kind.model, doc)
        if problem is not None:
            raise InvalidInput(
                f"stored {self.kind.kind} {doc_id!r} (version {doc.version}) is not a valid "
                f"{self.kind.kind} any more: {problem}; store it again with PUT",
                self._loc(),
                type="stored_invalid",
            )
        return doc, not_modified(if_none_match, doc.version)

    def list(self, limit: int, offset: int) -> dict:
        """One page: ``{"items": [...], "total", "limit", "offset", "next_offset"}``, the items
        as :meth:`fields` (with the bodies when the kind lists them; a stored body that is
        not valid any more is listed as null with ``problem`` saying why)."""
        items, total = self.repository.store.list(
            self.kind.kind, limit=limit, offset=offset, bodies=self.kind.list_bodies
        )
        rows = []
        for d in items:
            problem = stored_problem(self.kind.model, d) if self.kind.list_bodies else None
            if problem is None:
                rows.append(self.fields(d, body=self.kind.list_bodies))
            else:  # stored by an older version: listed, with why it is not valid
                rows.append({**self.fields(d), self.kind.kind: None, "problem": problem})
        return {"items": rows, **page(total, limit, offset, len(items))}

    def fields(self, doc: Document, *, body: bool = False, created: bool | None = None) -> dict:
        """A document as the response's fields: id, version, times, the summary counts, the
        body under the kind's name (``body=True``) and ``created`` (on PUT)."""
        out: dict[str, Any] = {
            "id": doc.id,
            "version": doc.version,
            "created_at": doc.created_at,
            "updated_at": doc.updated_at,
        }
        for key in self.kind.summary_fields:
            out[key] = int(doc.summary.get(key, 0))
        if body:
            out[self.kind.kind] = json.loads(doc.body)
        if created is not None:
            out["created"] = created
        return out

    def document_json(self, doc: Document) -> str:
        """The full document as JSON text, the stored body embedded as it is (it is the
        validated model's JSON: no parsing on a read)."""
        head = json.dumps(self.fields(doc))[:-1]
        return f'{head}, "{self.kind.kind}": {doc.body}}}'

    # -- writes ------------------------------------------------------------------------------
    def put(
        self,
        doc_id: str,
        body: BaseModel,
        if_match: str | None = None,
        if_none_match: str | None = None,
    ) -> Document:
        """Validate (``kind.load``) and store ``body``; version 1 means it was created.

        Raises
        ------
        PreconditionFailed
            ``If-Match`` / ``If-None-Match`` does not hold (nothing written).
        """
        cond = Conditions(if_match, if_none_match)
        loaded = self.kind.load(body)
        try:
            doc = self.repository.store.put(
                self.kind.kind,
                doc_id,
                body.model_dump_json(exclude_none=True),
                summary=self.kind.summary(body),
                precondition=cond.precondition,
            )
        except VersionConflict as exc:
            raise cond.failure(self.kind.kind, doc_id, exc.current) from exc
        self.repository.caches[self.kind.kind].put(doc_id, doc.revision, loaded)
        return doc

    def delete(self, doc_id: str, if_match: str | None = None) -> None:
        """Delete a document and its dependents in one transaction.

        Raises
        ------
        PreconditionFailed
            ``If-Match`` does not hold (also for an absent document).
        NotFound
            No such id (without ``If-Match``).
        """
        cond = Conditions(if_match)
        cascade = [(k, doc_id) for k in self.kind.dependents]
        try:
            existed = self.repository.store.delete(
                self.kind.kind, doc_id, precondition=cond.precondition, cascade=cascade
            )
        except VersionConflict as exc:
            raise cond.failure(self.kind.kind, doc_id, exc.current) from exc
        for kind in (self.kind.kind, *self.kind.dependents):
            self.repository.caches[kind].drop(doc_id)
        if not existed:
            raise NotFound(self.kind.kind, doc_id, self._loc())
