"""``POST /v1/estimates``: power and trip energy of a GNSS trace, sent as JSON or uploaded."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, Request
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException

from ..core.errors import InvalidInput, UnsupportedMediaType, error_responses
from ..deps import RepositoryDep, SettingsDep
from ..schemas.requests import ID_PATTERN, EstimateRequest
from ..schemas.responses import EstimateResponse
from ..services.estimates import estimate, parse_estimate_fields, parse_estimate_json
from ..services.traces import (
    TRACE_FORMATS,
    check_points,
    format_from_name,
    read_upload_bytes,
    read_uploaded_trace,
)

__all__ = ["router", "MULTIPART_SCHEMA", "REQUEST_MODELS", "estimate_json"]

router = APIRouter(prefix="/v1/estimates", tags=["estimates"])

#: Models the OpenAPI document needs beside those of the routes' signatures.
REQUEST_MODELS = (EstimateRequest,)

#: The upload form of an estimate (OpenAPI).
MULTIPART_SCHEMA = {
    "type": "object",
    "required": ["file"],
    "properties": {
        "file": {
            "type": "string",
            "format": "binary",
            "description": "CSV, GPX or NMEA trace, gzip-compressed too (told by the "
            "file's content, not by a Content-Encoding header)",
        },
        "format": {
            "type": "string",
            "enum": list(TRACE_FORMATS),
            "description": "File format; from the file name's extension if absent",
        },
        "vehicle": {"type": "string", "description": "Vehicle as JSON text (or give vehicle_id)"},
        "vehicle_id": {"type": "string", "pattern": ID_PATTERN},
        "terrain": {"type": "string", "minLength": 1},
        "method": {"type": "string", "enum": ["proposed", "two_point", "unbiased"]},
        "Q": {"type": "integer", "minimum": 1, "maximum": 200},
        "auto_q": {
            "type": "string",
            "enum": ["noise", "speed"],
            "description": 'How Q is chosen when absent: "noise" (default) or "speed" (against '
            "the file's speed channel: NMEA RMC speed over ground, a CSV speed_mps column)",
        },
        "speed_scale": {
            "type": "number",
            "exclusiveMinimum": 0.5,
            "exclusiveMaximum": 2.0,
            "description": "Factor mapping GNSS speeds onto the vehicle calibration's speed scale",
        },
        "include_series": {"type": "boolean"},
    },
}

_FORM_FIELDS = ("vehicle_id", "terrain", "method", "Q", "auto_q", "speed_scale", "include_series")

#: Every field an upload form may have (:data:`MULTIPART_SCHEMA`); any other is refused.
_KNOWN_FIELDS = frozenset(MULTIPART_SCHEMA["properties"])


async def _from_form(request: Request, settings):
    """The request and the uploaded file of a multipart upload (the file is read, with the
    limits of :func:`api.services.traces.read_upload_bytes`, in the worker pool)."""
    try:
        form = await request.form(max_files=1, max_fields=20)
    except HTTPException:  # 413 of the body limit, the form parser's own 400
        raise
    except Exception as exc:  # malformed multipart framing
        raise InvalidInput(f"malformed multipart body: {exc}", ("body",)) from exc
    unknown = sorted({key for key, _ in form.multi_items()} - _KNOWN_FIELDS)
    upload = form.get("file")
    if not isinstance(upload, UploadFile):
        also = f" (unknown form fields: {', '.join(repr(k) for k in unknown)})" if unknown else ""
        raise InvalidInput(
            f"upload the trace as the file field{also}", ("body", "file"), type="missing"
        )
    if unknown:  # a misspelt or unsupported field is not silently ignored
        raise InvalidInput(
            f"unknown form field{'s' if len(unknown) > 1 else ''} "
            f"{', '.join(repr(k) for k in unknown)}: an upload takes "
            f"{', '.join(sorted(_KNOWN_FIELDS))}",
            ("body", unknown[0]),
            type="extra_forbidden",
        )
    fields: dict[str, Any] = {}
    for key in _FORM_FIELDS:
        value = form.get(key)
        if isinstance(value, str) and value != "":
            fields[key] = value
    vehicle_txt = form.get("vehicle")
    if isinstance(vehicle_txt, str) and vehicle_txt != "":
        try:
            fields["vehicle"] = json.loads(vehicle_txt)
        except json.JSONDecodeError as exc:
            raise InvalidInput(
                f"vehicle is not JSON: {exc}", ("body", "vehicle"), type="json_invalid"
            ) from exc
    fmt = form.get("format")
    if not isinstance(fmt, str) or fmt == "":
        fmt = format_from_name(upload.filename)  # None: read_trace tells it from the content
    elif fmt not in TRACE_FORMATS:
        raise InvalidInput(
            f"format must be one of {', '.join(TRACE_FORMATS)}", ("body", "format"), type="enum"
        )
    req = parse_estimate_fields(fields)  # pydantic errors: 422 at the form's fields
    return req, upload, fmt


def estimate_json(repository, raw: bytes, max_points: int) -> dict:
    """The estimate of a JSON request body (parsed, validated and computed; in a worker
    process of the pool, :meth:`api.core.work.WorkPool.run_isolated`)."""
    req, trace = parse_estimate_json(raw, max_points)
    return estimate(repository, req, trace, "json")


@router.post(
    "",
    response_model=EstimateResponse,
    responses=error_responses(404, 413, 415, 422, 503),
    summary="Power and trip energy from a GNSS trace",
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/EstimateRequest"}},
                "multipart/form-data": {"schema": MULTIPART_SCHEMA},
            },
        }
    },
)
async def post_estimate(request: Request, repository: RepositoryDep, settings: SettingsDep):
    """A GNSS trace (JSON, or an uploaded CSV / GPX / NMEA file) and a vehicle -> average
    power, trip energy, the IPC series, the chosen queue size Q, how it was chosen
    (``q_rule``) and the noise estimate. ``auto_q: "speed"`` chooses Q against the trace's
    independent speed (``speed_mps``; for NMEA uploads the RMC speed over ground).

    The body is read here; parsing (an upload with its decompressed-size and row limits),
    validation and the estimate run in the worker pool (503 past its budget)."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    work = request.app.state.work
    if ctype == "multipart/form-data":
        req, upload, fmt = await _from_form(request, settings)

        def from_file():
            max_points = settings.max_trace_points
            data = read_upload_bytes(upload.file, settings.max_upload_bytes, max_points)
            trace = read_uploaded_trace(data, fmt)
            check_points(len(trace), max_points, ("body", "file"))
            return estimate(repository, req, trace, "file")

        return await work.run(from_file)
    if ctype in ("application/json", "") or ctype.endswith("+json"):
        raw = await request.body()
        return await work.run_isolated(estimate_json, raw, settings.max_trace_points)
    raise UnsupportedMediaType(
        f"unsupported content type {ctype!r}: send JSON or multipart/form-data",
        ("header", "content-type"),
    )
