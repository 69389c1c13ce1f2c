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
from ..services.planning import plan_route, searches_in_python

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
    the search runs in the worker pool (a budget per request, 503 past it), in a worker
    process where it would run in Python for long: a long query does not hold up other
    requests.
    """
    raw = await request.body()
    geojson = geo.wants_geojson(request.headers.get("accept"), format)
    media = geo.GEOJSON_MEDIA_TYPE if geojson else "application/json"
    work = request.app.state.work
    if len(raw) > LARGE_BODY:  # a large inline network: parsed once, in a worker process
        text = await work.run_isolated(route_text, raw, geojson)
    else:
        text = await work.run(_route_in_thread, work, repository, raw, geojson)
    return Response(text, media_type=media)


#: Bodies above this size [bytes] go to a worker process unparsed (their parse alone holds
#: the interpreter for a while).
LARGE_BODY = 1 << 20


def _route_in_thread(work, repository, raw: bytes, geojson: bool) -> str:
    """In a worker thread: a search that runs in compiled code (which releases the
    interpreter) is answered here; one that runs in Python for long stretches (curved
    chargers, multi-stop jobs: :func:`searches_in_python`) goes to a worker process."""
    req = RouteRequest.model_validate_json(raw)
    if searches_in_python(repository, req):
        return work.call_isolated(route_text, raw, geojson)
    return _answer_text(repository, req, geojson)


def route_text(repository, raw: bytes, geojson: bool) -> str:
    """The answer to a route request body, parsed, validated, planned and serialised (in a
    worker process of the pool, :meth:`api.core.work.WorkPool.run_isolated`)."""
    return _answer_text(repository, RouteRequest.model_validate_json(raw), geojson)


def _answer_text(repository, req: RouteRequest, geojson: bool) -> str:
    answer = plan_route(repository, req)
    if geojson:  # a FeatureCollection (api.services.geojson)
        return geo.route_geojson_text(repository, req, answer)
    return answer.model_dump_json()
