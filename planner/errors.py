"""Exceptions of the planner. The HTTP layer maps them to status codes, nowhere else."""

from __future__ import annotations

from energy_model.budget import BudgetExceeded

__all__ = [
    "BudgetExceeded",
    "NetworkFormatError",
    "PlannerError",
    "PlannerFault",
    "RouteInfeasible",
    "UnknownNode",
    "UnknownTerrain",
]


class PlannerError(Exception):
    """Base class of every error the planner raises on purpose.

    Attributes
    ----------
    field : str or None
        Dotted path of the offending input field (``"edges[3].terrain"``), when known.
    """

    def __init__(self, message: str, *, field: str | None = None):
        super().__init__(message)
        self.message = message
        self.field = field

    def __str__(self) -> str:
        return self.message


class PlannerFault(PlannerError):
    """The planner failed on a valid query (an internal inconsistency, a bug to report), not
    on bad input: the service answers it as a server error, the command line with exit 1."""


class NetworkFormatError(PlannerError, ValueError):
    """A network, vehicle or query field is missing, malformed or out of range."""


class UnknownNode(PlannerError, KeyError):
    """A node id named in a query or an edge is not in the network."""

    def __init__(self, node, *, field: str | None = None):
        self.node = node
        super().__init__(f"unknown node {node!r}" + (f" in {field}" if field else ""), field=field)


class UnknownTerrain(PlannerError, KeyError):
    """An edge's terrain has no ``Kt`` entry in the vehicle."""

    def __init__(self, terrain, *, field: str | None = None, known=(), edge=None):
        self.terrain = terrain
        self.edge = edge
        known_txt = ", ".join(sorted(map(str, known)))
        where = ""
        if edge is not None:
            where = f"{field + ': ' if field else ''}edge {edge[0]!r} -> {edge[1]!r}: "
        super().__init__(
            f"{where}terrain {terrain!r} has no Kt in the vehicle (vehicle.Kt has: {known_txt})",
            field=field,
        )


class RouteInfeasible(PlannerError):
    """No battery-feasible route exists; ``reason`` says why.

    Nothing in the planner raises it: :func:`planner.plan` returns infeasibility as an
    :class:`~planner.models.Answer` with ``feasible=False`` (``reason``, ``unreachable``,
    ``extra_start_energy_wh``), and :func:`planner.search.simulate_walk` reports it as
    ``feasible`` False in its result. Kept for callers that still catch it.
    """

    def __init__(self, reason: str, *, unreachable: bool = False, **details):
        self.reason = reason
        self.unreachable = unreachable
        self.details = details
        super().__init__(reason)
