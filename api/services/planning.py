"""Route planning (``POST /v1/routes``): the planner's query with the network and the vehicle
inline or stored, and the observations recorded on a stored network."""

from __future__ import annotations

from planner.models import Answer

from ..schemas.requests import RouteRequest
from .repository import NETWORK, OBSERVATIONS, VEHICLE, Repository

__all__ = ["plan_route"]


def plan_route(repository: Repository, req: RouteRequest) -> Answer:
    """Answer a route request with :func:`planner.plan`.

    A stored network is loaded and indexed once per revision (:class:`Repository`); every
    revision the request needs is read in one store query. The battery is the request's, else
    the vehicle's own. An infeasible query is an answer with ``feasible`` false.

    Raises
    ------
    NotFound
        An unknown ``network_id`` or ``vehicle_id``.
    planner.errors.PlannerError
        An unknown node or terrain, a malformed inline network (422 by the error handlers).
    """
    import planner
    from planner.models import Query

    keys = []
    if req.vehicle_id is not None:
        keys.append((VEHICLE, req.vehicle_id))
    if req.network_id is not None:
        keys += [(NETWORK, req.network_id), (OBSERVATIONS, req.network_id)]
    revs = repository.revisions(keys)
    vehicle = repository.vehicle(req.vehicle, req.vehicle_id, revs.get((VEHICLE, req.vehicle_id)))
    battery = req.battery if req.battery is not None else vehicle.battery
    network = observations = None
    if req.network_id is not None:
        nid = req.network_id
        network = repository.network(nid, ("body", "network_id"), revs.get((NETWORK, nid)))
        observations = repository.observation_store(nid, revs.get((OBSERVATIONS, nid)))
    query = Query(
        network=req.network,
        vehicle=vehicle,
        battery=battery,
        origin=req.origin,
        destination=req.destination,
        objective=req.objective,
        payload_kg=req.payload_kg,
    )
    return planner.plan(query, network, observations=observations)
