"""Trip energy and power of a GNSS trace (``POST /v1/estimates``), by
:func:`energy_model.trip_energy.estimate_trip_energy`."""

from __future__ import annotations

import json

from energy_model.trace import Trace

from ..core.errors import numeric_failures
from ..schemas.requests import EstimateRequest
from .repository import Repository
from .traces import check_points, check_speed_channel, trace_from_model

__all__ = [
    "Q_RULES",
    "estimate",
    "finite",
    "finite_series",
    "parse_estimate_fields",
    "parse_estimate_json",
]

#: ``TripEstimate.q_rule`` -> the response's ``q_rule`` (the API's reference is ``speed_mps``).
Q_RULES = {"given": "given", "noise": "noise", "reference": "speed", "none": "none"}


def finite(x) -> float | None:
    """``x`` as a float, or None when it is not a finite number (JSON has no NaN)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if v == v and abs(v) != float("inf") else None


def finite_series(values) -> list[float | None]:
    """An array as a list with None for every NaN or infinity."""
    import numpy as np

    arr = np.asarray(values, dtype=float)
    out = arr.tolist()
    bad = ~np.isfinite(arr)
    if bad.any():
        for i in np.flatnonzero(bad):
            out[i] = None
    return out


def parse_estimate_json(raw: bytes, max_points: int) -> tuple[EstimateRequest, Trace]:
    """A JSON estimate request and its trace.

    Raises
    ------
    pydantic.ValidationError
        Rendered as 422 at the body's fields.
    TooLarge
        The trace has more than ``max_points`` samples.
    """
    req = EstimateRequest.model_validate_json(raw)
    check_points(len(req.trace.time_s), max_points, ("body", "trace"))
    return req, trace_from_model(req.trace)


#: Upload form fields that hold numbers (form fields are text).
_NUMBER_FIELDS = ("Q", "speed_scale")


def _form_number(text):
    """A form field's text read as a JSON number, else the text itself (which the model then
    refuses as not a number: ``"true"`` is not 1)."""
    try:
        value = json.loads(text)
    except (TypeError, ValueError):
        return text
    return value if isinstance(value, int | float) and not isinstance(value, bool) else text


def parse_estimate_fields(fields: dict) -> EstimateRequest:
    """The non-file fields of an upload, validated by the JSON model (a placeholder trace
    stands in for the file); ``Q`` and ``speed_scale`` are read as JSON numbers (``NaN`` is
    refused as the JSON model refuses it).

    Raises
    ------
    pydantic.ValidationError
    """
    placeholder = {"time_s": [0.0, 1.0], "lat_deg": [0.0, 0.0], "lon_deg": [0.0, 0.0]}
    values = {k: _form_number(v) if k in _NUMBER_FIELDS else v for k, v in fields.items()}
    return EstimateRequest.model_validate({**values, "trace": placeholder})


def estimate(repository: Repository, req: EstimateRequest, trace: Trace, source: str) -> dict:
    """The estimate response of a request and its trace.

    Parameters
    ----------
    repository : Repository
        Where a ``vehicle_id`` is looked up.
    req : EstimateRequest
        Vehicle, terrain, method, queue choice, speed scale, whether to return the series.
    trace : Trace
        The trace (``req.trace`` for JSON; the uploaded file's for an upload).
    source : str
        ``"json"`` or ``"file"``: where a ``speed_mps`` channel comes from, for messages.

    Returns
    -------
    dict
        The :class:`api.schemas.responses.EstimateResponse` fields.
    """
    from energy_model.trip_energy import estimate_trip_energy

    if req.auto_q == "speed":
        check_speed_channel(trace, source)
    vehicle = repository.vehicle(req.vehicle, req.vehicle_id)
    terrain = vehicle.single_terrain(req.terrain)  # UnknownTerrainError: 422 at body.terrain
    q_reference = "speed_mps" if req.auto_q == "speed" else None
    with numeric_failures(("body", "trace")):
        est = estimate_trip_energy(
            trace,
            vehicle,
            method=req.method,
            Q=req.Q,
            q_reference=q_reference,
            speed_scale=req.speed_scale,
            terrain=terrain,
        )
    out = {
        "energy_wh": finite(est.energy_wh),
        "average_power_w": finite(est.average_power_w),
        "duration_s": finite(est.duration_s),
        "distance_m": finite(est.distance_m),
        "Q": int(est.Q),
        "q_rule": Q_RULES[est.q_rule],
        "noise_sigma_m": finite(est.noise_sigma_m),
        "method": str(est.method),
        "points": len(trace),
        "speed_scale": float(req.speed_scale),
        "series": None,
    }
    if req.include_series:
        out["series"] = {
            "time_s": finite_series(est.time_s),
            "speed_mps": finite_series(est.speed_mps),
            "power_w": finite_series(est.power_w),
        }
    return out
