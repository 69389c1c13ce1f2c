"""Route planning (``POST /v1/routes``): the planner's query with the network and the vehicle
inline or stored, and the observations recorded on a stored network."""

from __future__ import annotations

from pydantic import ValidationError

from energy_model.checks import format_location, parse_location
from energy_model.vehicle import Battery, VehicleError
from planner.errors import PlannerError

from ..core.errors import InvalidInput, numeric_failures
from ..schemas.requests import RouteRequest
from ..schemas.responses import RouteAnswer
from .repository import NETWORK, OBSERVATIONS, VEHICLE, Repository

__all__ = ["RESERVE_TOLERANCE", "checked_answer", "plan_route"]

#: Largest SoC below the reserve still counted as on it (rounding of the re-simulation) [-].
RESERVE_TOLERANCE = 1e-9

#: Location prefixes of a network's own fields (``edges[4].terrain``).
_NETWORK_FIELDS = ("nodes", "edges", "chargers")


def checked_answer(answer, battery: Battery | None) -> RouteAnswer:
    """The planner's answer as :class:`api.schemas.responses.RouteAnswer`, or a clear 422.

    Every figure must be finite; a feasible answer carries its energy, times and final SoC,
    and neither the final SoC nor any SoC on arrival at a charger is below the reserve
    ``battery.soc_min`` (by more than :data:`RESERVE_TOLERANCE`).

    Raises
    ------
    InvalidInput
        422 at ``body`` (type ``numeric_failure``): the query's numbers give no answer that
        can be trusted (figures out of range on extreme input).
    """
    problem = None
    try:
        out = RouteAnswer.model_validate(answer.model_dump())
    except ValidationError as exc:
        e = exc.errors()[0]
        problem = f"{format_location(e['loc']) or 'answer'}: {e['msg']}"
        out = None
    if out is not None and out.feasible and battery is not None:
        floor = battery.soc_min - RESERVE_TOLERANCE
        socs = [("soc_final", out.soc_final)]
        socs += [
            (f"charging_stops[{i}].soc_arrival", s.soc_arrival)
            for i, s in enumerate(out.charging_stops)
        ]
        for name, soc in socs:
            if soc < floor:
                problem = f"{name} = {soc!r} is below the reserve soc_min = {battery.soc_min!r}"
                break
    if problem is not None:
        raise InvalidInput(
            "no answer that can be trusted for this query (the planner's figures are out of "
            f"range: {problem}); check the vehicle, battery and network values",
            ("body",),
            type="numeric_failure",
        )
    return out


def _relocated(exc: Exception, req: RouteRequest):
    """A library error located at the request's own fields: a problem of a stored network
    or vehicle at ``network_id`` / ``vehicle_id`` (the message naming the stored field), of
    an inline network below ``network``; None when it is already located right."""
    field = getattr(exc, "field", None) or ""
    head = field.split(".")[0].split("[")[0]
    if head in _NETWORK_FIELDS and req.network is not None:
        msg = str(exc)
        return InvalidInput(
            msg, ("body", "network", *parse_location(field)), type=type(exc).__name__
        )
    if req.network_id is not None and head in _NETWORK_FIELDS:
        where, what, doc_id = "network_id", "network", req.network_id
    elif req.vehicle_id is not None and (head == "vehicle" or isinstance(exc, VehicleError)):
        where, what, doc_id = "vehicle_id", "vehicle", req.vehicle_id
    else:
        return None
    msg = str(exc)
    if field and not msg.startswith(field):
        msg = f"{field}: {msg}"
    return InvalidInput(
        f"stored {what} {doc_id!r}: {msg}", ("body", where), type=type(exc).__name__
    )


def searches_in_python(repository: Repository, req: RouteRequest) -> bool:
    """Whether the request's search runs in Python for long stretches: a multi-stop job, or
    a network with curved chargers (charging function propagation); the others run in the
    compiled kernels, which release the interpreter. A stored network is loaded (and
    cached) to tell; an unknown or invalid one is left to :func:`plan_route` to answer."""
    if req.via:
        return True
    if req.network is not None:
        return any(c.curve for c in req.network.chargers)
    try:
        network = repository.network(req.network_id, ("body", "network_id"))
    except Exception:  # noqa: BLE001 - unknown or invalid: plan_route answers it, located
        return False
    return any(c.curve for c in network.chargers.values())


def plan_route(repository: Repository, req: RouteRequest) -> RouteAnswer:
    """Answer a route request with :func:`planner.plan`.

    A stored network is loaded and indexed once per revision (:class:`Repository`); every
    revision the request needs is read in one store query. The battery is the request's, else
    the vehicle's own. An infeasible query is an answer with ``feasible`` false. The answer
    passes :func:`checked_answer`.

    Raises
    ------
    NotFound
        An unknown ``network_id`` or ``vehicle_id``.
    planner.errors.PlannerError
        An unknown node or terrain, a malformed inline network (422 by the error handlers).
    InvalidInput
        A problem of a stored network or vehicle (located at ``network_id`` /
        ``vehicle_id``, the message naming the stored field), or an answer that cannot be
        trusted.
    """
    import planner
    from planner.models import Query

    keys = []
    if req.vehicle_id is not None:
        keys.append((VEHICLE, req.vehicle_id))
    if req.network_id is not None:
        keys += [(NETWORK, req.network_id), (OBSERVATIONS, req.network_id)]
    try:
        revs = repository.revisions(keys)
        vehicle = repository.vehicle(
            req.vehicle, req.vehicle_id, revs.get((VEHICLE, req.vehicle_id))
        )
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
            via=req.via,
            dwell_s=req.dwell_s,
        )
        with numeric_failures(("body",)):
            answer = planner.plan(query, network, observations=observations)
    except (PlannerError, VehicleError) as exc:
        relocated = _relocated(exc, req)
        if relocated is None:
            raise
        raise relocated from exc
    return checked_answer(answer, battery)
