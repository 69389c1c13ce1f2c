"""Trip energy for a whole fleet: traces split into trips at gaps, one table row per trip.

A fleet's logs are either trace files (CSV, GPX, NMEA, gzip too; one vehicle per file, the
vehicle id is the file's stem) or a Parquet dataset with the columns ``vehicle_id, time_s,
lat_deg, lon_deg[, elevation_m, speed_mps]`` (one vehicle's rows may be spread over many
files and row groups). :func:`trace_sources` lists the units of work, one per file or per
``vehicle_id``; :func:`source_trips` reads one unit and splits it into trips wherever the
logger was off for longer than ``gap_s`` (:func:`split_trips`); :func:`estimate_source` gives
each trip's energy with :func:`energy_model.trip_energy.estimate_trip_energy` (the GNSS
kinematics, Eq. 3.37, and the battery power of :func:`energy_model.power.battery_power`).

:func:`estimate_trips` runs the units in this process or, given a
:class:`distributed.Client`, as one task each on a Dask cluster; the rows come back in the
order of the units whatever the order the tasks finish in, and a task the scheduler reruns
(its worker died) gives its rows once. A file that cannot be read or a trip that cannot be
estimated is a row with its ``error`` and empty numbers; it never fails the batch.
"""

from __future__ import annotations

import glob as globlib
import math
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .trace import Trace

__all__ = [
    "TRIP_COLUMNS",
    "TRACE_SUFFIXES",
    "TraceSource",
    "trace_sources",
    "read_source",
    "split_trips",
    "source_trips",
    "estimate_source",
    "estimate_trips",
    "run_ordered",
    "write_table",
    "read_table",
]

#: Columns of the trip table, in order (units in the names; ``Q`` and ``q_rule`` as in
#: :class:`energy_model.trip_energy.TripEstimate`; ``error`` empty for a good trip).
TRIP_COLUMNS = [
    "vehicle_id",
    "file",
    "trip",
    "start_time_s",
    "end_time_s",
    "n_samples",
    "duration_s",
    "distance_m",
    "energy_wh",
    "average_power_w",
    "Q",
    "q_rule",
    "error",
]

TRACE_SUFFIXES = (".csv", ".txt", ".gpx", ".nmea", ".nma")
PARQUET_COLUMNS = ("vehicle_id", "time_s", "lat_deg", "lon_deg")


@dataclass(frozen=True)
class TraceSource:
    """One unit of work: a trace file, or one vehicle of a Parquet dataset.

    Parameters
    ----------
    kind : str
        ``"file"`` or ``"parquet"``.
    path : str
        The file, or the dataset (a Parquet file or a folder of them).
    vehicle_id : str
        The vehicle: the file's stem, or the dataset's ``vehicle_id`` value.
    files : tuple of str
        For a Parquet dataset, the files that hold this vehicle's rows (found by
        :func:`trace_sources`), so that a task reads those and not the whole dataset; empty:
        every file of ``path``.
    """

    kind: str
    path: str
    vehicle_id: str
    files: tuple[str, ...] = ()


def _is_trace_file(path: Path) -> bool:
    name = path.name.lower()
    if name.endswith(".gz"):
        name = name[:-3]
    return name.endswith(TRACE_SUFFIXES)


def _parquet_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path] if path.suffix.lower() == ".parquet" else []
    return sorted(p for p in path.rglob("*.parquet") if p.is_file())


def _file_stem(path: Path) -> str:
    from .io.source import file_stem

    return file_stem(path)


def trace_sources(traces) -> list[TraceSource]:
    """The units of work of a fleet's logs, in a stable order.

    Parameters
    ----------
    traces : str, os.PathLike or iterable of them
        A folder (its trace files, recursively; or, if it holds ``.parquet`` files, a Parquet
        dataset), a glob pattern, a Parquet file, a trace file, or a list of these.

    Returns
    -------
    list of TraceSource
        Trace files sorted by path; a Parquet dataset as one unit per ``vehicle_id`` (sorted).

    Raises
    ------
    ValueError
        Nothing matches, or a Parquet dataset lacks one of ``vehicle_id, time_s, lat_deg,
        lon_deg``.
    """
    items = [traces] if isinstance(traces, (str, os.PathLike)) else list(traces)
    out: list[TraceSource] = []
    for item in items:
        text = os.fspath(item)
        path = Path(text)
        if path.is_dir() or (path.is_file() and path.suffix.lower() == ".parquet"):
            parquet = _parquet_files(path)
            if parquet:
                out.extend(
                    TraceSource("parquet", text, v, files)
                    for v, files in _parquet_vehicle_files(text).items()
                )
                continue
            files = sorted(p for p in path.rglob("*") if p.is_file() and _is_trace_file(p))
        elif path.is_file():
            files = [path]
        else:
            files = sorted(Path(p) for p in globlib.glob(text, recursive=True))
            files = [p for p in files if p.is_file()]
        out.extend(TraceSource("file", str(p), _file_stem(p)) for p in files)
    if not out:
        raise ValueError(f"TRACES: no trace files or Parquet dataset found at {traces!s}")
    return out


def _dataset(path: str, files: tuple[str, ...] = ()):
    import pyarrow.dataset as ds

    dataset = ds.dataset(list(files) if files else path, format="parquet")
    missing = [c for c in PARQUET_COLUMNS if c not in dataset.schema.names]
    if missing:
        raise ValueError(
            f"{path}: Parquet dataset lacks column(s) {', '.join(missing)} "
            f"(needs {', '.join(PARQUET_COLUMNS)}[, elevation_m, speed_mps])"
        )
    return dataset


def _parquet_vehicle_files(path: str) -> dict[str, tuple[str, ...]]:
    """``vehicle_id -> files holding its rows`` (in the dataset's order), sorted by id."""
    import pyarrow.compute as pc

    found: dict[str, list[str]] = {}
    for fragment in _dataset(path).get_fragments():
        ids = pc.unique(fragment.to_table(columns=["vehicle_id"])["vehicle_id"])
        for v in ids.to_pylist():
            if v is not None:
                found.setdefault(str(v), []).append(fragment.path)
    return {v: tuple(found[v]) for v in sorted(found)}


def _read_parquet_vehicle(path: str, vehicle_id: str, files: tuple[str, ...] = ()) -> Trace:
    import pyarrow.dataset as ds

    dataset = _dataset(path, files)
    names = dataset.schema.names
    columns = list(PARQUET_COLUMNS[1:]) + [c for c in ("elevation_m", "speed_mps") if c in names]
    # one thread: the parallelism of a fleet is across its units of work
    table = dataset.to_table(
        columns=columns,
        filter=ds.field("vehicle_id").cast("string") == str(vehicle_id),
        use_threads=False,
    )
    arrays = {c: table[c].to_numpy(zero_copy_only=False).astype(float) for c in columns}
    for c, a in arrays.items():
        if not np.all(np.isfinite(a)):
            raise ValueError(
                f"vehicle_id {vehicle_id}: column {c} has missing or non-finite values"
            )
    order = np.argsort(arrays["time_s"], kind="stable")
    t = arrays["time_s"][order]
    keep = np.r_[True, np.diff(t) > 0]  # repeated times: the first row is kept
    sel = order[keep]
    channels = {"speed_mps": arrays["speed_mps"][sel]} if "speed_mps" in arrays else {}
    return Trace(
        time_s=arrays["time_s"][sel],
        lat_deg=arrays["lat_deg"][sel],
        lon_deg=arrays["lon_deg"][sel],
        elevation_m=arrays["elevation_m"][sel] if "elevation_m" in arrays else None,
        channels=channels,
        name=str(vehicle_id),
    )


def read_source(source: TraceSource) -> Trace:
    """The whole trace of one unit of work (a file through :func:`energy_model.io.read_trace`)."""
    if source.kind == "parquet":
        return _read_parquet_vehicle(source.path, source.vehicle_id, source.files)
    from .io import read_trace

    return read_trace(source.path)


def split_trips(trace: Trace, gap_s: float = 60.0) -> list[Trace]:
    """Split a trace into trips wherever consecutive samples are more than ``gap_s`` apart.

    Parameters
    ----------
    trace : Trace
        A day's log of one vehicle.
    gap_s : float
        Largest time step inside a trip [s] (> 0).

    Returns
    -------
    list of Trace
        The trips in time order, named ``<trace name>#<k>`` (``k`` from 0); the channels are
        split alike.
    """
    gap = float(gap_s)
    if not math.isfinite(gap) or gap <= 0:
        raise ValueError(f"gap_s must be positive [s], got {gap_s!r}")
    t = trace.time_s
    if t.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(t) > gap) + 1
    bounds = np.r_[0, cuts, t.size]
    trips = []
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        sl = slice(int(a), int(b))
        trips.append(
            Trace(
                time_s=t[sl],
                lat_deg=trace.lat_deg[sl],
                lon_deg=trace.lon_deg[sl],
                elevation_m=None if trace.elevation_m is None else trace.elevation_m[sl],
                channels={c: v[sl] for c, v in trace.channels.items()},
                name=f"{trace.name}#{k}",
            )
        )
    return trips


def source_trips(source: TraceSource, gap_s: float = 60.0) -> list[Trace]:
    """The trips of one unit of work (:func:`read_source`, then :func:`split_trips`)."""
    return split_trips(read_source(source), gap_s)


def _row(source: TraceSource, trip: int | None, **values) -> dict:
    row = dict.fromkeys(TRIP_COLUMNS)
    row.update(vehicle_id=source.vehicle_id, file=source.path, trip=trip, error="")
    row.update(values)
    return row


def _error_text(exc: BaseException) -> str:
    msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
    return f"{type(exc).__name__}: {msg}"


def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


def estimate_source(
    source: TraceSource,
    vehicle=None,
    vehicles: Mapping | None = None,
    *,
    gap_s: float = 60.0,
    min_samples: int = 30,
    options: Mapping | None = None,
) -> list[dict]:
    """Rows of :data:`TRIP_COLUMNS` for every trip of one unit of work; never raises for bad
    data (the row's ``error`` says what was wrong).

    Parameters
    ----------
    source : TraceSource
    vehicle : Vehicle or dict, optional
        The vehicle of every ``vehicle_id`` not in ``vehicles``.
    vehicles : mapping of str to Vehicle or dict, optional
        A vehicle per ``vehicle_id``.
    gap_s : float
        Split at time steps longer than this [s].
    min_samples : int
        Shorter trips are reported with an error instead of an estimate [-].
    options : mapping, optional
        Keyword arguments of :func:`energy_model.trip_energy.estimate_trip_energy`
        (``method``, ``terrain``, ``payload_kg``, ``Q``, ...).

    Returns
    -------
    list of dict
        One row per trip in time order, or one error row for the whole unit.
    """
    from .trip_energy import estimate_trip_energy
    from .vehicle import parse_vehicle

    opts = dict(options or {})
    try:
        chosen = (vehicles or {}).get(source.vehicle_id, vehicle)
        if chosen is None:
            raise ValueError(f"no vehicle for vehicle_id {source.vehicle_id!r}")
        model = parse_vehicle(chosen)
        trips = source_trips(source, gap_s)
    except Exception as exc:  # a bad file is a row, never a failed batch
        return [_row(source, None, error=_error_text(exc))]
    rows = []
    for k, trip in enumerate(trips):
        n = len(trip)
        base = {
            "start_time_s": float(trip.time_s[0]),
            "end_time_s": float(trip.time_s[-1]),
            "n_samples": n,
        }
        if n < max(int(min_samples), 4):
            rows.append(
                _row(source, k, **base, error=f"trip of {n} samples; at least {min_samples} needed")
            )
            continue
        try:
            est = estimate_trip_energy(trip, model, **opts)
            values = {
                "duration_s": float(est.duration_s),
                "distance_m": float(est.distance_m),
                "energy_wh": float(est.energy_wh),
                "average_power_w": float(est.average_power_w),
                "Q": int(est.Q),
                "q_rule": str(est.q_rule),
            }
            bad = [c for c, v in values.items() if isinstance(v, float) and not math.isfinite(v)]
            if bad:
                raise ValueError(f"non-finite {', '.join(bad)}")
            rows.append(_row(source, k, **base, **values))
        except Exception as exc:  # one bad trip is reported in its row
            rows.append(_row(source, k, **base, error=_error_text(exc)))
    return rows


def estimate_trips(
    traces,
    vehicle=None,
    *,
    vehicles: Mapping | None = None,
    client=None,
    gap_s: float = 60.0,
    min_samples: int = 30,
    options: Mapping | None = None,
    on_done: Callable[[int, int], None] | None = None,
) -> list[dict]:
    """Energy of every trip of a fleet's logs, in this process or on a Dask cluster.

    Parameters
    ----------
    traces : str, os.PathLike, iterable of them, or list of TraceSource
        What :func:`trace_sources` accepts (folder, glob, files, Parquet dataset).
    vehicle : Vehicle or dict, optional
        Vehicle of every ``vehicle_id`` not in ``vehicles`` (one of the two is needed).
    vehicles : mapping of str to Vehicle or dict, optional
        A vehicle per ``vehicle_id`` (file stem or the dataset's column).
    client : distributed.Client, optional
        Run one task per unit on this cluster; None: serially in this process.
    gap_s, min_samples, options
        As in :func:`estimate_source`.
    on_done : callable, optional
        Called as ``on_done(done, total)`` whenever a unit finishes (a progress bar).

    Returns
    -------
    list of dict
        Rows of :data:`TRIP_COLUMNS`, ordered by unit (file path or ``vehicle_id``), then by
        trip; each trip exactly once.
    """
    if vehicle is None and not vehicles:
        raise ValueError("vehicle: give a vehicle, or a vehicle per vehicle_id (vehicles)")
    from .vehicle import parse_vehicle

    vehicle = None if vehicle is None else parse_vehicle(vehicle)
    vehicles = {str(k): parse_vehicle(v, f"vehicles.{k}") for k, v in (vehicles or {}).items()}
    sources = _as_sources(traces)
    kwargs = {"gap_s": gap_s, "min_samples": min_samples, "options": dict(options or {})}
    total = len(sources)
    if client is None:
        parts = []
        for i, src in enumerate(sources):
            parts.append(estimate_source(src, vehicle, vehicles, **kwargs))
            if on_done is not None:
                on_done(i + 1, total)
    else:
        parts = run_ordered(
            client, estimate_source, sources, on_done=on_done,
            vehicle=vehicle, vehicles=vehicles, **kwargs,
        )  # fmt: skip
    return [row for part in parts for row in part]


def _as_sources(traces) -> list[TraceSource]:
    if (
        isinstance(traces, (list, tuple))
        and traces
        and all(isinstance(s, TraceSource) for s in traces)
    ):
        return list(traces)
    return trace_sources(traces)


def run_ordered(client, func, items: Iterable, *, on_done=None, **kwargs) -> list:
    """``[func(item, **kwargs) for item in items]`` as one Dask task per item, in input order.

    The keyword arguments are scattered to every worker once (broadcast) when they are large;
    results are gathered by task, so a task the scheduler reruns after a worker died gives its
    result once, in its own place.
    """
    from distributed import as_completed

    items = list(items)
    futures = client.map(func, items, pure=False, **kwargs)
    index = {f.key: i for i, f in enumerate(futures)}
    results: list = [None] * len(futures)
    done = 0
    for fut in as_completed(futures):
        results[index[fut.key]] = fut.result()
        done += 1
        if on_done is not None:
            on_done(done, len(futures))
    return results


def write_table(rows: list[dict], path, columns: list[str] | None = None) -> Path:
    """Write rows as Parquet (``.parquet``) or CSV (any other suffix); returns the path.

    Missing numbers are nulls in Parquet and empty fields in CSV.
    """
    import pyarrow as pa

    path = Path(path)
    cols = list(columns or TRIP_COLUMNS)
    data = {c: [r.get(c) for r in rows] for c in cols}
    table = pa.table(data) if rows else pa.table({c: pa.array([], pa.string()) for c in cols})
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        pq.write_table(table, path)
    else:
        import pyarrow.csv as pcsv

        pcsv.write_csv(table, path)
    return path


def read_table(path) -> list[dict]:
    """Rows of a table written by :func:`write_table` (Parquet or CSV)."""
    path = Path(path)
    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pylist()
    import pyarrow.csv as pcsv

    return pcsv.read_csv(path).to_pylist()
