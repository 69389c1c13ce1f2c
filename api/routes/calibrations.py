"""``POST /v1/calibrations``: vehicle parameters from trials or recorded drives."""

from __future__ import annotations

from fastapi import APIRouter, Request

from ..core.errors import error_responses
from ..deps import RepositoryDep, SettingsDep, check_api_key
from ..schemas.requests import CalibrationRequest, json_body
from ..schemas.responses import CalibrationResponse
from ..services.calibrations import calibrate_request

__all__ = ["router", "REQUEST_MODELS"]

#: Models the OpenAPI document needs beside those of the routes' signatures.
REQUEST_MODELS = (CalibrationRequest,)

router = APIRouter(prefix="/v1/calibrations", tags=["calibrations"])


@router.post(
    "",
    response_model=CalibrationResponse,
    responses=error_responses(401, 404, 413, 415, 422, 503),
    summary="Identify Km, Kv and Kt per terrain from trials",
    openapi_extra=json_body(CalibrationRequest),
)
async def post_calibration(request: Request, repository: RepositoryDep, settings: SettingsDep):
    """Trials with electrical monitoring (per-trial mean speed and power, by terrain), or
    recorded drives (``series``) with measured power and speed from the positions
    (``speed_source: "gnss"``) or from each drive's ``speed_mps`` channel (``"speed"``) ->
    vehicle parameters with 95 % confidence intervals, optionally stored as a vehicle
    (``store_as``; a write, so it needs the API key when one is configured). The result has
    the shape of ``evplan calibrate --json`` (see :mod:`api.services.calibrations`). The
    body is parsed and the fit computed in the worker pool (503 past its budget)."""
    raw = await request.body()

    def work():
        req = CalibrationRequest.model_validate_json(raw)
        if req.store_as is not None:
            check_api_key(request, settings)
        return calibrate_request(repository, req, settings.max_trace_points)

    return await request.app.state.work.run(work)
