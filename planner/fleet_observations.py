"""Per-edge consumption learned from a whole fleet's traversals, partitions merged exactly.

Each unit of a fleet's logs (a trace file, or one vehicle of a Parquet dataset; see
:mod:`energy_model.fleet`) is split into trips at gaps, and every trip is map-matched and
integrated into per-edge traversal energies by
:func:`planner.observations.observations_from_trace`. A partition's statistics per key
``(source, target, payload_class)`` are the count ``n``, the mean and ``M2`` (the sum of
squared deviations from the mean), computed from the partition's own values in two passes.
Partitions are merged by the pairwise update of Chan, Golub and LeVeque (1979):

    n = n_a + n_b,   d = mean_b - mean_a,
    mean = mean_a + d n_b / n,   M2 = M2_a + M2_b + d^2 n_a n_b / n,

which gives the count, mean and sample variance of all the values together (up to rounding)
whatever the partitioning. The result is the record format of
:meth:`planner.observations.ObservationStore.to_records` (``source``, ``target``,
``payload_class``, ``payload_bin_kg``, ``count``, ``mean_energy_wh``, ``m2_wh2``): the
planner loads it with :func:`load_observations` (an ``ObservationStore`` for
``planner.plan(..., observations=...)``), and ``POST /v1/networks/{id}/observations`` merges
it into a stored network's observations with :func:`merge_records` (body
``{"records": [...], ...}``).

:func:`observe_fleet` runs one task per unit on a Dask cluster when given a client, with the
network broadcast to every worker once; partitions are merged in the order of the units, so
the result does not depend on which worker finished first.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import numpy as np

__all__ = [
    "RECORD_COLUMNS",
    "chan_merge",
    "partition_statistics",
    "merge_statistics",
    "statistics_from_records",
    "to_records",
    "merge_records",
    "observe_source",
    "observe_fleet",
    "write_observations",
    "read_observation_records",
    "load_observations",
]

RECORD_COLUMNS = [
    "source",
    "target",
    "payload_class",
    "payload_bin_kg",
    "count",
    "mean_energy_wh",
    "m2_wh2",
]

Key = tuple  # (source, target, payload_class)


def chan_merge(a: tuple, b: tuple) -> tuple:
    """Merge two ``(n, mean, M2)`` summaries (Chan et al.'s pairwise update)."""
    n_a, mean_a, m2_a = a
    n_b, mean_b, m2_b = b
    if n_a == 0:
        return (int(n_b), float(mean_b), float(m2_b))
    if n_b == 0:
        return (int(n_a), float(mean_a), float(m2_a))
    n = n_a + n_b
    d = mean_b - mean_a
    return (int(n), float(mean_a + d * n_b / n), float(m2_a + m2_b + d * d * n_a * n_b / n))


def _payload_class(payload_kg: float, payload_bin_kg: float) -> int:
    return int(math.floor(float(payload_kg) / payload_bin_kg))


def _check_bin(payload_bin_kg) -> float:
    w = float(payload_bin_kg)
    if not math.isfinite(w) or w <= 0:
        raise ValueError(f"payload_bin_kg must be positive [kg], got {payload_bin_kg!r}")
    return w


def partition_statistics(observations: Iterable[dict], payload_bin_kg: float = 250.0) -> dict:
    """``{(source, target, payload_class): (n, mean, M2)}`` of one partition's traversals.

    Parameters
    ----------
    observations : iterable of dict
        ``source``, ``target``, ``energy_wh`` [Wh] and ``payload_kg`` [kg] per traversal (what
        :func:`planner.observations.observations_from_trace` returns).
    payload_bin_kg : float
        Width of the payload classes [kg], as in ``ObservationStore``.
    """
    width = _check_bin(payload_bin_kg)
    values: dict[Key, list[float]] = {}
    for i, ob in enumerate(observations):
        try:
            key = (str(ob["source"]), str(ob["target"]),
                   _payload_class(ob.get("payload_kg", 0.0), width))  # fmt: skip
            x = float(ob["energy_wh"])
        except KeyError as exc:
            raise ValueError(f"observations[{i}]: missing field {exc.args[0]!r}") from None
        if not math.isfinite(x):
            raise ValueError(f"observations[{i}].energy_wh must be finite, got {x!r}")
        values.setdefault(key, []).append(x)
    out = {}
    for key, xs in values.items():
        arr = np.asarray(xs, dtype=float)
        mean = float(arr.mean())
        out[key] = (int(arr.size), mean, float(np.sum((arr - mean) ** 2)))
    return out


def merge_statistics(parts: Iterable[Mapping]) -> dict:
    """Merge partition statistics in the given order (:func:`chan_merge` per key)."""
    out: dict[Key, tuple] = {}
    for part in parts:
        for key, st in part.items():
            out[key] = chan_merge(out[key], st) if key in out else tuple(st)
    return out


def to_records(stats: Mapping, payload_bin_kg: float = 250.0) -> list[dict]:
    """Statistics as ``ObservationStore.to_records`` records (sorted by key)."""
    width = _check_bin(payload_bin_kg)
    return [
        {
            "source": s,
            "target": t,
            "payload_class": int(c),
            "payload_bin_kg": width,
            "count": int(n),
            "mean_energy_wh": float(mean),
            "m2_wh2": float(max(m2, 0.0)),
        }
        for (s, t, c), (n, mean, m2) in sorted(stats.items())
    ]


def statistics_from_records(records: Iterable[dict]) -> tuple[dict, float | None]:
    """``(stats, payload_bin_kg)`` of records (checked as ``ObservationStore.from_records``)."""
    from .observations import ObservationStore

    records = list(records)
    store = ObservationStore.from_records(records)
    stats = {}
    for r in store.to_records():
        key = (r["source"], r["target"], r["payload_class"])
        stats[key] = (r["count"], r["mean_energy_wh"], r["m2_wh2"])
    return stats, (store.payload_bin_kg if records else None)


def merge_records(current: Iterable[dict], new: Iterable[dict]) -> list[dict]:
    """Records of ``current`` and ``new`` merged exactly (both with one ``payload_bin_kg``).

    Raises
    ------
    ValueError
        A malformed record (``records[i]: ...``) or two class widths.
    """
    a, wa = statistics_from_records(current)
    try:
        b, wb = statistics_from_records(new)
    except ValueError as exc:
        raise ValueError(f"records: {exc}") from None
    if wa is not None and wb is not None and wa != wb:
        raise ValueError(
            f"records: payload_bin_kg {wb:g} differs from the stored observations' {wa:g}"
        )
    width = wb if wb is not None else (wa if wa is not None else 250.0)
    return to_records(merge_statistics([a, b]), width)


def observe_source(
    source,
    network,
    vehicle=None,
    vehicles: Mapping | None = None,
    *,
    payload_kg: float = 0.0,
    payload_bin_kg: float = 250.0,
    gap_s: float = 60.0,
    min_samples: int = 30,
    options: Mapping | None = None,
) -> dict:
    """Statistics of one unit of work (never raises for bad data).

    Parameters
    ----------
    source : energy_model.fleet.TraceSource
    network : Network
        The loaded network (geodetic node positions).
    vehicle, vehicles
        The vehicle of every ``vehicle_id``, or one per ``vehicle_id``.
    payload_kg : float
        Payload during the drives [kg].
    payload_bin_kg : float
        Width of the payload classes [kg].
    gap_s, min_samples
        Trip split and shortest trip, as in :func:`energy_model.fleet.estimate_source`.
    options : mapping, optional
        Keyword arguments of :func:`planner.observations.observations_from_trace`.

    Returns
    -------
    dict
        ``{"stats": {...}, "traversals": int, "trips": int, "errors": [str, ...]}``.
    """
    from energy_model.fleet import source_trips

    from .observations import observations_from_trace

    errors: list[str] = []
    label = f"{source.path}" + (f" [{source.vehicle_id}]" if source.kind == "parquet" else "")
    try:
        chosen = (vehicles or {}).get(source.vehicle_id, vehicle)
        if chosen is None:
            raise ValueError(f"no vehicle for vehicle_id {source.vehicle_id!r}")
        trips = source_trips(source, gap_s)
    except Exception as exc:  # a bad file is reported, never a failed batch
        return {"stats": {}, "traversals": 0, "trips": 0, "errors": [f"{label}: {exc}"]}
    found: list[dict] = []
    n_trips = 0
    for k, trip in enumerate(trips):
        if len(trip) < max(int(min_samples), 4):
            continue
        n_trips += 1
        try:
            found.extend(
                observations_from_trace(network, trip, chosen, payload_kg, **dict(options or {}))
            )
        except Exception as exc:  # one bad trip is reported and skipped
            errors.append(f"{label} trip {k}: {exc}")
    stats = partition_statistics(found, payload_bin_kg)
    return {"stats": stats, "traversals": len(found), "trips": n_trips, "errors": errors}


def observe_fleet(
    traces,
    network,
    vehicle=None,
    *,
    vehicles: Mapping | None = None,
    client=None,
    payload_kg: float = 0.0,
    payload_bin_kg: float = 250.0,
    gap_s: float = 60.0,
    min_samples: int = 30,
    options: Mapping | None = None,
    on_done: Callable[[int, int], None] | None = None,
) -> dict:
    """Per-edge statistics of every traversal in a fleet's logs.

    Parameters
    ----------
    traces
        What :func:`energy_model.fleet.trace_sources` accepts.
    network : Network or anything :func:`planner.network.load_network` accepts
    vehicle, vehicles
        As in :func:`energy_model.fleet.estimate_trips`.
    client : distributed.Client, optional
        One task per unit on this cluster, the network broadcast once; None: this process.
    payload_kg, payload_bin_kg, gap_s, min_samples, options
        As in :func:`observe_source`.
    on_done : callable, optional
        ``on_done(done, total)`` after each unit.

    Returns
    -------
    dict
        ``{"records": [...], "traversals", "trips", "units", "errors": [...]}``; the records
        as :meth:`ObservationStore.to_records`.
    """
    from energy_model.fleet import run_ordered, trace_sources
    from energy_model.vehicle import parse_vehicle

    from .network import load_network

    if vehicle is None and not vehicles:
        raise ValueError("vehicle: give a vehicle, or a vehicle per vehicle_id (vehicles)")
    width = _check_bin(payload_bin_kg)
    vehicle = None if vehicle is None else parse_vehicle(vehicle)
    vehicles = {str(k): parse_vehicle(v, f"vehicles.{k}") for k, v in (vehicles or {}).items()}
    net = load_network(network)
    sources = trace_sources(traces)
    kwargs = {
        "vehicle": vehicle,
        "vehicles": vehicles,
        "payload_kg": payload_kg,
        "payload_bin_kg": width,
        "gap_s": gap_s,
        "min_samples": min_samples,
        "options": dict(options or {}),
    }
    if client is None:
        parts = []
        for i, src in enumerate(sources):
            parts.append(observe_source(src, net, **kwargs))
            if on_done is not None:
                on_done(i + 1, len(sources))
    else:
        net_future = client.scatter(net, broadcast=True)
        parts = run_ordered(client, observe_source, sources, on_done=on_done,
                            network=net_future, **kwargs)  # fmt: skip
    stats = merge_statistics(p["stats"] for p in parts)
    return {
        "records": to_records(stats, width),
        "traversals": int(sum(p["traversals"] for p in parts)),
        "trips": int(sum(p["trips"] for p in parts)),
        "units": len(sources),
        "errors": [e for p in parts for e in p["errors"]],
    }


def write_observations(result: Mapping, path) -> Path:
    """Write observations: JSON ``{"records": [...]}`` (the body of
    ``POST /v1/networks/{id}/observations`` as it is), or a Parquet / CSV table of the records
    (``.parquet``, ``.csv``)."""
    path = Path(path)
    records = list(result["records"])
    if path.suffix.lower() in (".parquet", ".csv"):
        from energy_model.fleet import write_table

        return write_table(records, path, RECORD_COLUMNS)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"records": records}, allow_nan=False) + "\n", encoding="utf-8")
    return path


def read_observation_records(path) -> list[dict]:
    """The records of a file written by :func:`write_observations` (JSON, Parquet or CSV)."""
    path = Path(path)
    if path.suffix.lower() in (".parquet", ".csv"):
        from energy_model.fleet import read_table

        rows = read_table(path)
        return [
            {**r, "source": str(r["source"]), "target": str(r["target"]),
             "payload_class": int(r["payload_class"]), "count": int(r["count"])}
            for r in rows
        ]  # fmt: skip
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("records"), list):
        raise ValueError(f"{path}: expected an object with a records list")
    return data["records"]


def load_observations(path_or_records, prior_count: float = 3.0):
    """An :class:`planner.observations.ObservationStore` from a file or records, for
    ``planner.plan(..., observations=...)``."""
    from .observations import ObservationStore

    if isinstance(path_or_records, (str, Path)):
        records = read_observation_records(path_or_records)
    else:
        records = list(path_or_records)
    return ObservationStore.from_records(records, prior_count=prior_count)
