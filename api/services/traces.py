"""GNSS traces of requests: the JSON model or an uploaded file as an
:class:`energy_model.trace.Trace`, and the checks every trace of a request passes."""

from __future__ import annotations

from energy_model.io import TRACE_FORMATS, read_trace
from energy_model.trace import Trace

from ..core.errors import InvalidInput, TooLarge, errors_at
from ..schemas.requests import TraceIn

__all__ = [
    "TRACE_FORMATS",
    "check_points",
    "check_speed_channel",
    "format_from_name",
    "read_uploaded_trace",
    "trace_from_model",
]


def trace_from_model(t: TraceIn) -> Trace:
    """The library's trace of a validated JSON trace (``power_w`` and ``speed_mps`` as
    channels, the names the calibration and trip-energy code read)."""
    channels = {}
    if t.power_w is not None:
        channels["power_w"] = t.power_w
    if t.speed_mps is not None:
        channels["speed_mps"] = t.speed_mps
    return Trace(t.time_s, t.lat_deg, t.lon_deg, t.elevation_m, channels=channels, name=t.name)


def check_points(n: int, limit: int, loc) -> None:
    """413 at ``loc`` for a trace of ``n`` samples over ``limit`` [samples]."""
    if n > limit:
        raise TooLarge(f"trace of {n} points exceeds the limit of {limit} points", loc)


def format_from_name(filename: str | None) -> str | None:
    """The trace format of a file name (``drive.csv.gz`` -> ``"csv"``), or None."""
    name = (filename or "").lower().removesuffix(".gz")
    return next((f for f in TRACE_FORMATS if name.endswith("." + f)), None)


def read_uploaded_trace(data: bytes, fmt: str | None) -> Trace:
    """An uploaded trace file (gzip too); ``fmt`` None tells the format from the content.

    Raises
    ------
    fastapi.exceptions.RequestValidationError
        The file cannot be read, 422 at ``body.file``.
    """
    with errors_at(
        ("body", "file"), context=f"cannot read the trace ({fmt or 'format from content'})"
    ):
        return read_trace(data, format=fmt)


def check_speed_channel(trace: Trace, source: str) -> None:
    """422 at ``auto_q`` unless the trace has a usable ``speed_mps`` channel (auto_q "speed").

    ``source`` tells where the channel comes from, for the message: ``"json"`` (the trace's
    ``speed_mps`` field) or ``"file"`` (an upload: NMEA RMC speed over ground on every epoch,
    a CSV ``speed_mps`` column; GPX has none).
    """
    import numpy as np

    where = (
        "give the trace's speed_mps samples"
        if source == "json"
        else "the uploaded trace needs one: an NMEA log with an RMC speed over ground on "
        "every epoch, or a CSV with a speed_mps column (GPX has no speed)"
    )
    speed = trace.channels.get("speed_mps")
    problem = None
    if speed is None:
        problem = "the trace has no speed_mps channel"
    else:
        v = np.asarray(speed, dtype=float)
        if not np.all(np.isfinite(v)):
            i = int(np.flatnonzero(~np.isfinite(v))[0])
            problem = f"speed_mps has NaN or infinite values (first at sample {i})"
        elif np.any(v < 0):
            i = int(np.flatnonzero(v < 0)[0])
            problem = f"speed_mps must be >= 0 [m/s] (sample {i} is {float(v[i])!r})"
    if problem is not None:
        raise InvalidInput(
            f'auto_q "speed" chooses Q against the trace\'s speed_mps channel, but {problem}: '
            f'{where}, or use auto_q "noise"',
            ("body", "auto_q"),
        )
