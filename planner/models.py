"""Request and answer models of the planner (the same JSON as the HTTP API).

Units are in the field names; ``soc`` is a fraction 0-1. The vehicle and its battery are
defined once, in :mod:`energy_model.vehicle`, and used here as they are.

Every number of a request is a :data:`Number` (or an :data:`Integer`): a JSON number, never a
string (``"5"``) nor a boolean (``true`` is not 1), as the vehicle and the battery are read;
a JSON integer is a valid number. Unknown keys are refused everywhere, so a misspelt key
(``"charger"`` for ``"chargers"``) is an error rather than a field silently dropped.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import AllowInfNan, BaseModel, ConfigDict, Field, Strict, model_validator

from energy_model.vehicle import MAX_TERRAIN_NAME, Battery, Vehicle, field_error

__all__ = [
    "Number",
    "Integer",
    "MAX_ID_LENGTH",
    "MAX_NODES",
    "MAX_EDGES",
    "NodeSpec",
    "EdgeSpec",
    "ChargerSpec",
    "NetworkSpec",
    "Battery",
    "Vehicle",
    "Query",
    "ChargingStop",
    "Leg",
    "Answer",
    "MAX_VIA",
    "MAX_DWELL_S",
    "EDGE_LENGTH_RTOL",
    "EDGE_LENGTH_ATOL_M",
]

Number = Annotated[float, Strict(), AllowInfNan(False)]
"""A finite JSON number (an integer too); a string or a boolean is refused ("Input should be a
valid number"), as are NaN and the infinities."""

Integer = Annotated[int, Strict()]
"""A JSON integer; a string, a boolean or a number with a fraction part is refused."""


MAX_ID_LENGTH = 200
"""Longest node id [characters]."""

MAX_NODES = 1_000_000
"""Most nodes (and chargers) of one network."""

MAX_EDGES = 4_000_000
"""Most edges of one network."""

MAX_VIA = 100
"""Most via stops of one job."""

MAX_DWELL_S = 86_400.0
"""Longest standing time at one via stop [s]."""

EDGE_LENGTH_RTOL = 0.1
"""How far an edge's ``length_m`` may fall short of the distance between its end nodes,
relative to it: lengths computed with another distance formula (a spherical haversine is up
to about 0.5 % shorter than the ellipsoid's geodesic), schematic networks whose positions
are drawn to a map (the standard benchmark grid's fixed 500 m edges drift from its
positions by 1.1 % at 300 x 300 nodes, about 4 % at 1000 x 1000) pass; a length a tenth or
more below the straight line is no rounding, and one of ``1e-300`` m gives edges that cost
nothing."""

EDGE_LENGTH_ATOL_M = 0.5
"""How far an edge's ``length_m`` may fall short of the distance between its end nodes, on
top of :data:`EDGE_LENGTH_RTOL` [m]: lengths rounded to whole metres pass."""

_MAX_LENGTH_ERRORS = 20


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class NodeSpec(_Strict):
    """A network node, geodetic (``lat_deg``/``lon_deg``) or local (``x_m``/``y_m``)."""

    id: str = Field(min_length=1, max_length=MAX_ID_LENGTH, description="Node id")
    lat_deg: Number | None = Field(None, ge=-90, le=90, description="Latitude [deg]")
    lon_deg: Number | None = Field(None, ge=-180, le=180, description="Longitude [deg]")
    x_m: Number | None = Field(None, ge=-1e7, le=1e7, description="Local east [m]")
    y_m: Number | None = Field(None, ge=-1e7, le=1e7, description="Local north [m]")
    elevation_m: Number = Field(
        0.0, ge=-1.2e4, le=1e4, description="Elevation [m] (deep pits to high passes)"
    )

    @model_validator(mode="after")
    def _one_position(self):
        geo = self.lat_deg is not None and self.lon_deg is not None
        local = self.x_m is not None and self.y_m is not None
        if (self.lat_deg is None) != (self.lon_deg is None):
            raise ValueError("give both lat_deg and lon_deg")
        if (self.x_m is None) != (self.y_m is None):
            raise ValueError("give both x_m and y_m")
        if geo and local:
            raise ValueError("give either lat_deg/lon_deg or x_m/y_m, not both")
        return self


class EdgeSpec(_Strict):
    """A directed edge.

    A ``length_m`` may exceed the straight line between the end nodes (a winding track) but
    not fall short of it: see :class:`NetworkSpec`.
    """

    source: str = Field(min_length=1, max_length=MAX_ID_LENGTH)
    target: str = Field(min_length=1, max_length=MAX_ID_LENGTH)
    length_m: Number | None = Field(
        None,
        gt=0,
        le=1e6,
        description="Length [m], at least the horizontal distance between the end nodes; "
        "from geometry when absent",
    )
    terrain: str = Field(
        min_length=1, max_length=MAX_TERRAIN_NAME, description="Terrain label, a key of vehicle.Kt"
    )
    speed_mps: Number | None = Field(
        None,
        ge=0.01,
        le=100,
        description="Speed [m/s], 0.01 to 100 (slower is no driving); vehicle cruise speed "
        "if absent",
    )


class ChargerSpec(_Strict):
    """A charger at a node: constant power, or a piecewise-linear curve of power against SoC."""

    node: str = Field(min_length=1, max_length=MAX_ID_LENGTH)
    power_w: Number = Field(gt=0, le=1e8, description="Rated power [W]")
    curve: list[tuple[Number, Number]] | None = Field(
        None,
        max_length=1000,
        description="[[soc, power_w], ...]: soc increasing in 0-1, power non-increasing",
    )

    @model_validator(mode="after")
    def _curve_ok(self):
        if self.curve is None:
            return self
        if len(self.curve) < 2:
            raise ValueError("curve needs at least two [soc, power_w] points")
        socs = [p[0] for p in self.curve]
        pows = [p[1] for p in self.curve]
        if any(not (0.0 <= s <= 1.0) for s in socs):
            raise ValueError("curve soc values must lie in [0, 1]")
        if any(b <= a for a, b in zip(socs, socs[1:], strict=False)):
            raise ValueError("curve soc values must be strictly increasing")
        if any(not 0 < p <= 1e8 for p in pows):
            raise ValueError("curve power_w values must be positive and at most 1e8 W")
        if any(b > a for a, b in zip(pows, pows[1:], strict=False)):
            raise ValueError("curve power_w must be non-increasing in soc")
        return self


class NetworkSpec(_Strict):
    """A route network: nodes, directed edges, chargers, and optionally a name and a vehicle.

    Unknown keys are refused (a misspelt ``"charger"`` would otherwise drop the chargers).

    An edge's ``length_m`` must not be clearly shorter than the horizontal distance between
    its end nodes: by more than :data:`EDGE_LENGTH_RTOL` (10 %) of it plus
    :data:`EDGE_LENGTH_ATOL_M` (0.5 m), which rounding and distance formulas stay within. No
    track between two points is shorter than the straight line, and a length far below it
    (``1e-300`` between nodes 800 m apart) gives edges that cost nothing. The distance is the
    Euclidean one of local ``x_m``/``y_m`` positions, or for geodetic positions the geodesic
    on the WGS84 ellipsoid, the shortest distance on the ground (the network's local
    projection, used for lengths left out, stretches distances away from its centre). The
    error is located at ``edges[i].length_m``. (A length shorter than the elevation change is
    refused when the network is loaded, :func:`planner.network.load_network`.)
    """

    name: str | None = Field(None, max_length=200, description="Label, for people")
    vehicle: Vehicle | None = Field(
        None,
        description="A vehicle carried with the network (the benchmark grid's reference "
        "vehicle), for scenario files that give none; a route query names its own",
    )
    nodes: list[NodeSpec] = Field(min_length=1, max_length=MAX_NODES)
    edges: list[EdgeSpec] = Field(default_factory=list, max_length=MAX_EDGES)
    chargers: list[ChargerSpec] = Field(default_factory=list, max_length=MAX_NODES)

    @model_validator(mode="after")
    def _lengths_reach(self):
        problems = _edge_length_problems(self)
        if problems:
            raise field_error("NetworkSpec", *problems[:_MAX_LENGTH_ERRORS])
        return self


def _node_distances_m(spec: NetworkSpec, pairs: list[tuple[int, int]]) -> list[float]:
    """Horizontal distance between the nodes of each index pair [m] (see :class:`NetworkSpec`)."""
    nodes = spec.nodes
    if nodes[0].lat_deg is None:
        return [
            math.hypot(nodes[b].x_m - nodes[a].x_m, nodes[b].y_m - nodes[a].y_m) for a, b in pairs
        ]
    import numpy as np
    from pyproj import Geod

    ia = np.fromiter((a for a, _ in pairs), dtype=np.int64, count=len(pairs))
    ib = np.fromiter((b for _, b in pairs), dtype=np.int64, count=len(pairs))
    lat = np.array([n.lat_deg for n in nodes], dtype=float)
    lon = np.array([n.lon_deg for n in nodes], dtype=float)
    _, _, dist = Geod(ellps="WGS84").inv(lon[ia], lat[ia], lon[ib], lat[ib])
    return np.asarray(dist, dtype=float).tolist()


def _edge_length_problems(spec: NetworkSpec) -> list[tuple[tuple, str, float]]:
    """The edges whose ``length_m`` is shorter than the horizontal distance between their end
    nodes (the rule of :class:`NetworkSpec`), as ``(loc, message, length_m)``.

    Networks that cannot be measured are left to :func:`planner.network.load_network`'s
    checks (duplicate node ids, positions of two kinds or missing, unknown edge ends)."""
    nodes = spec.nodes
    geo = [n.lat_deg is not None for n in nodes]
    local = [n.x_m is not None for n in nodes]
    if not (all(geo) or all(local)):
        return []
    index = {n.id: i for i, n in enumerate(nodes)}
    if len(index) != len(nodes):
        return []
    checked, pairs = [], []
    for i, e in enumerate(spec.edges):
        if e.length_m is None:
            continue
        a, b = index.get(e.source), index.get(e.target)
        if a is None or b is None:
            continue
        checked.append(i)
        pairs.append((a, b))
    if not pairs:
        return []
    kind = "geodesic" if all(geo) else "horizontal"
    problems = []
    for i, dist in zip(checked, _node_distances_m(spec, pairs), strict=True):
        e = spec.edges[i]
        if e.length_m < dist * (1.0 - EDGE_LENGTH_RTOL) - EDGE_LENGTH_ATOL_M:
            message = (
                f"{e.length_m!r} m is shorter than the {kind} distance {dist:.3f} m between "
                f"the positions of its nodes {e.source!r} and {e.target!r}: an edge cannot "
                f"be shorter than the straight line between its ends ({EDGE_LENGTH_RTOL:.0%} + "
                f"{EDGE_LENGTH_ATOL_M:g} m tolerance); "
                "give its length along the ground, or leave length_m out for the straight line"
            )
            problems.append((("edges", i, "length_m"), message, e.length_m))
    return problems


class Query(_Strict):
    """A route query."""

    network: NetworkSpec | None = None
    vehicle: Vehicle
    battery: Battery | None = None
    origin: str = Field(min_length=1, max_length=MAX_ID_LENGTH)
    destination: str = Field(min_length=1, max_length=MAX_ID_LENGTH)
    objective: Literal["time", "energy"] = "time"
    payload_kg: Number = Field(0.0, ge=0, description="Payload [kg]")
    via: list[str] = Field(
        default_factory=list,
        max_length=MAX_VIA,
        description="Node ids to visit in this order between origin and destination (a job)",
    )
    dwell_s: list[Number] | None = Field(
        None,
        max_length=MAX_VIA,
        description="Standing time at each via stop [s] (loading, dumping); 0 when absent",
    )

    @model_validator(mode="after")
    def _via_ok(self):
        if not self.via and self.dwell_s is None:
            return self
        for i, v in enumerate(self.via):
            if not 1 <= len(v) <= MAX_ID_LENGTH:
                raise ValueError(f"via[{i}]: a node id of 1 to {MAX_ID_LENGTH} characters")
        if self.dwell_s is not None:
            if len(self.dwell_s) != len(self.via):
                raise ValueError(
                    f"dwell_s: one value per via stop ({len(self.via)}), got {len(self.dwell_s)}"
                )
            for i, x in enumerate(self.dwell_s):
                if not (x >= 0.0 and x <= MAX_DWELL_S):
                    raise ValueError(f"dwell_s[{i}]: must lie in [0, {MAX_DWELL_S:g}] s, got {x}")
        return self


class ChargingStop(BaseModel):
    node: str
    energy_wh: float = Field(description="Energy added [Wh]")
    duration_s: float = Field(description="Charging time [s]")
    soc_arrival: float
    soc_departure: float


class Leg(BaseModel):
    """One leg of a job: from a stop (or the origin) to the next stop (or the destination)."""

    origin: str
    destination: str
    path: list[str]
    charging_stops: list[ChargingStop] = Field(default_factory=list)
    energy_wh: float = Field(
        description="Energy drawn on the leg, its standing time at the end included [Wh]"
    )
    drive_time_s: float = Field(description="Drive time of the leg [s]")
    charge_time_s: float = Field(description="Charging time on the leg [s]")
    dwell_s: float = Field(description="Standing time at the leg's destination [s]")
    soc_arrival: float = Field(description="SoC on arriving at the leg's destination [-]")


class Answer(BaseModel):
    """The planner's answer; ``model_dump()`` is the JSON of the API."""

    feasible: bool
    path: list[str] = Field(default_factory=list)
    charging_stops: list[ChargingStop] = Field(default_factory=list)
    energy_wh: float | None = Field(None, description="Energy drawn from the battery [Wh]")
    drive_time_s: float | None = None
    charge_time_s: float | None = None
    total_time_s: float | None = None
    soc_final: float | None = None
    dwell_time_s: float | None = Field(
        None, description="Standing time at the via stops [s] (jobs only; in total_time_s)"
    )
    legs: list[Leg] = Field(
        default_factory=list, description="The legs of a job with via stops (empty without)"
    )
    reason: str | None = None
    unreachable: bool | None = Field(
        None, description="When infeasible: True if no path exists at all, False if energy is short"
    )
    extra_start_energy_wh: float | None = Field(
        None, description="When short of energy: least extra start energy that would do [Wh]"
    )
