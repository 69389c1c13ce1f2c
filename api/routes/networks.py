"""``/v1/networks``: stored networks (the document router) and their observations."""

from __future__ import annotations

from fastapi import Request

from ..core.errors import error_responses
from ..deps import RepositoryDep, SettingsDep, WriteAccess, doc_id_path
from ..schemas.requests import ObservationRequest, json_body
from ..schemas.responses import (
    NetworkDocument,
    NetworkPage,
    NetworkPut,
    ObservationResponse,
    ObservationsDocument,
)
from ..services.documents import NETWORKS
from ..services.observations import observations_document, record_observations
from .documents import document_router

__all__ = ["router", "REQUEST_MODELS"]

#: Models the OpenAPI document needs beside those of the routes' signatures.
REQUEST_MODELS = (ObservationRequest,)

router = document_router(
    NETWORKS, put_model=NetworkPut, document_model=NetworkDocument, page_model=NetworkPage
)


@router.post(
    "/{network_id}/observations",
    response_model=ObservationResponse,
    responses=error_responses(401, 404, 413, 415, 422, 503),
    dependencies=[WriteAccess],
    summary="Record GNSS traversals of a stored network",
    openapi_extra=json_body(ObservationRequest),
)
async def post_observations(
    request: Request,
    repository: RepositoryDep,
    settings: SettingsDep,
    network_id: str = doc_id_path("network_id"),
):
    """Traces of traversals -> per-edge consumption updates (the planner's observation
    rule); later route queries on this network use them. All traces or none are recorded.
    The body is parsed and the traces matched in the worker pool (503 past its budget)."""
    raw = await request.body()

    def work():
        req = ObservationRequest.model_validate_json(raw)
        return record_observations(repository, network_id, req, settings.max_trace_points)

    return await request.app.state.work.run(work)


@router.get(
    "/{network_id}/observations",
    response_model=ObservationsDocument,
    responses=error_responses(404, 413, 422),
    summary="Observations recorded on a stored network",
)
def get_observations(repository: RepositoryDep, network_id: str = doc_id_path("network_id")):
    """Per-edge running means with counts (version 0 and no records before any)."""
    return observations_document(repository, network_id)
