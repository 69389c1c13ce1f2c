"""One router for every collection of stored documents: PUT, GET, DELETE by id and a paged list.

``document_router(NETWORKS, ...)`` serves ``/v1/networks``, ``document_router(VEHICLES, ...)``
``/v1/vehicles``: the same code, status codes, conditional requests and errors.

- ``PUT /v1/{collection}/{id}``: validate and store (201 created, 200 replaced), ``ETag`` of
  the new version; ``If-Match: "<version>"`` replaces only that version, ``If-None-Match: *``
  creates only (412 otherwise; the check and the write are one transaction);
- ``GET /v1/{collection}/{id}``: the document with its version (also as ``ETag``); 304 when
  ``If-None-Match`` matches;
- ``DELETE /v1/{collection}/{id}``: delete it with its dependents (a network's observations)
  in one transaction; with ``If-Match`` only that version (412 otherwise, also when absent);
- ``GET /v1/{collection}?limit=&offset=``: one page ordered by id.

A write needs the API key when one is configured.
"""

# No ``from __future__ import annotations``: FastAPI reads the body model of the factory's
# endpoints from their annotations, which name the kind's model at run time.

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel

from ..core.conditions import (
    ETAG_HEADER,
    IF_MATCH_DOC,
    IF_NONE_MATCH_GET_DOC,
    IF_NONE_MATCH_PUT_DOC,
    etag,
)
from ..core.errors import error_responses
from ..deps import RepositoryDep, WriteAccess, doc_id_path
from ..schemas.requests import json_body
from ..schemas.responses import Deleted
from ..services.documents import DocumentKind, Documents

__all__ = ["ETAGS_PATTERN", "document_router"]

_TAG = r'(W/)?"[\x21\x23-\x7e\x80-\xff]*"'
#: What ``If-Match`` and ``If-None-Match`` accept (RFC 9110 section 13.1): ``*``, or a
#: comma-separated list of entity tags ``"3"`` / ``W/"3"`` (documented in OpenAPI; the
#: header is parsed, and a malformed one is a 422 naming it, by
#: :func:`api.core.conditions.parse_etags`).
ETAGS_PATTERN = rf"^[ \t]*(\*|{_TAG}[ \t]*(,[ \t]*{_TAG}[ \t]*)*,?)[ \t]*$"
_ETAGS = {"pattern": ETAGS_PATTERN, "examples": ['"3"']}

_NOT_MODIFIED = {
    304: {"description": "Not modified: If-None-Match matched (no body)", "headers": ETAG_HEADER}
}


def document_router(
    kind: DocumentKind,
    *,
    put_model: type[BaseModel],
    document_model: type[BaseModel],
    page_model: type[BaseModel],
    summaries: dict[str, str] | None = None,
) -> APIRouter:
    """The router of one collection of stored documents (module docstring).

    Parameters
    ----------
    kind : DocumentKind
        The collection (:data:`api.services.documents.NETWORKS`, ``VEHICLES``).
    put_model, document_model, page_model : type
        Response models of PUT, GET and the list.
    summaries : dict, optional
        OpenAPI summaries by operation (``"put"``, ``"get"``, ``"delete"``, ``"list"``).

    Returns
    -------
    fastapi.APIRouter
        With prefix ``/v1/<collection>`` and tag ``<collection>``.
    """
    what = kind.kind
    summaries = {
        "put": f"Store a {what}",
        "get": f"Read a stored {what}",
        "delete": f"Delete a stored {what}",
        "list": f"List the stored {kind.collection}",
        **(summaries or {}),
    }
    dependents = "".join(f" and its {d}" for d in kind.dependents)
    descriptions = {
        "put": f"Validate and store a {what} (200 replaced, 201 created); the ETag header is "
        'its new version. `If-Match: "<version>"` replaces only that version and '
        "`If-None-Match: *` creates only (412 otherwise); the check and the write are one "
        "transaction.",
        "get": f"The stored {what} with its version (also as the ETag header); 304 when "
        "If-None-Match matches.",
        "delete": f"Delete a {what}{dependents} (one transaction). With "
        '`If-Match: "<version>"` only that version is deleted (412 otherwise, also when it '
        "is absent); `If-Match: *` needs it to exist.",
        "list": f"One page of the stored {kind.collection}, ordered by id"
        + ("." if kind.list_bodies else ", without their bodies."),
    }
    router = APIRouter(prefix=f"/v1/{kind.collection}", tags=[kind.collection])
    id_path = "/{" + kind.id_name + "}"
    body_model = kind.model

    def documents(repository) -> Documents:
        return Documents(repository, kind)

    @router.put(
        id_path,
        response_model=put_model,
        responses={
            200: {"headers": ETAG_HEADER},
            201: {"model": put_model, "description": "Created", "headers": ETAG_HEADER},
            **error_responses(401, 404, 412, 413, 415, 422, 503),
        },
        dependencies=[WriteAccess],
        summary=summaries["put"],
        description=descriptions["put"],
        name=f"put_{what}",
        openapi_extra=json_body(body_model),
    )
    async def put_document(
        request: Request,
        repository: RepositoryDep,
        doc_id: str = doc_id_path(kind.id_name),
        if_match: str | None = Header(None, description=IF_MATCH_DOC, json_schema_extra=_ETAGS),
        if_none_match: str | None = Header(
            None, description=IF_NONE_MATCH_PUT_DOC, json_schema_extra=_ETAGS
        ),
    ):
        raw = await request.body()

        def work():  # parsed once, validated and stored in the worker pool
            body = body_model.model_validate_json(raw)
            service = documents(repository)
            doc = service.put(doc_id, body, if_match, if_none_match)
            return doc, service.fields(doc, body=kind.put_returns_body, created=doc.version == 1)

        doc, fields = await request.app.state.work.run(work)
        return JSONResponse(
            fields,
            status_code=201 if doc.version == 1 else 200,
            headers={"ETag": etag(doc.version)},
        )

    @router.get(
        id_path,
        response_model=document_model,
        responses={
            200: {"headers": ETAG_HEADER},
            **_NOT_MODIFIED,
            **error_responses(404, 413, 422),
        },
        summary=summaries["get"],
        description=descriptions["get"],
        name=f"get_{what}",
    )
    def get_document(
        repository: RepositoryDep,
        doc_id: str = doc_id_path(kind.id_name),
        if_none_match: str | None = Header(
            None, description=IF_NONE_MATCH_GET_DOC, json_schema_extra=_ETAGS
        ),
    ):
        service = documents(repository)
        doc, unchanged = service.get(doc_id, if_none_match)
        headers = {"ETag": etag(doc.version)}
        if unchanged:
            return Response(status_code=304, headers=headers)
        return Response(service.document_json(doc), media_type="application/json", headers=headers)

    @router.delete(
        id_path,
        response_model=Deleted,
        responses=error_responses(401, 404, 412, 413, 422),
        dependencies=[WriteAccess],
        summary=summaries["delete"],
        description=descriptions["delete"],
        name=f"delete_{what}",
    )
    def delete_document(
        repository: RepositoryDep,
        doc_id: str = doc_id_path(kind.id_name),
        if_match: str | None = Header(None, description=IF_MATCH_DOC, json_schema_extra=_ETAGS),
    ):
        documents(repository).delete(doc_id, if_match)
        return {"id": doc_id, "deleted": True}

    @router.get(
        "",
        response_model=page_model,
        responses=error_responses(404, 413, 422),
        summary=summaries["list"],
        description=descriptions["list"],
        name=f"list_{kind.collection}",
    )
    def list_documents(
        repository: RepositoryDep,
        limit: int = Query(50, ge=1, le=1000, description="Page size"),
        offset: int = Query(0, ge=0, le=2**62, description="Items to skip"),
    ):
        return documents(repository).list(limit, offset)

    return router
