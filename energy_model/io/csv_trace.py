"""Readers: the MOTIVES data set's files and generic CSV / GPX / NMEA traces, all to `Trace`.

Every reader returns :class:`energy_model.trace.Trace` (times in seconds, strictly increasing;
positions in degrees) or, for dynamometer tests, :class:`LabTest`.

Sources
-------
A ``source`` argument may be a path (``str`` or ``os.PathLike``), raw ``bytes``, or a text
or binary file-like object (an uploaded file). Gzip-compressed input is recognised by its
magic bytes, whatever the file name. A ``str`` is always a path: pass document text as
``bytes`` or ``io.StringIO``.

Times
-----
MOTIVES files: ``t_s`` from 0. CSV: as the column mapping says (seconds as written, or
ISO-8601 / epoch converted to Unix seconds). GPX and NMEA: Unix seconds, UTC (an NMEA log
without any RMC date counts from midnight of its first day). Absolute Unix times near
``1.6e9`` s keep a resolution of about 0.2 us in float64.

Repeated samples
----------------
``Trace`` requires strictly increasing times. The generic readers (CSV, GPX, NMEA) handle
repeats explicitly, the same way everywhere:

* rows whose time equals the previous kept row's time are **dropped** (the first one is
  kept) with ``duplicates="drop"`` (the default), or rejected with ``duplicates="error"``;
* a time that goes **backwards** is an error (``ValueError`` naming the row/line), except
  for the NMEA midnight rollover, which is unwrapped;
* repeated *positions* at distinct times (a receiver holding its fix while standing still)
  are kept as they are: they carry real timing information. The MOTIVES ``gnss_new``
  channel marks the rows whose position changed.
"""

from __future__ import annotations

import csv
import functools
import gzip
import io
import operator
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .trace import Trace

__all__ = [
    "LabTest",
    "read_motives_trip",
    "read_motives_lab",
    "read_motives_manifest",
    "list_motives_trips",
    "list_motives_lab",
    "CsvColumns",
    "read_csv_trace",
    "write_csv_trace",
    "read_gpx",
    "write_gpx",
    "read_nmea",
    "read_trace",
    "KNOT_MPS",
]

# --------------------------------------------------------------------------------------
# source handling


def _source_label(source) -> str:
    if isinstance(source, (str, os.PathLike)):
        return str(source)
    name = getattr(source, "name", None)
    if isinstance(name, str):
        return name
    return "<input>"


def _read_source_bytes(source) -> bytes:
    """Raw bytes of a path, bytes object or file-like object, gunzipped when compressed."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
    elif isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.is_file():
            raise ValueError(f"source: no such file {str(path)!r}")
        data = path.read_bytes()
    elif hasattr(source, "read"):
        data = source.read()
        if isinstance(data, str):
            data = data.encode("utf-8")
        elif not isinstance(data, (bytes, bytearray)):
            raise ValueError("source: read() returned neither str nor bytes")
        data = bytes(data)
    else:
        raise ValueError(
            f"source must be a path, bytes or a file-like object, got {type(source).__name__}"
        )
    if data[:2] == b"\x1f\x8b":
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError) as exc:
            raise ValueError(
                f"source {_source_label(source)!r}: corrupt gzip data ({exc})"
            ) from exc
    return data


def _read_source_text(source) -> str:
    data = _read_source_bytes(source)
    if data[:3] == b"\xef\xbb\xbf":
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _stem(path: Path) -> str:
    name = path.name
    for suffix in (".gz", ".csv", ".gpx", ".nmea", ".txt"):
        if name.lower().endswith(suffix):
            name = name[: -len(suffix)]
    return name


def _csv_rows(text: str, label: str, delimiter: str = ",") -> list[tuple[int, list[str]]]:
    """All rows of a CSV text with their line numbers; malformed CSV is a ValueError."""
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    out = []
    try:
        for row in reader:
            out.append((reader.line_num, row))
    except csv.Error as exc:
        raise ValueError(f"{label}: line {reader.line_num + 1}: malformed CSV ({exc})") from None
    return out


def _numeric_table(text: str, required: tuple[str, ...], label: str) -> dict[str, np.ndarray]:
    """Parse a headed numeric CSV into float columns; errors name the column and line."""
    all_rows = _csv_rows(text, label)
    if not all_rows:
        raise ValueError(f"{label}: empty file (no header row)")
    header = [h.strip() for h in all_rows[0][1]]
    missing = [c for c in required if c not in header]
    if missing:
        raise ValueError(f"{label}: missing column(s) {missing}; header is {header}")
    rows = [r for _, r in all_rows[1:] if r]
    if not rows:
        raise ValueError(f"{label}: no data rows")
    ncol = len(header)
    for i, r in enumerate(rows):
        if len(r) != ncol:
            raise ValueError(f"{label}: line {i + 2} has {len(r)} fields, expected {ncol}")
    out = {}
    for j, col in enumerate(header):
        try:
            out[col] = np.array([r[j] for r in rows], dtype=float)
        except ValueError:
            for i, r in enumerate(rows):
                try:
                    float(r[j])
                except ValueError:
                    raise ValueError(
                        f"{label}: column {col!r}, line {i + 2}: not a number: {r[j]!r}"
                    ) from None
            raise
        bad = ~np.isfinite(out[col])
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{label}: column {col!r}, line {i + 2}: NaN or infinite value")
    return out


# --------------------------------------------------------------------------------------
# MOTIVES data set

_TRIP_CHANNELS = ("speed_mps", "power_w", "voltage_v", "current_a", "gnss_new", "temp_c")
_TRIP_COLUMNS = ("t_s", "lat_deg", "lon_deg", "elevation_m") + _TRIP_CHANNELS
_LAB_COLUMNS = (
    "t_s",
    "speed_mps",
    "schedule_speed_mps",
    "voltage_v",
    "current_a",
    "power_w",
    "power_ch2_w",
)


def read_motives_trip(path) -> Trace:
    """Read one MOTIVES road trip (``trips/NNN.csv.gz``, 1 Hz bins).

    Parameters
    ----------
    path : str, os.PathLike, bytes or file-like
        The trip file (gzip or plain CSV). For bytes or a file object without a name the
        trace name is empty.

    Returns
    -------
    Trace
        ``time_s`` = ``t_s`` (start of each 1 s bin) [s]; ``lat_deg``, ``lon_deg`` [deg]
        (the last fix in the bin; held while standing still); ``elevation_m`` [m] (integer
        metres, updates every 2-5 s); channels ``speed_mps`` (CAN speed, bin mean) [m/s],
        ``power_w`` (battery power, positive = discharge) [W], ``voltage_v`` [V],
        ``current_a`` (positive = discharge) [A], ``gnss_new`` (1 where the position
        changed) [-], ``temp_c`` (ambient) [degC]; ``name`` = trip id (``"001"``).

    Notes
    -----
    Trip energy ``sum(power_w) * 1 s / 3600`` equals the manifest's ``energy_wh_vi``.
    Positions lag CAN speed by about 0.13 s (data README); no correction is applied here.
    """
    label = _source_label(path)
    table = _numeric_table(_read_source_text(path), _TRIP_COLUMNS, label)
    name = _stem(Path(label)) if label != "<input>" else ""
    return Trace(
        time_s=table["t_s"],
        lat_deg=table["lat_deg"],
        lon_deg=table["lon_deg"],
        elevation_m=table["elevation_m"],
        channels={c: table[c] for c in _TRIP_CHANNELS},
        name=name,
    )


@dataclass(frozen=True)
class LabTest:
    """One MOTIVES chassis-dynamometer test at 1 Hz (no GNSS).

    Parameters
    ----------
    name : str
        Lab file id, ``<set>__<name>`` (e.g. ``"CLTC_CSS__01_CLTC_01"``).
    time_s : numpy.ndarray
        Start of each 1 s bin, from 0 [s].
    speed_mps : numpy.ndarray
        Dynamometer actual speed [m/s].
    schedule_speed_mps : numpy.ndarray
        Target speed of the drive cycle [m/s].
    voltage_v : numpy.ndarray
        Battery voltage (channel 1) [V].
    current_a : numpy.ndarray
        Sum of both channels' currents, positive = discharge [A].
    power_w : numpy.ndarray
        Battery power of both channels, positive = discharge [W].
    power_ch2_w : numpy.ndarray
        Channel-2 (auxiliary branch) share, already included in ``power_w`` [W].
    """

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    schedule_speed_mps: np.ndarray
    voltage_v: np.ndarray
    current_a: np.ndarray
    power_w: np.ndarray
    power_ch2_w: np.ndarray

    def __len__(self) -> int:
        return int(self.time_s.shape[0])


def read_motives_lab(path) -> LabTest:
    """Read one MOTIVES dynamometer test (``lab/<set>__<name>.csv.gz``).

    Parameters
    ----------
    path : str, os.PathLike, bytes or file-like
        The lab file (gzip or plain CSV).

    Returns
    -------
    LabTest
        Arrays as floats; ``time_s`` strictly increasing.
    """
    label = _source_label(path)
    table = _numeric_table(_read_source_text(path), _LAB_COLUMNS, label)
    t = table["t_s"]
    if t.size > 1 and np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise ValueError(f"{label}: column 't_s' not strictly increasing at line {i + 3}")
    name = _stem(Path(label)) if label != "<input>" else ""
    return LabTest(
        name=name,
        time_s=t,
        **{c: table[c] for c in _LAB_COLUMNS[1:]},
    )


def _motives_subdir(data_dir, sub: str) -> Path:
    d = Path(data_dir)
    if not d.is_dir():
        raise ValueError(f"data_dir: not a directory: {str(d)!r}")
    if (d / sub).is_dir():
        return d / sub
    if d.name == sub:
        return d
    raise ValueError(f"data_dir: {str(d)!r} has no {sub!r} folder")


def list_motives_trips(data_dir) -> dict[str, Path]:
    """Road trip files of a MOTIVES folder, by trip id, in id order.

    Parameters
    ----------
    data_dir : str or os.PathLike
        The ``motives`` folder (holding ``trips/``) or the ``trips`` folder itself.

    Returns
    -------
    dict of str to pathlib.Path
        ``{"001": .../trips/001.csv.gz, ...}`` (ids keep their leading zeros).
    """
    trips = _motives_subdir(data_dir, "trips")
    files = sorted(trips.glob("*.csv.gz")) + sorted(trips.glob("*.csv"))
    out: dict[str, Path] = {}
    for f in files:
        out.setdefault(_stem(f), f)
    return dict(sorted(out.items()))


def list_motives_lab(data_dir) -> dict[str, Path]:
    """Dynamometer test files of a MOTIVES folder, by lab id (``<set>__<name>``), sorted.

    Parameters
    ----------
    data_dir : str or os.PathLike
        The ``motives`` folder (holding ``lab/``) or the ``lab`` folder itself.
    """
    lab = _motives_subdir(data_dir, "lab")
    files = sorted(lab.glob("*.csv.gz")) + sorted(lab.glob("*.csv"))
    out: dict[str, Path] = {}
    for f in files:
        out.setdefault(_stem(f), f)
    return dict(sorted(out.items()))


def _manifest_value(text: str):
    if text == "":
        return None
    try:
        as_int = int(text)
    except ValueError:
        pass
    else:
        return as_int
    try:
        return float(text)
    except ValueError:
        return text


# Columns kept as text even when they look numeric.
_MANIFEST_TEXT = {
    "id",
    "kind",
    "source_file",
    "lab_set",
    "lab_test",
    "lab_seq",
    "lab_repeat_label",
    "time_first_raw",
}


def read_motives_manifest(path) -> dict[str, dict]:
    """Read ``motives/manifest.csv``: one dict per trip or lab test, keyed by id.

    Parameters
    ----------
    path : str, os.PathLike, bytes or file-like
        The manifest file, or the ``motives`` folder holding it.

    Returns
    -------
    dict of str to dict
        ``{id: row}`` in file order. Identifier-like columns (``id``, ``kind``,
        ``source_file``, ``lab_set``, ``lab_test``, ``lab_seq``, ``lab_repeat_label``,
        ``time_first_raw``) stay strings, so ``"001"`` keeps its leading zeros; other
        columns are ``int`` or ``float`` (units in their names: ``distance_m_can`` [m],
        ``energy_wh_vi`` [Wh], ...); empty cells (not applicable) are ``None``.
    """
    if isinstance(path, (str, os.PathLike)) and Path(path).is_dir():
        path = Path(path) / "manifest.csv"
    label = _source_label(path)
    all_rows = _csv_rows(_read_source_text(path), label)
    if not all_rows or "id" not in [h.strip() for h in all_rows[0][1]]:
        raise ValueError(f"{label}: manifest has no 'id' column")
    header = [h.strip() for h in all_rows[0][1]]
    out: dict[str, dict] = {}
    for lineno, values in all_rows[1:]:
        if not values:
            continue
        if len(values) != len(header):
            raise ValueError(
                f"{label}: line {lineno} has {len(values)} fields, expected {len(header)}"
            )
        rec = {
            k: ((v or None) if k in _MANIFEST_TEXT else _manifest_value(v))
            for k, v in zip(header, values, strict=True)
        }
        rid = rec["id"]
        if not rid:
            raise ValueError(f"{label}: line {lineno}: empty 'id'")
        if rid in out:
            raise ValueError(f"{label}: line {lineno}: duplicate id {rid!r}")
        out[rid] = rec
    return out


# --------------------------------------------------------------------------------------
# generic traces: common handling of repeated and unsorted times

_DUPLICATE_POLICIES = ("drop", "error")


def _check_duplicates_arg(duplicates: str) -> str:
    if duplicates not in _DUPLICATE_POLICIES:
        raise ValueError(f"duplicates must be one of {_DUPLICATE_POLICIES}, got {duplicates!r}")
    return duplicates


def _monotone_keep(time_s: np.ndarray, where: list[str], duplicates: str, label: str) -> np.ndarray:
    """Mask of the samples to keep: repeated times dropped (or rejected), backward steps rejected.

    ``where[i]`` describes sample i's origin (``"line 12"``, ``"track point 4"``) for messages.
    """
    n = time_s.shape[0]
    keep = np.ones(n, dtype=bool)
    if n < 2:
        return keep
    d = np.diff(time_s)
    if np.any(d < 0):
        i = int(np.argmax(d < 0)) + 1
        raise ValueError(
            f"{label}: time goes backwards at {where[i]} "
            f"({float(time_s[i])!r} s after {float(time_s[i - 1])!r} s); sort the input first"
        )
    rep = np.concatenate(([False], d == 0))
    if rep.any():
        if duplicates == "error":
            i = int(np.argmax(rep))
            raise ValueError(f"{label}: repeated time {float(time_s[i])!r} s at {where[i]}")
        keep &= ~rep
    return keep


def _require_samples(n: int, label: str) -> None:
    if n == 0:
        raise ValueError(f"{label}: no samples with a time and a position")


# --------------------------------------------------------------------------------------
# CSV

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
    _check_duplicates_arg(duplicates)
    label = _source_label(source)
    all_rows = _csv_rows(_read_source_text(source), label, cols.delimiter)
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

    keep = _monotone_keep(t, [f"line {n}" for n in lines], duplicates, label)
    if name is None:
        name = _stem(Path(label)) if label != "<input>" else ""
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


# --------------------------------------------------------------------------------------
# GPX


def read_gpx(source, *, duplicates: str = "drop", name: str | None = None) -> Trace:
    """Read the track points of a GPX file (gpxpy).

    All tracks and segments are concatenated in file order. Every track point must carry a
    time; elevations are read when every point has one (else ``elevation_m`` is None).
    Routes and waypoints are ignored.

    Parameters
    ----------
    source : str, os.PathLike, bytes or file-like
        The GPX document (plain or gzip).
    duplicates : {"drop", "error"}
        Points whose time repeats the previous point's: dropped or an error.
    name : str or None
        Trace name; default the first track's name, else the file name.

    Returns
    -------
    Trace
        ``time_s`` = seconds since the Unix epoch, UTC (a time without zone is taken as
        UTC) [s]; positions [deg]; ``elevation_m`` [m] or None.
    """
    import gpxpy
    import gpxpy.gpx

    _check_duplicates_arg(duplicates)
    label = _source_label(source)
    text = _read_source_text(source)
    try:
        doc = gpxpy.parse(text)
    except gpxpy.gpx.GPXException as exc:
        raise ValueError(f"{label}: not a valid GPX document ({exc})") from exc
    from datetime import timezone

    t, lat, lon, z, where = [], [], [], [], []
    k = 0
    for ti, track in enumerate(doc.tracks):
        for si, seg in enumerate(track.segments):
            for pi, p in enumerate(seg.points):
                k += 1
                loc = f"track {ti + 1} segment {si + 1} point {pi + 1}"
                if p.time is None:
                    raise ValueError(f"{label}: {loc} has no <time>")
                stamp = p.time if p.time.tzinfo else p.time.replace(tzinfo=timezone.utc)
                t.append(stamp.timestamp())
                lat.append(p.latitude)
                lon.append(p.longitude)
                z.append(p.elevation)
                where.append(loc)
    _require_samples(len(t), label)
    t_arr = np.asarray(t, dtype=float)
    lat_arr = np.asarray(lat, dtype=float)
    lon_arr = np.asarray(lon, dtype=float)
    for what, arr, lim in (("lat", lat_arr, 90.0), ("lon", lon_arr, 180.0)):
        bad = ~np.isfinite(arr) | (np.abs(arr) > lim)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{label}: {where[i]}: {what}={float(arr[i])!r} invalid")
    z_arr = None if any(v is None for v in z) else np.asarray(z, dtype=float)
    keep = _monotone_keep(t_arr, where, duplicates, label)
    if name is None:
        if doc.tracks and doc.tracks[0].name:
            name = doc.tracks[0].name
        else:
            name = _stem(Path(label)) if label != "<input>" else ""
    return Trace(
        time_s=t_arr[keep],
        lat_deg=lat_arr[keep],
        lon_deg=lon_arr[keep],
        elevation_m=None if z_arr is None else z_arr[keep],
        name=name,
    )


def write_gpx(trace: Trace) -> str:
    """GPX 1.1 text of a trace (one track, one segment; times as UTC).

    Parameters
    ----------
    trace : Trace
        Its ``time_s`` must be seconds since the Unix epoch [s].
    """
    from datetime import datetime, timezone

    import gpxpy.gpx

    gpx = gpxpy.gpx.GPX()
    track = gpxpy.gpx.GPXTrack(name=trace.name or None)
    seg = gpxpy.gpx.GPXTrackSegment()
    z = trace.elevation_m
    for i in range(len(trace)):
        seg.points.append(
            gpxpy.gpx.GPXTrackPoint(
                latitude=float(trace.lat_deg[i]),
                longitude=float(trace.lon_deg[i]),
                elevation=None if z is None else float(z[i]),
                time=datetime.fromtimestamp(float(trace.time_s[i]), tz=timezone.utc),
            )
        )
    track.segments.append(seg)
    gpx.tracks.append(track)
    return gpx.to_xml(version="1.1")


# --------------------------------------------------------------------------------------
# NMEA 0183

KNOT_MPS = 1852.0 / 3600.0  # [m/s per knot]


def _nmea_checksum_ok(line: str) -> bool | None:
    """True/False for a present checksum, None when the sentence has none."""
    star = line.rfind("*")
    if star < 0:
        return None
    body = line[1:star] if line[0] in "$!" else line[:star]
    given = line[star + 1 : star + 3]
    calc = functools.reduce(operator.xor, body.encode("latin-1"), 0)
    try:
        return int(given, 16) == calc
    except ValueError:
        return False


def _nmea_time_of_day(field: str) -> float:
    """``hhmmss[.ss]`` to seconds after midnight [s]."""
    if len(field) < 6 or not field[:6].isdigit():
        raise ValueError(f"time {field!r} is not hhmmss.ss")
    h, m, sec = int(field[0:2]), int(field[2:4]), float(field[4:])
    if h > 23 or m > 59 or not 0.0 <= sec < 61.0:
        raise ValueError(f"time {field!r} out of range")
    return h * 3600.0 + m * 60.0 + sec


def _nmea_degrees(field: str, hemisphere: str, deg_digits: int, allowed: str) -> float:
    """``(d)ddmm.mmmm`` plus hemisphere to signed decimal degrees [deg]."""
    if hemisphere not in allowed or len(hemisphere) != 1:
        raise ValueError(f"hemisphere {hemisphere!r} must be one of {tuple(allowed)}")
    dot = field.find(".")
    head = field if dot < 0 else field[:dot]
    # Degrees are the digits before the last two of the integer part (leading zeros of the
    # degrees are optional, as some loggers drop them).
    if not 3 <= len(head) <= deg_digits + 2 or not head.isdigit():
        raise ValueError(f"coordinate {field!r} is not {'d' * deg_digits}mm.mmmm")
    deg = int(head[:-2])
    minutes = float(field[len(head) - 2 :])
    if minutes >= 60.0:
        raise ValueError(f"coordinate {field!r} has minutes >= 60")
    value = deg + minutes / 60.0
    return -value if hemisphere in "SW" else value


def _nmea_date(field: str):
    """``ddmmyy`` to a date (years 2000-2099 for yy < 80, else 1900s)."""
    from datetime import date

    if len(field) != 6 or not field.isdigit():
        raise ValueError(f"date {field!r} is not ddmmyy")
    yy = int(field[4:6])
    return date(2000 + yy if yy < 80 else 1900 + yy, int(field[2:4]), int(field[0:2]))


def read_nmea(
    source,
    *,
    checksums: str = "ignore",
    duplicates: str = "drop",
    name: str | None = None,
) -> Trace:
    """Read GGA positions and RMC dates / speeds from an NMEA 0183 log (pynmea2).

    One sample per epoch (consecutive sentences sharing one UTC time of day; a second GGA
    or RMC with the same time is a repeated epoch, see ``duplicates``). Position, fix quality
    and altitude come from GGA; the date, speed and course over ground from RMC (its
    position only when an epoch has no GGA, as RMC positions are often rounded). Other
    sentence types are ignored. Epochs without a position (empty fields) are skipped.

    Times: an epoch takes the date of its RMC, else of the last RMC before it, else the
    first RMC date found; a time of day that falls back by more than 12 h from the previous
    epoch without a new date is a **midnight rollover** (one day added). Output times are
    seconds since the Unix epoch, UTC; a log with no RMC date at all is counted from
    midnight of its first (unknown) day.

    Parameters
    ----------
    source : str, os.PathLike, bytes or file-like
        The log (plain or gzip).
    checksums : {"ignore", "strict"}
        ``"ignore"`` reads sentences whatever their checksum (some receivers, such as the
        SPAN logs of the GSDC data, write wrong RMC checksums); ``"strict"`` raises on a
        wrong checksum.
    duplicates : {"drop", "error"}
        Epochs whose time repeats the previous one's: dropped or an error. A time that goes
        backwards by less than 12 h is an error.
    name : str or None
        Trace name; default the file name without extensions.

    Returns
    -------
    Trace
        ``time_s`` [s]; ``lat_deg``, ``lon_deg`` [deg]; ``elevation_m`` = GGA altitude field
        (above mean sea level when the receiver fills the geoid separation) [m], when every
        epoch has it; channels ``fix_quality`` (GGA quality, 0 = invalid, kept) [-], and,
        when every epoch has an RMC with them, ``speed_mps`` (speed over ground) [m/s] and
        ``course_deg`` (course over ground) [deg].

    Raises
    ------
    ValueError
        A GGA/RMC sentence that cannot be parsed or has a malformed time or coordinate (the
        message names the line), a non-NMEA line, a bad checksum under ``"strict"``.
    """
    import pynmea2

    if checksums not in ("ignore", "strict"):
        raise ValueError(f"checksums must be 'ignore' or 'strict', got {checksums!r}")
    _check_duplicates_arg(duplicates)
    label = _source_label(source)
    text = _read_source_text(source)

    # epochs in order of appearance, one dict each (time of day, date, position, RMC fields)
    epochs: list[dict] = []
    last = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line[0] not in "$!":
            raise ValueError(f"{label}: line {lineno}: not an NMEA sentence: {line[:40]!r}")
        if checksums == "strict" and _nmea_checksum_ok(line) is False:
            raise ValueError(f"{label}: line {lineno}: wrong checksum")
        kind = line[3:6] if len(line) >= 6 else ""
        if kind not in ("GGA", "RMC"):
            continue
        body = line[: line.rfind("*")] if "*" in line else line
        try:
            msg = pynmea2.parse(body)
        except (pynmea2.ParseError, ValueError, TypeError) as exc:
            raise ValueError(
                f"{label}: line {lineno}: cannot parse {kind} sentence ({exc})"
            ) from None
        data = msg.data  # fields by position (faster than pynmea2's attribute lookup)
        try:
            if kind == "GGA":
                # time, lat, N/S, lon, E/W, quality, satellites, HDOP, altitude, M, ...
                f_time, f_lat, f_ns, f_lon, f_ew = data[0:5]
                f_qual = data[5] if len(data) > 5 else ""
                f_alt = data[8] if len(data) > 8 else ""
            else:
                # time, status, lat, N/S, lon, E/W, speed (kn), course, date (ddmmyy), ...
                f_time, f_status, f_lat, f_ns, f_lon, f_ew = data[0:6]
                f_sog = data[6] if len(data) > 6 else ""
                f_cog = data[7] if len(data) > 7 else ""
                f_date = data[8] if len(data) > 8 else ""
        except ValueError:
            raise ValueError(
                f"{label}: line {lineno}: {kind} sentence has too few fields"
            ) from None
        if not f_time:
            continue  # no time: no usable epoch
        try:
            tod = _nmea_time_of_day(f_time)
            if f_lat and f_lon:
                lat = _nmea_degrees(f_lat, f_ns, 2, "NS")
                lon = _nmea_degrees(f_lon, f_ew, 3, "EW")
            else:
                lat = lon = None
        except ValueError as exc:
            raise ValueError(f"{label}: line {lineno}: malformed {kind} field ({exc})") from None
        # Sentences in a row with one time of day form an epoch; a second GGA (or RMC)
        # with the same time starts a repeated epoch, handled by ``duplicates``.
        if last is None or last["tod"] != tod or last["seen_" + kind]:
            last = {
                "tod": tod,
                "date": None,
                "lat": None,
                "lon": None,
                "alt": None,
                "qual": None,
                "sog": None,
                "cog": None,
                "line": lineno,
                "gga": False,
                "seen_GGA": False,
                "seen_RMC": False,
            }
            epochs.append(last)
        last["seen_" + kind] = True
        try:
            if kind == "GGA":
                if lat is not None:
                    last["lat"], last["lon"], last["gga"] = lat, lon, True
                last["alt"] = float(f_alt) if f_alt else None
                last["qual"] = int(f_qual) if f_qual else None
            else:
                if f_status == "V":
                    continue
                if lat is not None and not last["gga"]:
                    last["lat"], last["lon"] = lat, lon
                last["date"] = _nmea_date(f_date) if f_date else None
                last["sog"] = float(f_sog) if f_sog else None
                last["cog"] = float(f_cog) if f_cog else None
        except ValueError as exc:
            raise ValueError(f"{label}: line {lineno}: malformed {kind} field ({exc})") from None

    if not epochs:
        raise ValueError(f"{label}: no GGA or RMC sentence with a time")

    # Absolute times: date from RMC, midnight rollover unwrapped.
    from datetime import datetime, timezone

    first_date = next((e["date"] for e in epochs if e["date"] is not None), None)
    if first_date is not None:
        day0 = datetime(first_date.year, first_date.month, first_date.day, tzinfo=timezone.utc)
        base = day0.timestamp()
    else:
        base = 0.0
    day = 0  # days since base date
    prev_tod = None
    times = np.empty(len(epochs))
    for i, e in enumerate(epochs):
        if e["date"] is not None and first_date is not None:
            day = (e["date"] - first_date).days
        elif prev_tod is not None and e["tod"] < prev_tod - 43200.0:
            day += 1
        times[i] = base + day * 86400.0 + e["tod"]
        prev_tod = e["tod"]

    has_pos = np.array([e["lat"] is not None for e in epochs])
    idx = np.flatnonzero(has_pos)
    _require_samples(idx.size, label)
    sel = [epochs[i] for i in idx]
    t = times[idx]
    lat = np.array([e["lat"] for e in sel])
    lon = np.array([e["lon"] for e in sel])
    alt = None if any(e["alt"] is None for e in sel) else np.array([e["alt"] for e in sel])
    channels: dict[str, np.ndarray] = {}
    if all(e["qual"] is not None for e in sel):
        channels["fix_quality"] = np.array([e["qual"] for e in sel], dtype=float)
    if all(e["sog"] is not None for e in sel):
        channels["speed_mps"] = np.array([e["sog"] for e in sel]) * KNOT_MPS
    if all(e["cog"] is not None for e in sel):
        channels["course_deg"] = np.array([e["cog"] for e in sel])
    keep = _monotone_keep(t, [f"line {e['line']}" for e in sel], duplicates, label)
    if name is None:
        name = _stem(Path(label)) if label != "<input>" else ""
    return Trace(
        time_s=t[keep],
        lat_deg=lat[keep],
        lon_deg=lon[keep],
        elevation_m=None if alt is None else alt[keep],
        channels={k: v[keep] for k, v in channels.items()},
        name=name,
    )


# --------------------------------------------------------------------------------------
# dispatch

_FORMATS = ("csv", "gpx", "nmea")
_EXTENSIONS = {".csv": "csv", ".txt": "csv", ".gpx": "gpx", ".nmea": "nmea", ".nma": "nmea"}


def _sniff_format(data: bytes) -> str:
    head = data.lstrip()[:200]
    if head.startswith(b"<"):
        return "gpx"
    if head.startswith((b"$", b"!")):
        return "nmea"
    return "csv"


def read_trace(source, format: str | None = None, **kwargs) -> Trace:
    """Read a trace in any supported format.

    Parameters
    ----------
    source : str, os.PathLike, bytes or file-like
        The trace; gzip-compressed input is recognised by content.
    format : {"csv", "gpx", "nmea"} or None
        ``None``: from the file extension (``.csv``, ``.txt``, ``.gpx``, ``.nmea``, each
        optionally followed by ``.gz``), else from the content (``<`` starts GPX, ``$``
        starts NMEA, anything else is CSV).
    **kwargs
        Passed to :func:`read_csv_trace`, :func:`read_gpx` or :func:`read_nmea`
        (``columns=`` for CSV, ``duplicates=``, ``name=``, ``checksums=`` for NMEA).

    Returns
    -------
    Trace
    """
    label = _source_label(source)
    if format is not None:
        fmt = str(format).lower().lstrip(".")
        if fmt not in _FORMATS:
            raise ValueError(f"format must be one of {_FORMATS} or None, got {format!r}")
    else:
        fmt = None
        if label != "<input>":
            suffixes = [s.lower() for s in Path(label).suffixes]
            if suffixes and suffixes[-1] == ".gz":
                suffixes = suffixes[:-1]
            if suffixes:
                fmt = _EXTENSIONS.get(suffixes[-1])
    data = _read_source_bytes(source)
    if fmt is None:
        fmt = _sniff_format(data)
    reader = {"csv": read_csv_trace, "gpx": read_gpx, "nmea": read_nmea}[fmt]
    if isinstance(source, (str, os.PathLike)):
        return reader(source, **kwargs)
    if "name" not in kwargs and label != "<input>" and fmt != "gpx":
        kwargs["name"] = _stem(Path(label))
    return reader(data, **kwargs)
