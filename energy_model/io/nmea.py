"""NMEA 0183 logs (pynmea2): GGA positions, RMC dates, speeds and courses over ground.

Sources as in :mod:`energy_model.io.source`; repeated and backward times handled by
:func:`energy_model.io.source.monotone_keep` (the midnight rollover is unwrapped first).
"""

from __future__ import annotations

import functools
import operator
from pathlib import Path

import numpy as np

from ..trace import Trace
from .source import (
    check_duplicates,
    file_stem,
    monotone_keep,
    read_source_text,
    require_samples,
    source_label,
)

__all__ = ["KNOT_MPS", "read_nmea"]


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
    check_duplicates(duplicates)
    label = source_label(source)
    text = read_source_text(source)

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
    require_samples(idx.size, label)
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
    keep = monotone_keep(t, [f"line {e['line']}" for e in sel], duplicates, label)
    if name is None:
        name = file_stem(Path(label)) if label != "<input>" else ""
    return Trace(
        time_s=t[keep],
        lat_deg=lat[keep],
        lon_deg=lon[keep],
        elevation_m=None if alt is None else alt[keep],
        channels={k: v[keep] for k, v in channels.items()},
        name=name,
    )
