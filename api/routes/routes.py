"""``POST /v1/routes``: plan a battery-feasible route."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Request
from fastapi.responses import Response

from ..core.errors import error_responses
from ..deps import RepositoryDep
from ..schemas.requests import RouteRequest, json_body
from ..schemas.responses import RouteAnswer
from ..services import geojson as geo
from ..services.planning import plan_route

__all__ = ["router", "REQUEST_MODELS"]

router = APIRouter(prefix="/v1/routes", tags=["routes"])

#: Models the OpenAPI document needs beside those of the routes' signatures.
REQUEST_MODELS = (RouteRequest,)


@router.post(
    "",
    response_model=RouteAnswer,
    responses={**error_responses(404, 413, 415, 422, 503), **geo.GEOJSON_RESPONSES},
    summary="Plan a battery-feasible route",
    openapi_extra=json_body(RouteRequest),
)
async def post_route(
    request: Request, repository: RepositoryDep, format: Literal["json", "geojson"] | None = None
) -> Response:
    """The planner's query and answer; network and vehicle inline or by stored id.

    The battery is the query's, else the vehicle's own. Observations recorded on a stored
    network (``POST /v1/networks/{id}/observations``) are used for its edges. An infeasible
    query is answered with ``feasible: false`` and the reason. The body is parsed once and
    the search runs in the worker pool (a budget per request, 503 past it): a long query
    does not hold up other requests.
    """
    raw = await request.body()
    geojson = geo.wants_geojson(request.headers.get("accept"), format)

    def work():
        req = RouteRequest.model_validate_json(raw)
        answer = plan_route(repository, req)
        if geojson:  # a FeatureCollection (api.services.geojson)
            return geo.route_geojson_text(repository, req, answer)
        return answer.model_dump_json()

    media = geo.GEOJSON_MEDIA_TYPE if geojson else "application/json"
    return Response(await request.app.state.work.run(work), media_type=media)
