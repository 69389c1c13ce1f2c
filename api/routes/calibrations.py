"""``POST /v1/calibrations``: vehicle parameters from trials or recorded drives."""

from __future__ import annotations

from fastapi import APIRouter, Request

from ..core.errors import error_responses
from ..deps import RepositoryDep, SettingsDep, check_api_key
from ..schemas.requests import CalibrationRequest
from ..schemas.responses import CalibrationResponse
from ..services.calibrations import calibrate_request

__all__ = ["router"]

router = APIRouter(prefix="/v1/calibrations", tags=["calibrations"])


@router.post(
    "",
    response_model=CalibrationResponse,
    responses=error_responses(401, 404, 413, 422),
    summary="Identify Km, Kv and Kt per terrain from trials",
)
def post_calibration(
    req: CalibrationRequest, request: Request, repository: RepositoryDep, settings: SettingsDep
):
    """Trials with electrical monitoring (per-trial mean speed and power, by terrain), or
    recorded drives (``series``) with measured power and speed from the positions
    (``speed_source: "gnss"``) or from each drive's ``speed_mps`` channel (``"speed"``) ->
    vehicle parameters with 95 % confidence intervals, optionally stored as a vehicle
    (``store_as``; a write, so it needs the API key when one is configured). The result has
    the shape of ``evplan calibrate --json`` (see :mod:`api.services.calibrations`)."""
    if req.store_as is not None:
        check_api_key(request, settings)
    return calibrate_request(repository, req, settings.max_trace_points)
