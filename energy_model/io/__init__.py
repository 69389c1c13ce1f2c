"""Readers and writers of traces, one module per format, all to :class:`energy_model.trace.Trace`.

Modules
-------
* :mod:`energy_model.io.source`: sources (path, bytes, file object, gzip by content) and
  the handling of repeated times shared by the readers;
* :mod:`energy_model.io.csv_trace`: CSV traces (:class:`CsvColumns`, :func:`read_csv_trace`,
  :func:`write_csv_trace`);
* :mod:`energy_model.io.gpx`: GPX tracks (:func:`read_gpx`, :func:`write_gpx`);
* :mod:`energy_model.io.nmea`: NMEA 0183 logs (:func:`read_nmea`);
* :mod:`energy_model.io.motives`: the MOTIVES data set (road trips, dynamometer tests as
  :class:`energy_model.io.motives.LabTest`, the manifest).

:func:`read_trace` reads any of CSV, GPX and NMEA, by file extension or content.

Times
-----
MOTIVES files: ``t_s`` from 0. CSV: as the column mapping says (seconds as written, or
ISO-8601 / epoch converted to Unix seconds). GPX and NMEA: Unix seconds, UTC (an NMEA log
without any RMC date counts from midnight of its first day). Absolute Unix times near
``1.6e9`` s keep a resolution of about 0.2 us in float64.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..trace import Trace
from .csv_trace import CsvColumns, read_csv_trace, write_csv_trace
from .gpx import read_gpx, write_gpx
from .nmea import read_nmea
from .source import file_stem, read_source_bytes, source_label

__all__ = [
    "CsvColumns",
    "read_csv_trace",
    "write_csv_trace",
    "read_gpx",
    "write_gpx",
    "read_nmea",
    "read_trace",
    "TRACE_FORMATS",
]

TRACE_FORMATS = ("csv", "gpx", "nmea")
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
    label = source_label(source)
    if format is not None:
        fmt = str(format).lower().lstrip(".")
        if fmt not in TRACE_FORMATS:
            raise ValueError(f"format must be one of {TRACE_FORMATS} or None, got {format!r}")
    else:
        fmt = None
        if label != "<input>":
            suffixes = [s.lower() for s in Path(label).suffixes]
            if suffixes and suffixes[-1] == ".gz":
                suffixes = suffixes[:-1]
            if suffixes:
                fmt = _EXTENSIONS.get(suffixes[-1])
    data = read_source_bytes(source)
    if fmt is None:
        fmt = _sniff_format(data)
    reader = {"csv": read_csv_trace, "gpx": read_gpx, "nmea": read_nmea}[fmt]
    if isinstance(source, (str, os.PathLike)):
        return reader(source, **kwargs)
    if "name" not in kwargs and label != "<input>" and fmt != "gpx":
        kwargs["name"] = file_stem(Path(label))
    return reader(data, **kwargs)
