"""CSV traces: a header row, a column mapping (:class:`CsvColumns`), one sample per row.

Sources as in :mod:`energy_model.io.source`; repeated and backward times handled by
:func:`energy_model.io.source.monotone_keep`.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..trace import Trace
from .source import (
    check_duplicates,
    csv_rows,
    file_stem,
    monotone_keep,
    read_source_text,
    source_label,
)

__all__ = ["CsvColumns", "read_csv_trace", "write_csv_trace"]


_TIME_KINDS = ("auto", "seconds", "iso8601", "epoch_s", "epoch_ms")
_TIME_ALIASES = ("time_s", "t_s", "time", "timestamp", "t", "datetime", "date_time", "utc")
_LAT_ALIASES = ("lat_deg", "lat", "latitude")
_LON_ALIASES = ("lon_deg", "lon", "lng", "long", "longitude")
_ELEV_ALIASES = (
    "elevation_m",
    "elevation",
    "ele",
    "alt_m",
    "altitude_m",
    "alt",
    "altitude",
    "height_m",
    "height",
)


@dataclass(frozen=True)
class CsvColumns:
    """Column mapping of a CSV trace (header row required).

    Parameters
    ----------
    time : str or None
        Time column. ``None`` picks the first header (case-insensitive) among
        ``time_s, t_s, time, timestamp, t, datetime, date_time, utc``.
    time_kind : {"auto", "seconds", "iso8601", "epoch_s", "epoch_ms"}
        ``"seconds"``: seconds from any origin, kept as they are [s]. ``"iso8601"``:
        timestamps such as ``2020-05-14T22:10:46.5Z`` converted to seconds since the Unix
        epoch, UTC (a timestamp without offset is taken as UTC). ``"epoch_s"`` /
        ``"epoch_ms"``: Unix time in seconds / milliseconds. ``"auto"``: numbers are
        seconds, anything else must be ISO-8601.
    lat, lon : str or None
        Latitude / longitude columns in decimal degrees [deg]. ``None`` picks among
        ``lat_deg, lat, latitude`` and ``lon_deg, lon, lng, long, longitude``.
    elevation : str or None
        Height column [m]. ``None`` picks among ``elevation_m, elevation, ele, alt_m,
        altitude_m, alt, altitude, height_m, height`` when present; a trace without one has
        ``elevation_m = None``. ``""`` means: never read an elevation.
    channels : mapping of str to str, or None
        Extra columns to keep, ``{csv_column: channel_name}`` (name it with its unit,
        e.g. ``{"can_speed": "speed_mps"}``). ``None`` keeps every other column whose
        values are all numbers, under its own header name.
    negate_lon : bool
        Negate longitudes, for files that write west longitudes without a sign.
    delimiter : str
        Field separator.
    """

    time: str | None = None
    time_kind: str = "auto"
    lat: str | None = None
    lon: str | None = None
    elevation: str | None = None
    channels: dict | None = None
    negate_lon: bool = False
    delimiter: str = ","

    def __post_init__(self) -> None:
        if self.time_kind not in _TIME_KINDS:
            raise ValueError(f"time_kind must be one of {_TIME_KINDS}, got {self.time_kind!r}")
        if not isinstance(self.delimiter, str) or len(self.delimiter) != 1:
            raise ValueError(f"delimiter must be a single character, got {self.delimiter!r}")
        if self.channels is not None:
            if not hasattr(self.channels, "items"):
                raise ValueError("channels must be a mapping {csv_column: channel_name} or None")
            for k, v in self.channels.items():
                if not isinstance(k, str) or not isinstance(v, str) or not v:
                    raise ValueError(f"channels: bad entry {k!r}: {v!r}")


def _pick_column(header: list[str], wanted: str | None, aliases, what: str, label: str):
    lower = {h.lower(): h for h in reversed(header)}
    if wanted is not None:
        if wanted in header:
            return wanted
        if wanted.lower() in lower:
            return lower[wanted.lower()]
        raise ValueError(f"{label}: {what} column {wanted!r} not found; header is {header}")
    for a in aliases:
        if a in lower:
            return lower[a]
    return None


def _parse_iso(text: str, column: str, line: int, label: str) -> float:
    from datetime import datetime, timezone

    s = text.strip()
    if s.endswith(("Z", "z")):
        s = s[:-1] + "+00:00"
    try:
        stamp = datetime.fromisoformat(s)
    except ValueError:
        raise ValueError(
            f"{label}: column {column!r}, line {line}: not an ISO-8601 timestamp: {text!r}"
        ) from None
    if stamp.tzinfo is None:
        stamp = stamp.replace(tzinfo=timezone.utc)
    return stamp.timestamp()


def _all_numeric(values: list[str]) -> bool:
    try:
        arr = np.array(values, dtype=float)
    except ValueError:
        return False
    return bool(np.all(np.isfinite(arr)))


def read_csv_trace(
    source, columns: CsvColumns | None = None, *, duplicates: str = "drop", name: str | None = None
) -> Trace:
    """Read a trace from a CSV file with a header row.

    Parameters
    ----------
    source : str, os.PathLike, bytes or file-like
        The CSV (plain or gzip).
    columns : CsvColumns or None
        Column mapping; ``None`` uses ``CsvColumns()`` (``time_s``/``lat_deg``/``lon_deg``/
        ``elevation_m`` and their common aliases, see :class:`CsvColumns`).
    duplicates : {"drop", "error"}
        Rows whose time repeats the previous row's: dropped (first kept) or an error.
        Times that go backwards are always an error.
    name : str or None
        Trace name; default the file name without extensions.

    Returns
    -------
    Trace
        Times [s] as described by ``columns.time_kind``; positions [deg]; channels.

    Raises
    ------
    ValueError
        Missing column, a cell that is not a number (naming column and line), a row of the
        wrong length, backward or (with ``duplicates="error"``) repeated times.
    """
    cols = CsvColumns() if columns is None else columns
    if not isinstance(cols, CsvColumns):
        raise ValueError(f"columns must be a CsvColumns, got {type(columns).__name__}")
    check_duplicates(duplicates)
    label = source_label(source)
    all_rows = csv_rows(read_source_text(source), label, cols.delimiter)
    if not all_rows:
        raise ValueError(f"{label}: empty file (no header row)")
    header = [h.strip() for h in all_rows[0][1]]
    lines: list[int] = []
    rows: list[list[str]] = []
    for lineno, r in all_rows[1:]:
        if not r or all(not c.strip() for c in r):
            continue
        if len(r) != len(header):
            raise ValueError(f"{label}: line {lineno} has {len(r)} fields, expected {len(header)}")
        rows.append([c.strip() for c in r])
        lines.append(lineno)
    if not rows:
        raise ValueError(f"{label}: no data rows")

    tcol = _pick_column(header, cols.time, _TIME_ALIASES, "time", label)
    latcol = _pick_column(header, cols.lat, _LAT_ALIASES, "latitude", label)
    loncol = _pick_column(header, cols.lon, _LON_ALIASES, "longitude", label)
    for what, c in (("time", tcol), ("latitude", latcol), ("longitude", loncol)):
        if c is None:
            raise ValueError(
                f"{label}: no {what} column found in header {header}; name it with CsvColumns"
            )
    if cols.elevation == "":
        zcol = None
    else:
        zcol = _pick_column(header, cols.elevation, _ELEV_ALIASES, "elevation", label)

    index = {h: j for j, h in enumerate(header)}

    def column(c: str) -> list[str]:
        j = index[c]
        return [r[j] for r in rows]

    def floats(c: str) -> np.ndarray:
        values = column(c)
        out = np.empty(len(values))
        for i, v in enumerate(values):
            try:
                out[i] = float(v)
            except ValueError:
                raise ValueError(
                    f"{label}: column {c!r}, line {lines[i]}: not a number: {v!r}"
                ) from None
            if not np.isfinite(out[i]):
                raise ValueError(f"{label}: column {c!r}, line {lines[i]}: NaN or infinite value")
        return out

    raw_t = column(tcol)
    kind = cols.time_kind
    if kind == "auto":
        kind = "seconds" if _all_numeric(raw_t) else "iso8601"
    if kind == "iso8601":
        t = np.array([_parse_iso(v, tcol, lines[i], label) for i, v in enumerate(raw_t)])
    else:
        t = floats(tcol)
        if kind == "epoch_ms":
            t = t / 1000.0
    lat = floats(latcol)
    lon = floats(loncol)
    if cols.negate_lon:
        lon = -lon
    for c, arr, lim in ((latcol, lat, 90.0), (loncol, lon, 180.0)):
        bad = np.abs(arr) > lim
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(
                f"{label}: column {c!r}, line {lines[i]}: {float(arr[i])!r} "
                f"outside [-{lim:g}, {lim:g}]"
            )
    z = floats(zcol) if zcol is not None else None

    used = {tcol, latcol, loncol, zcol}
    channels: dict[str, np.ndarray] = {}
    if cols.channels is None:
        for c in header:
            if c not in used and _all_numeric(column(c)):
                channels[c] = floats(c)
    else:
        for c, chan in cols.channels.items():
            found = _pick_column(header, c, (), "channel", label)
            channels[chan] = floats(found)

    keep = monotone_keep(t, [f"line {n}" for n in lines], duplicates, label)
    if name is None:
        name = file_stem(Path(label)) if label != "<input>" else ""
    return Trace(
        time_s=t[keep],
        lat_deg=lat[keep],
        lon_deg=lon[keep],
        elevation_m=None if z is None else z[keep],
        channels={k: v[keep] for k, v in channels.items()},
        name=name,
    )


def write_csv_trace(trace: Trace, target=None) -> str:
    """Write a trace as CSV (``time_s,lat_deg,lon_deg[,elevation_m],<channels>``).

    The inverse of :func:`read_csv_trace` with default columns: full float precision
    (``repr``), header row, ``\\n`` line ends.

    Parameters
    ----------
    trace : Trace
        The trace to write.
    target : str, os.PathLike, text file-like or None
        Where to write; ``None`` only returns the text.

    Returns
    -------
    str
        The CSV text.
    """
    if not isinstance(trace, Trace):
        raise ValueError(f"trace must be a Trace, got {type(trace).__name__}")
    names = ["time_s", "lat_deg", "lon_deg"]
    cols = [trace.time_s, trace.lat_deg, trace.lon_deg]
    if trace.elevation_m is not None:
        names.append("elevation_m")
        cols.append(trace.elevation_m)
    for k, v in trace.channels.items():
        names.append(k)
        cols.append(v)
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    for row in zip(*cols, strict=True):
        buf.write(",".join(repr(float(x)) for x in row) + "\n")
    text = buf.getvalue()
    if target is not None:
        if isinstance(target, (str, os.PathLike)):
            Path(target).write_text(text)
        else:
            target.write(text)
    return text
