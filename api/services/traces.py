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
    "read_upload_bytes",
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


#: Bytes read from an upload (or produced by decompression) at a time [bytes].
CHUNK_BYTES = 64 * 1024

_GZIP_MAGIC = b"\x1f\x8b"


class _Counter:
    """Counts the rows of a trace file as its bytes go by: lines (CSV, NMEA) or GPX track
    points, whichever is more, so that the row cap is enforced while reading."""

    def __init__(self):
        self.lines = 0
        self.points = 0
        self._tail = b""

    def feed(self, chunk: bytes) -> int:
        self.lines += chunk.count(b"\n")
        text = self._tail + chunk
        self.points += text.count(b"<trkpt") - self._tail.count(b"<trkpt")
        self._tail = text[-5:]
        return max(self.lines, self.points)


def _chunks(stream):
    while True:
        chunk = stream.read(CHUNK_BYTES)
        if not chunk:
            return
        yield chunk


def _gunzip(chunks, read: list[int]):
    """Decompress gzip ``chunks`` (members one after another) in pieces of at most
    :data:`CHUNK_BYTES`; ``read[0]`` counts the compressed bytes consumed."""
    import zlib

    d = zlib.decompressobj(wbits=31)
    for chunk in chunks:
        read[0] += len(chunk)
        data = chunk
        while data:
            out = d.decompress(data, CHUNK_BYTES)
            if out:
                yield out
            data = d.unconsumed_tail
            if d.eof:
                rest = d.unused_data
                d = zlib.decompressobj(wbits=31)
                data = rest + data if rest else data
        # a member may still hold output without more input
    while True:
        out = d.decompress(b"", CHUNK_BYTES) if not d.eof else b""
        if not out:
            return
        yield out


def read_upload_bytes(stream, max_bytes: int, max_points: int, loc=("body", "file")) -> bytes:
    """The bytes of an uploaded trace file, gunzipped (nested gzip too), read in chunks.

    Reading stops with 413 as soon as the decompressed bytes pass ``max_bytes`` or the rows
    (lines, or GPX track points) pass ``max_points`` plus one header line: a gzip bomb or a
    file of millions of rows costs at most about ``max_bytes`` of memory and is not parsed.

    Parameters
    ----------
    stream : binary file-like object
        The upload (read from its current position).
    max_bytes : int
        Largest decompressed size [bytes].
    max_points : int
        Largest trace [samples].
    loc : sequence
        Where the file is in the request.

    Raises
    ------
    TooLarge
        413 naming the limit and how much was read before stopping.
    """
    import io

    first = stream.read(CHUNK_BYTES)
    data = first
    levels = 0
    while data[:2] == _GZIP_MAGIC and levels < 4:
        levels += 1
        source = _chunks(stream) if levels == 1 else _chunks(io.BytesIO(b""))
        read = [0]
        counter = _Counter()
        out = bytearray()
        for piece in _gunzip(_prepend(data, source), read):
            out += piece
            if len(out) > max_bytes:
                raise TooLarge(
                    f"the uploaded trace is over {max_bytes} bytes after decompression "
                    f"(max_upload_bytes); stopped after {len(out)} decompressed bytes from "
                    f"{read[0]} compressed bytes",
                    loc,
                )
            if counter.feed(piece) > max_points + 1:
                raise TooLarge(
                    f"the uploaded trace has more than {max_points} rows (max_trace_points); "
                    f"stopped after {len(out)} decompressed bytes",
                    loc,
                )
        data = bytes(out)
        stream = io.BytesIO(b"")
    if levels:
        return data
    out = bytearray(first)
    counter = _Counter()
    counter.feed(first)
    for chunk in _chunks(stream):
        out += chunk
        if len(out) > max_bytes:
            raise TooLarge(
                f"the uploaded trace is over {max_bytes} bytes (max_upload_bytes); stopped "
                f"after {len(out)} bytes",
                loc,
            )
        if counter.feed(chunk) > max_points + 1:
            raise TooLarge(
                f"the uploaded trace has more than {max_points} rows (max_trace_points); "
                f"stopped after {len(out)} bytes",
                loc,
            )
    if counter.feed(b"") > max_points + 1 or len(out) > max_bytes:
        raise TooLarge(f"the uploaded trace has more than {max_points} rows", loc)
    return bytes(out)


def _prepend(first: bytes, rest):
    yield first
    yield from rest


def read_uploaded_trace(data: bytes, fmt: str | None) -> Trace:
    """An uploaded trace file (gzip too); ``fmt`` None tells the format from the content.

    ``data`` should come from :func:`read_upload_bytes` (limits enforced while reading).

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
