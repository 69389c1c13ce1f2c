"""GPX track points (gpxpy): reader and writer of GPX 1.1 tracks.

Sources as in :mod:`energy_model.io.source`; repeated and backward times handled by
:func:`energy_model.io.source.monotone_keep`.
"""

from __future__ import annotations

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

__all__ = ["read_gpx", "write_gpx"]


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

    check_duplicates(duplicates)
    label = source_label(source)
    text = read_source_text(source)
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
    require_samples(len(t), label)
    t_arr = np.asarray(t, dtype=float)
    lat_arr = np.asarray(lat, dtype=float)
    lon_arr = np.asarray(lon, dtype=float)
    for what, arr, lim in (("lat", lat_arr, 90.0), ("lon", lon_arr, 180.0)):
        bad = ~np.isfinite(arr) | (np.abs(arr) > lim)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{label}: {where[i]}: {what}={float(arr[i])!r} invalid")
    z_arr = None if any(v is None for v in z) else np.asarray(z, dtype=float)
    keep = monotone_keep(t_arr, where, duplicates, label)
    if name is None:
        if doc.tracks and doc.tracks[0].name:
            name = doc.tracks[0].name
        else:
            name = file_stem(Path(label)) if label != "<input>" else ""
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
