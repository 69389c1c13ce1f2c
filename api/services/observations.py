"""Per-edge consumption observed on a stored network (``/v1/networks/{id}/observations``):
GNSS traversals through :func:`planner.observations.observations_from_trace`, merged into the
network's :class:`planner.observations.ObservationStore` in one store transaction."""

from __future__ import annotations

import json

from ..core.errors import NotFound, errors_at, numeric_failures
from ..core.store import Document
from ..schemas.requests import ObservationRequest
from .repository import NETWORK, OBSERVATIONS, Repository
from .traces import check_points, trace_from_model

__all__ = ["observations_document", "record_observations"]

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
        return _merge_statistics(repository, network_id, [r.model_dump() for r in req.records])
    vehicle = repository.vehicle(req.vehicle, req.vehicle_id)
    for i, t in enumerate(req.traces):
        check_points(len(t.time_s), max_points, ("body", "traces", i))
    recorded = []
    for i, t in enumerate(req.traces):
        loc = ("body", "traces", i)
        with numeric_failures(loc), errors_at(loc):
            recorded.extend(
                observations_from_trace(network, trace_from_model(t), vehicle, req.payload_kg)
            )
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
