"""Readers: the MOTIVES data set's files and generic CSV / GPX / NMEA traces, all to `Trace`.

Every reader returns :class:`energy_model.trace.Trace` (times in seconds, strictly increasing;
positions in degrees) or, for dynamometer tests, :class:`LabTest`.

Sources
-------
A ``source`` argument may be a path (``str`` or ``os.PathLike``), raw ``bytes``, or a text
or binary file-like object (an uploaded file). Gzip-compressed input is recognised by its
magic bytes, whatever the file name.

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
import gzip
import io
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


def _numeric_table(text: str, required: tuple[str, ...], label: str) -> dict[str, np.ndarray]:
    """Parse a headed numeric CSV into float columns; errors name the column and line."""
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise ValueError(f"{label}: empty file (no header row)") from None
    missing = [c for c in required if c not in header]
    if missing:
        raise ValueError(f"{label}: missing column(s) {missing}; header is {header}")
    rows = [r for r in reader if r]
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
    reader = csv.DictReader(io.StringIO(_read_source_text(path)))
    if reader.fieldnames is None or "id" not in reader.fieldnames:
        raise ValueError(f"{label}: manifest has no 'id' column")
    out: dict[str, dict] = {}
    for lineno, row in enumerate(reader, start=2):
        if None in row:
            raise ValueError(f"{label}: line {lineno} has more fields than the header")
        rec = {
            k: ((v or None) if k in _MANIFEST_TEXT else _manifest_value(v)) for k, v in row.items()
        }
        rid = rec["id"]
        if not rid:
            raise ValueError(f"{label}: line {lineno}: empty 'id'")
        if rid in out:
            raise ValueError(f"{label}: line {lineno}: duplicate id {rid!r}")
        out[rid] = rec
    return out
