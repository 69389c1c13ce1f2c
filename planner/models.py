"""Request and answer models of the planner (the same JSON as the HTTP API).

Units are in the field names; ``soc`` is a fraction 0-1. The vehicle and its battery are
defined once, in :mod:`energy_model.vehicle`, and used here as they are.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from energy_model.vehicle import MAX_TERRAIN_NAME, Battery, Vehicle

__all__ = [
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
]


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


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class NodeSpec(_Strict):
    """A network node, geodetic (``lat_deg``/``lon_deg``) or local (``x_m``/``y_m``)."""

    id: str = Field(min_length=1, max_length=MAX_ID_LENGTH, description="Node id")
    lat_deg: float | None = Field(None, ge=-90, le=90, description="Latitude [deg]")
    lon_deg: float | None = Field(None, ge=-180, le=180, description="Longitude [deg]")
    x_m: float | None = Field(None, ge=-1e7, le=1e7, description="Local east [m]")
    y_m: float | None = Field(None, ge=-1e7, le=1e7, description="Local north [m]")
    elevation_m: float = Field(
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
    """A directed edge."""

    source: str = Field(min_length=1, max_length=MAX_ID_LENGTH)
    target: str = Field(min_length=1, max_length=MAX_ID_LENGTH)
    length_m: float | None = Field(
        None, gt=0, le=1e6, allow_inf_nan=False, description="Length [m]; from geometry when absent"
    )
    terrain: str = Field(
        min_length=1, max_length=MAX_TERRAIN_NAME, description="Terrain label, a key of vehicle.Kt"
    )
    speed_mps: float | None = Field(
        None,
        gt=0,
        le=100,
        allow_inf_nan=False,
        description="Speed [m/s]; vehicle cruise speed if absent",
    )


class ChargerSpec(_Strict):
    """A charger at a node: constant power, or a piecewise-linear curve of power against SoC."""

    node: str = Field(min_length=1, max_length=MAX_ID_LENGTH)
    power_w: float = Field(gt=0, le=1e8, description="Rated power [W]")
    curve: list[tuple[float, float]] | None = Field(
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


class NetworkSpec(BaseModel):
    """A route network: nodes, directed edges, chargers."""

    model_config = ConfigDict(extra="ignore")

    nodes: list[NodeSpec] = Field(min_length=1, max_length=MAX_NODES)
    edges: list[EdgeSpec] = Field(default_factory=list, max_length=MAX_EDGES)
    chargers: list[ChargerSpec] = Field(default_factory=list, max_length=MAX_NODES)


class Query(_Strict):
    """A route query."""

    network: NetworkSpec | None = None
    vehicle: Vehicle
    battery: Battery | None = None
    origin: str = Field(min_length=1, max_length=MAX_ID_LENGTH)
    destination: str = Field(min_length=1, max_length=MAX_ID_LENGTH)
    objective: Literal["time", "energy"] = "time"
    payload_kg: float = Field(0.0, ge=0, allow_inf_nan=False, description="Payload [kg]")
    via: list[str] = Field(
        default_factory=list,
        max_length=MAX_VIA,
        description="Node ids to visit in this order between origin and destination (a job)",
    )
    dwell_s: list[float] | None = Field(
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
