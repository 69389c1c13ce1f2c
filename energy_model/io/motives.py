"""Readers of the MOTIVES data set: road trips, dynamometer tests and the manifest.

Road trips (``trips/NNN.csv.gz``) become :class:`energy_model.trace.Trace` (``t_s`` from 0),
dynamometer tests (``lab/<set>__<name>.csv.gz``, no GNSS) :class:`LabTest`; sources as in
:mod:`energy_model.io.source` (paths, bytes, file objects, gzip by content).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..trace import Trace
from .source import csv_rows, file_stem, read_source_text, source_label

__all__ = [
    "LabTest",
    "read_motives_trip",
    "read_motives_lab",
    "read_motives_manifest",
    "read_lab_tests",
    "list_motives_trips",
    "list_motives_lab",
]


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


def _numeric_table(text: str, required: tuple[str, ...], label: str) -> dict[str, np.ndarray]:
    """Parse a headed numeric CSV into float columns; errors name the column and line."""
    all_rows = csv_rows(text, label)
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
    Positions lag CAN speed by about 0.13 s; no correction is applied here.
    """
    label = source_label(path)
    table = _numeric_table(read_source_text(path), _TRIP_COLUMNS, label)
    name = file_stem(Path(label)) if label != "<input>" else ""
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
    label = source_label(path)
    table = _numeric_table(read_source_text(path), _LAB_COLUMNS, label)
    t = table["t_s"]
    if t.size > 1 and np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise ValueError(f"{label}: column 't_s' not strictly increasing at line {i + 3}")
    name = file_stem(Path(label)) if label != "<input>" else ""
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
        out.setdefault(file_stem(f), f)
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
        out.setdefault(file_stem(f), f)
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
    label = source_label(path)
    all_rows = csv_rows(read_source_text(path), label)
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


def read_lab_tests(data_dir) -> list[LabTest]:
    """The dynamometer tests of a MOTIVES folder, without the high-SOC starts the source skips.

    Parameters
    ----------
    data_dir : str or os.PathLike
        The ``motives`` folder (holding ``lab/`` and ``manifest.csv``) or the ``lab`` folder.

    Returns
    -------
    list of LabTest
        In lab-id order; the tests whose manifest row has ``high_soc_skipped_in_source = 1``
        are left out. Empty when the folder has no ``lab`` folder.
    """
    try:
        files = list_motives_lab(data_dir)
    except ValueError:
        return []
    skip = set()
    manifest = Path(data_dir) / "manifest.csv"
    if manifest.exists():
        for rid, row in read_motives_manifest(manifest).items():
            if row.get("kind") == "lab" and row.get("high_soc_skipped_in_source") == 1:
                skip.add(rid)
    return [read_motives_lab(p) for rid, p in files.items() if rid not in skip]
