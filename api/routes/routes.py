"""``POST /v1/routes``: plan a battery-feasible route."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from ..core.errors import error_responses
from ..deps import RepositoryDep
from ..schemas.requests import RouteRequest
from ..schemas.responses import Answer
from ..services.planning import plan_route

__all__ = ["router"]

router = APIRouter(prefix="/v1/routes", tags=["routes"])


@router.post(
    "",
    response_model=Answer,
    responses=error_responses(404, 413, 422),
    summary="Plan a battery-feasible route",
)
def post_route(req: RouteRequest, repository: RepositoryDep) -> Response:
    """The planner's query and answer; network and vehicle inline or by stored id.

    The battery is the query's, else the vehicle's own. Observations recorded on a stored
    network (``POST /v1/networks/{id}/observations``) are used for its edges. An infeasible
    query is answered with ``feasible: false`` and the reason. The search runs in a worker
    thread: a long query does not hold up other requests.
    """
    answer = plan_route(repository, req)
    return Response(answer.model_dump_json(), media_type="application/json")
