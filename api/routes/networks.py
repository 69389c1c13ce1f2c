"""``/v1/networks``: stored networks (the document router) and their observations."""

from __future__ import annotations

from ..core.errors import error_responses
from ..deps import RepositoryDep, SettingsDep, WriteAccess, doc_id_path
from ..schemas.requests import ObservationRequest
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

__all__ = ["router"]

router = document_router(
    NETWORKS, put_model=NetworkPut, document_model=NetworkDocument, page_model=NetworkPage
)


@router.post(
    "/{network_id}/observations",
    response_model=ObservationResponse,
    responses=error_responses(401, 404, 413, 422),
    dependencies=[WriteAccess],
    summary="Record GNSS traversals of a stored network",
)
def post_observations(
    req: ObservationRequest,
    repository: RepositoryDep,
    settings: SettingsDep,
    network_id: str = doc_id_path("network_id"),
):
    """Traces of traversals -> per-edge consumption updates (the planner's observation
    rule); later route queries on this network use them. All traces or none are recorded."""
    return record_observations(repository, network_id, req, settings.max_trace_points)


@router.get(
    "/{network_id}/observations",
    response_model=ObservationsDocument,
    responses=error_responses(404, 413, 422),
    summary="Observations recorded on a stored network",
)
def get_observations(repository: RepositoryDep, network_id: str = doc_id_path("network_id")):
    """Per-edge running means with counts (version 0 and no records before any)."""
    return observations_document(repository, network_id)
