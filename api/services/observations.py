"""Per-edge consumption observed on a stored network (``/v1/networks/{id}/observations``):
GNSS traversals through :func:`planner.observations.observations_from_trace`, merged into the
network's :class:`planner.observations.ObservationStore` in one store transaction.

Per-edge statistics sent as ``records`` must name an edge of the network and stay within
what a traversal of it can physically draw or return (:func:`energy_bounds_wh`); a traced
vehicle without a ``Kt`` for a terrain its traces drive on is refused at ``vehicle_id`` (a
stored vehicle) or ``vehicle`` (an inline one), naming the terrain and the edge.
"""

from __future__ import annotations

import json

from energy_model.tractive import GRAVITY_MPS2
from energy_model.vehicle import Vehicle
from planner.errors import UnknownTerrain

from ..core.errors import InvalidInput, NotFound, errors_at, numeric_failures
from ..core.store import Document
from ..schemas.requests import ObservationRequest
from .repository import NETWORK, OBSERVATIONS, Repository
from .traces import check_points, trace_from_model

__all__ = [
    "MAX_VEHICLE_MASS_KG",
    "MAX_OBSERVED_WH_PER_M",
    "energy_bounds_wh",
    "observations_document",
    "record_observations",
]

#: The heaviest vehicle the API accepts (the bound of ``Vehicle.mass_kg``) [kg].
MAX_VEHICLE_MASS_KG = float(
    next(m.le for m in Vehicle.model_fields["mass_kg"].metadata if getattr(m, "le", None))
)

#: Largest mean energy per metre of an edge a traversal may draw [Wh/m]: a mean force of
#: 36 MN, more than the heaviest vehicle the API accepts needs to climb the steepest edge
#: (9.8 MN with the elevation change equal to the length) against the largest rolling force
#: of the vehicle model (``Kt`` up to 1e7 N).
MAX_OBSERVED_WH_PER_M = 1e4

_RECORD_KEYS = ("source", "target", "payload_kg", "energy_wh", "count")


def _record_kwargs(o) -> dict:
    """One observation of ``observations_from_trace`` as ``ObservationStore.record`` kwargs."""
    d = (
        dict(o)
        if isinstance(o, dict)
        else {k: getattr(o, k) for k in _RECORD_KEYS if hasattr(o, k)}
    )
    return {k: d[k] for k in _RECORD_KEYS if k in d}


def record_observations(
    repository: Repository, network_id: str, req: ObservationRequest, max_points: int
) -> dict:
    """Record the traversals of ``req.traces`` on a stored network, all or nothing.

    Parameters
    ----------
    repository : Repository
    network_id : str
        Stored network (404 at ``path.network_id`` if absent).
    req : ObservationRequest
        Traces, vehicle (inline or stored) and payload.
    max_points : int
        Largest trace [samples] (413 beyond).

    Returns
    -------
    dict
        The :class:`api.schemas.responses.ObservationResponse` fields.
    """
    from planner.observations import ObservationStore, observations_from_trace

    network = repository.network(network_id, ("path", "network_id"))
    if req.records is not None:  # statistics of `evplan fleet observe`: merged exactly
        records = [r.model_dump() for r in req.records]
        _check_records(network, network_id, records)
        return _merge_statistics(repository, network_id, records)
    vehicle = repository.vehicle(req.vehicle, req.vehicle_id)
    for i, t in enumerate(req.traces):
        check_points(len(t.time_s), max_points, ("body", "traces", i))
    recorded = []
    for i, t in enumerate(req.traces):
        loc = ("body", "traces", i)
        trace = trace_from_model(t)
        with numeric_failures(loc), errors_at(loc):
            try:
                recorded.extend(observations_from_trace(network, trace, vehicle, req.payload_kg))
            except UnknownTerrain as exc:
                raise _missing_terrain(network, trace, vehicle, req, i, exc) from exc
    items = [_record_kwargs(o) for o in recorded]

    def merge(current: Document | None):
        obs = ObservationStore.from_records(current.json()["records"] if current else [])
        for kw in items:
            obs.record(**kw)
        records = obs.to_records()
        return json.dumps({"records": records}), {"edges": len(records)}

    doc = repository.store.update(OBSERVATIONS, network_id, merge)
    return {
        "network_id": network_id,
        "traversals": int(sum(kw.get("count", 1) for kw in items)),
        "edges_updated": len({(kw["source"], kw["target"]) for kw in items}),
        "energy_wh": float(sum(kw["energy_wh"] * kw.get("count", 1) for kw in items)),
        "version": doc.version,
    }


def _missing_terrain(network, trace, vehicle: Vehicle, req, i: int, exc) -> InvalidInput:
    """The 422 of a traced vehicle without ``Kt`` for a terrain trace ``i`` drives on, at the
    request's own field (``vehicle_id`` or ``vehicle``), naming the terrain(s) and the edge(s)
    as ``POST /v1/routes`` does."""
    from planner.observations import observations_from_trace

    missing = sorted(set(network.terrain_names) - set(vehicle.Kt))
    edges = []
    try:  # the edges the trace drives, matched again with a placeholder Kt for the missing
        filled = vehicle.model_copy(update={"Kt": {**vehicle.Kt, **dict.fromkeys(missing, 0.0)}})
        for o in observations_from_trace(network, trace, filled, req.payload_kg):
            key = (o["source"], o["target"])
            if network.graph.edges[key]["terrain"] in missing and key not in edges:
                edges.append(key)
    except Exception:  # noqa: BLE001 - only the message is at stake: fall back on the network
        edges = []
    if not edges:  # no complete traversal: the network's edges of the terrain named
        terrain = getattr(exc, "terrain", None)
        edges = [k for k in network.edge_keys if network.graph.edges[k]["terrain"] == terrain]
    terrains = sorted({network.graph.edges[k]["terrain"] for k in edges}) or [exc.terrain]
    named = "; ".join(
        f"edges[{network.graph.edges[k]['index']}].terrain: edge {k[0]!r} -> {k[1]!r}: "
        f"terrain {network.graph.edges[k]['terrain']!r}"
        for k in edges[:3]
    )
    more = f" (and {len(edges) - 3} more edges)" if len(edges) > 3 else ""
    msg = (
        f"traces[{i}] drives on terrain{'s' if len(terrains) > 1 else ''} "
        f"{', '.join(repr(t) for t in terrains)}, with no Kt in the vehicle (vehicle.Kt has: "
        f"{', '.join(sorted(vehicle.Kt))}): {named}{more}"
    )
    if req.vehicle_id is not None:
        return InvalidInput(
            f"stored vehicle {req.vehicle_id!r}: {msg}",
            ("body", "vehicle_id"),
            type="UnknownTerrain",
        )
    return InvalidInput(msg, ("body", "vehicle"), type="UnknownTerrain")


def energy_bounds_wh(
    length_m: float, dz_m: float, payload_class: int, payload_bin_kg: float
) -> tuple[float, float]:
    """The range a mean battery energy per traversal of an edge can physically take [Wh].

    Below: no traversal returns more than the potential energy the edge's descent releases,
    ``-(MAX_VEHICLE_MASS_KG + payload) * g * max(0, -dz_m) / 3600``, for the heaviest vehicle
    the API accepts with the largest payload of the class (``(payload_class + 1) *
    payload_bin_kg``): the planner's edges are driven at constant speed, and regeneration
    returns at most what the descent gives. So on an edge that climbs or is level the mean is
    not negative (a battery charging uphill). Above: at most :data:`MAX_OBSERVED_WH_PER_M`
    per metre of the edge.

    Parameters
    ----------
    length_m : float
        Length of the edge [m].
    dz_m : float
        Elevation change from its source to its target [m].
    payload_class : int
        The record's payload class (``floor(payload_kg / payload_bin_kg)``).
    payload_bin_kg : float
        Width of the payload classes [kg].

    Returns
    -------
    (float, float)
        Lowest and highest mean energy of a traversal [Wh].
    """
    mass = MAX_VEHICLE_MASS_KG + (payload_class + 1) * payload_bin_kg
    low = -mass * GRAVITY_MPS2 * max(0.0, -dz_m) / 3600.0
    return low, MAX_OBSERVED_WH_PER_M * length_m


def _check_records(network, network_id: str, records: list[dict]) -> None:
    """422 at ``records[i]`` for a record of no edge of the network, or at
    ``records[i].mean_energy_wh`` for a mean out of :func:`energy_bounds_wh`."""
    graph = network.graph
    for i, r in enumerate(records):
        s, t = r["source"], r["target"]
        if not graph.has_edge(s, t):
            raise InvalidInput(
                f"no edge {s!r} -> {t!r} in network {network_id!r}: a record names an edge "
                "of the network (source, target)",
                ("body", "records", i),
                type="UnknownEdge",
            )
        k = graph.edges[s, t]["index"]
        length, dz = float(network.length_m[k]), float(network.dz_m[k])
        low, high = energy_bounds_wh(length, dz, r["payload_class"], r["payload_bin_kg"])
        x = r["mean_energy_wh"]
        if low <= x <= high:
            continue
        edge = f"edge {s!r} -> {t!r} ({length:.1f} m long, elevation change {dz:+.1f} m)"
        if x < low and low == 0.0:
            why = (
                f"is negative on {edge}, which does not descend: driving it draws energy (a "
                "traversal cannot charge the battery on a climb or on the level)"
            )
        elif x < low:
            why = (
                f"is below {low:.1f} Wh, minus the potential energy the descent of {edge} "
                f"releases for the heaviest vehicle accepted ({MAX_VEHICLE_MASS_KG:g} kg) with "
                "the payload class's load: no traversal returns more"
            )
        else:
            why = (
                f"is above {high:.1f} Wh, {MAX_OBSERVED_WH_PER_M:g} Wh per metre of {edge} "
                "(a mean force of 36 MN): no vehicle draws that much"
            )
        raise InvalidInput(
            f"mean_energy_wh {x!r} Wh {why}",
            ("body", "records", i, "mean_energy_wh"),
            type="value_error",
        )


def _merge_statistics(repository: Repository, network_id: str, records: list[dict]) -> dict:
    """Merge per-edge statistics into the stored ones (Chan et al.'s update)."""
    from planner.fleet_observations import merge_records

    def merge(current: Document | None):
        with errors_at(("body", "records")):
            merged = merge_records(current.json()["records"] if current else [], records)
        return json.dumps({"records": merged}), {"edges": len(merged)}

    doc = repository.store.update(OBSERVATIONS, network_id, merge)
    return {
        "network_id": network_id,
        "traversals": int(sum(r["count"] for r in records)),
        "edges_updated": len({(r["source"], r["target"]) for r in records}),
        "energy_wh": float(sum(r["mean_energy_wh"] * r["count"] for r in records)),
        "version": doc.version,
    }


def observations_document(repository: Repository, network_id: str) -> dict:
    """The observations of a stored network (version 0 and no records before any).

    Raises
    ------
    NotFound
        No such network.
    """
    store = repository.store
    if store.revision(NETWORK, network_id) is None:
        raise NotFound("network", network_id, ("path", "network_id"))
    doc = store.get(OBSERVATIONS, network_id)
    if doc is None:
        return {"network_id": network_id, "version": 0, "updated_at": 0.0, "records": []}
    return {
        "network_id": network_id,
        "version": doc.version,
        "updated_at": doc.updated_at,
        "records": doc.json()["records"],
    }
