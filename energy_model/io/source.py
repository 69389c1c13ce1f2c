"""Sources of the readers (paths, bytes, file objects, gzip) and their shared checks.

Sources
-------
A ``source`` argument may be a path (``str`` or ``os.PathLike``), raw ``bytes``, or a text
or binary file-like object (an uploaded file). Gzip-compressed input is recognised by its
magic bytes, whatever the file name. A ``str`` is always a path: pass document text as
``bytes`` or ``io.StringIO``.

Repeated samples
----------------
``Trace`` requires strictly increasing times. The generic readers (CSV, GPX, NMEA) handle
repeats explicitly, the same way everywhere (:func:`monotone_keep`):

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
import gzip
import io
import os
from pathlib import Path

import numpy as np

__all__ = [
    "DUPLICATE_POLICIES",
    "source_label",
    "read_source_bytes",
    "read_source_text",
    "file_stem",
    "csv_rows",
    "check_duplicates",
    "monotone_keep",
    "require_samples",
]


def source_label(source) -> str:
    """Name of a source for messages and default trace names.

    Parameters
    ----------
    source : str, os.PathLike, bytes or file-like
        A path, raw bytes, or a file-like object.

    Returns
    -------
    str
        The path, the file object's ``name``, or ``"<input>"`` for anonymous input.
    """
    if isinstance(source, (str, os.PathLike)):
        return str(source)
    name = getattr(source, "name", None)
    if isinstance(name, str):
        return name
    return "<input>"


def read_source_bytes(source) -> bytes:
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
            raise ValueError(f"source {source_label(source)!r}: corrupt gzip data ({exc})") from exc
    return data


def read_source_text(source) -> str:
    """Text of a source (:func:`read_source_bytes`): UTF-8 without a byte-order mark, else
    Latin-1."""
    data = read_source_bytes(source)
    if data[:3] == b"\xef\xbb\xbf":
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def file_stem(path: Path) -> str:
    """File name without its trace extensions (``.gz``, ``.csv``, ``.gpx``, ``.nmea``,
    ``.txt``): ``"001.csv.gz"`` -> ``"001"``."""
    name = path.name
    for suffix in (".gz", ".csv", ".gpx", ".nmea", ".txt"):
        if name.lower().endswith(suffix):
            name = name[: -len(suffix)]
    return name


def csv_rows(text: str, label: str, delimiter: str = ",") -> list[tuple[int, list[str]]]:
    """All rows of a CSV text with their line numbers; malformed CSV is a ValueError."""
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    out = []
    try:
        for row in reader:
            out.append((reader.line_num, row))
    except csv.Error as exc:
        raise ValueError(f"{label}: line {reader.line_num + 1}: malformed CSV ({exc})") from None
    return out


#: Handling of a time equal to the previous kept sample's (readers' ``duplicates``).
DUPLICATE_POLICIES = ("drop", "error")


def check_duplicates(duplicates: str) -> str:
    """The ``duplicates`` argument of a reader, checked against :data:`DUPLICATE_POLICIES`."""
    if duplicates not in DUPLICATE_POLICIES:
        raise ValueError(f"duplicates must be one of {DUPLICATE_POLICIES}, got {duplicates!r}")
    return duplicates


def monotone_keep(time_s: np.ndarray, where: list[str], duplicates: str, label: str) -> np.ndarray:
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


def require_samples(n: int, label: str) -> None:
    """ValueError naming the source when a reader found no sample with a time and a
    position."""
    if n == 0:
        raise ValueError(f"{label}: no samples with a time and a position")
