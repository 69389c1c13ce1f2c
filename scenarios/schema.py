"""The schema of scenario files (TOML), as pydantic models of the parsed document.

The ``[vehicle]`` and ``[battery]`` tables are not a second vehicle definition: their fields
are generated from :class:`energy_model.vehicle.Vehicle` and
:class:`energy_model.vehicle.Battery` (every field optional, with the type but not the bounds),
and the merged vehicle is validated by ``Vehicle`` itself in :mod:`scenarios.loading`, so that
a scenario file accepts exactly the vehicles the planner accepts, with the same defaults. The
tables here check types (so that a string where a number belongs is reported at its line);
the vehicle's bounds are checked once, by the vehicle.

The other tables (``[network]``, ``[[queries]]``, ``[grid_queries]``, ``[sweep]``,
``[plots]``) are the scenario's own; see the docstring of :mod:`scenarios` for the file format.
"""

from __future__ import annotations

import math
import typing
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator, model_validator

from energy_model.vehicle import Battery, Vehicle

__all__ = [
    "VehicleSection",
    "BatterySection",
    "NetworkSection",
    "QuerySection",
    "GridQueriesSection",
    "Axis",
    "SweepSection",
    "PlotsSection",
    "ScenarioFile",
    "SWEEP_AXES",
    "AXIS_UNITS",
    "optional_fields",
    "allowed_keys",
    "error_message",
]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


_FINITE = {"allow_inf_nan": False}


def optional_fields(model: type[BaseModel]) -> dict[str, tuple[Any, Any]]:
    """The fields of a model, each optional (default None) and without its bounds.

    Parameters
    ----------
    model : type of pydantic.BaseModel
        The model whose fields are overridable (:class:`~energy_model.vehicle.Vehicle`).

    Returns
    -------
    dict
        ``name -> (annotation | None, FieldInfo)`` for :func:`pydantic.create_model`: the
        field's type and description, default None; bounds, validators and defaults stay the
        model's own and apply when the merged object is validated by it.
    """
    return {
        name: (info.annotation | None, Field(None, description=info.description))
        for name, info in model.model_fields.items()
    }


VehicleSection = create_model(
    "VehicleSection",
    __base__=_Section,
    __doc__="``[vehicle]``: a JSON vehicle file and/or overrides of the "
    ":class:`~energy_model.vehicle.Vehicle` fields (``Kt`` merges per terrain).",
    file=(str | None, Field(None, description="JSON vehicle file, relative to the scenario")),
    **optional_fields(Vehicle),
)

BatterySection = create_model(
    "BatterySection",
    __base__=_Section,
    __doc__="``[battery]``: overrides of the vehicle's :class:`~energy_model.vehicle.Battery`.",
    **optional_fields(Battery),
)


class NetworkSection(_Section):
    """``[network]``: a network file, or the benchmark grid generator."""

    file: str | None = Field(None, description="Network file, relative to the scenario")
    generator: Literal["grid"] | None = Field(None, description="Built-in generator")
    n: int | None = Field(None, ge=2, le=400, description="Grid nodes per side")
    spacing_m: float = Field(500.0, gt=0, description="Grid spacing [m]", **_FINITE)

    @model_validator(mode="after")
    def _one_source(self):
        if (self.file is None) == (self.generator is None):
            raise ValueError("give either file or generator")
        if self.generator == "grid" and self.n is None:
            raise ValueError("the grid generator needs n (nodes per side)")
        if self.generator is None and self.n is not None:
            raise ValueError("n applies to the grid generator only")
        return self


class QuerySection(_Section):
    """One ``[[queries]]`` entry."""

    name: str | None = Field(None, min_length=1)
    origin: str = Field(min_length=1)
    destination: str = Field(min_length=1)
    objective: Literal["time", "energy"] = "time"
    payload_kg: float = Field(0.0, ge=0, description="Payload [kg]", **_FINITE)
    via: list[str] = Field(default_factory=list, description="Stops visited in order (a job)")
    dwell_s: list[float] | None = Field(None, description="Standing time per via stop [s]")

    @field_validator("origin", "destination", mode="before")
    @classmethod
    def _node_id(cls, value):
        # Node ids are strings; the grid's are integers written as strings.
        if isinstance(value, int) and not isinstance(value, bool):
            return str(value)
        return value

    @field_validator("via", mode="before")
    @classmethod
    def _via_ids(cls, value):
        if isinstance(value, list):
            return [cls._node_id(v) for v in value]
        return value


class GridQueriesSection(_Section):
    """``[grid_queries]``: the benchmark query set of the grid generator."""

    count: int = Field(ge=1, le=10000, description="Pairs drawn (o == d pairs dropped)")
    objective: Literal["time", "energy"] = "time"
    payload_kg: float = Field(0.0, ge=0, description="Payload [kg]", **_FINITE)


class Axis(_Section):
    """One sweep axis: its values, and the queries it applies to (default: all)."""

    values: list[float] = Field(min_length=1, description="Values of the parameter")
    queries: list[str] | None = Field(None, min_length=1, description="Query names")

    @field_validator("values", mode="before")
    @classmethod
    def _numbers(cls, value):
        if isinstance(value, list) and any(
            isinstance(v, bool) or not isinstance(v, (int, float)) for v in value
        ):
            raise ValueError("values must be numbers")
        return value

    @field_validator("values")
    @classmethod
    def _finite(cls, value):
        if any(not math.isfinite(v) for v in value):
            raise ValueError("values must be finite numbers")
        if len(set(value)) != len(value):
            raise ValueError("values must not repeat")
        return value


def _axis_before(value):
    if isinstance(value, list):
        return {"values": value}
    return value


def _check_bounds(axis: Axis | None, lo: float, hi: float | None, strict: bool):
    if axis is None:
        return axis
    bad = [v for v in axis.values if (v <= lo if strict else v < lo) or (hi is not None and v > hi)]
    if bad:
        if hi is not None:
            raise ValueError(f"values must lie in [{lo:g}, {hi:g}]")
        raise ValueError(
            "values must be positive numbers" if strict else "values must be non-negative numbers"
        )
    return axis


class SweepSection(_Section):
    """``[sweep]``: one axis per key (list of values or ``{values, queries}``).

    The checks here are the sign and range of each kind of quantity; every value is also
    checked against the vehicle's and battery's own bounds when the scenario is loaded.
    """

    payload_kg: Axis | None = Field(None, description="Payload [kg]")
    capacity_wh: Axis | None = Field(None, description="Battery capacity [Wh]")
    soc_initial: Axis | None = Field(None, description="Initial SoC [-]")
    soc_min: Axis | None = Field(None, description="Reserve SoC [-]")
    Kt_scale: Axis | None = Field(None, description="Factor on every terrain's Kt [-]")
    Kt: dict[str, Axis] | None = Field(None, description="Kt of one terrain [N]")
    charger_power_w: Axis | None = Field(None, description="Rated power of every charger [W]")
    charger_power_scale: Axis | None = Field(None, description="Factor on charger power [-]")
    speed_scale: Axis | None = Field(None, description="Factor on every speed [-]")
    cruise_speed_mps: Axis | None = Field(None, description="Vehicle cruise speed [m/s]")

    @field_validator(
        "payload_kg",
        "capacity_wh",
        "soc_initial",
        "soc_min",
        "Kt_scale",
        "charger_power_w",
        "charger_power_scale",
        "speed_scale",
        "cruise_speed_mps",
        mode="before",
    )
    @classmethod
    def _shorthand(cls, value):
        return _axis_before(value)

    @field_validator("Kt", mode="before")
    @classmethod
    def _kt_shorthand(cls, value):
        if isinstance(value, dict):
            return {k: _axis_before(v) for k, v in value.items()}
        return value

    @field_validator("payload_kg")
    @classmethod
    def _payload(cls, v):
        return _check_bounds(v, 0.0, None, strict=False)

    @field_validator("capacity_wh", "charger_power_w", "cruise_speed_mps")
    @classmethod
    def _positive(cls, v):
        return _check_bounds(v, 0.0, None, strict=True)

    @field_validator("Kt_scale", "charger_power_scale", "speed_scale")
    @classmethod
    def _scale(cls, v):
        return _check_bounds(v, 0.0, None, strict=True)

    @field_validator("soc_initial", "soc_min")
    @classmethod
    def _soc(cls, v):
        return _check_bounds(v, 0.0, 1.0, strict=False)

    @field_validator("Kt")
    @classmethod
    def _kt(cls, value):
        if value:
            for terrain, axis in value.items():
                if any(x < 0 for x in axis.values):
                    raise ValueError(f"Kt.{terrain}: values must be non-negative forces [N]")
        return value


class PlotsSection(_Section):
    """``[plots]``: options of the figures."""

    soc_query: str | None = Field(None, description="Query drawn in the SoC-along-route plot")


class ScenarioFile(_Section):
    """The whole scenario file (TOML), as parsed; see the docstring of :mod:`scenarios`."""

    name: str | None = None
    description: str | None = None
    vehicle: VehicleSection | None = None
    battery: BatterySection | None = None
    network: NetworkSection
    queries: list[QuerySection] = Field(default_factory=list)
    grid_queries: GridQueriesSection | None = None
    sweep: SweepSection = Field(default_factory=SweepSection)
    plots: PlotsSection = Field(default_factory=PlotsSection)


SWEEP_AXES = {
    "payload_kg": "query",
    "capacity_wh": "battery",
    "soc_initial": "battery",
    "soc_min": "battery",
    "Kt_scale": "vehicle",
    "Kt.*": "vehicle",
    "charger_power_w": "network",
    "charger_power_scale": "network",
    "speed_scale": "network",
    "cruise_speed_mps": "vehicle",
}
"""Sweep axis -> what it changes: the query, the battery, the vehicle or the network."""

AXIS_UNITS = {
    "payload_kg": ("payload", "t", 1e-3),
    "capacity_wh": ("battery capacity", "kWh", 1e-3),
    "soc_initial": ("initial SoC", "%", 100.0),
    "soc_min": ("reserve SoC", "%", 100.0),
    "Kt_scale": ("Kt scale", "-", 1.0),
    "charger_power_w": ("charger power", "kW", 1e-3),
    "charger_power_scale": ("charger power scale", "-", 1.0),
    "speed_scale": ("speed scale", "-", 1.0),
    "cruise_speed_mps": ("cruise speed", "km/h", 3.6),
}
"""Sweep axis -> (what, display unit, factor from SI to the display unit), for the plots."""


def allowed_keys(loc: tuple) -> list[str] | None:
    """Field names of the schema model at key path ``loc`` (for 'unknown key' messages)."""
    model: Any = ScenarioFile
    for part in loc:
        if isinstance(part, int):
            continue
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return None
        info = model.model_fields.get(part)
        if info is None:
            return sorted(model.model_fields)
        ann = info.annotation
        # unwrap Optional / list / dict to the model inside
        for _ in range(4):
            args = [a for a in typing.get_args(ann) if a is not type(None)]
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                break
            if not args:
                break
            ann = args[-1]
        model = ann
    if isinstance(model, type) and issubclass(model, BaseModel):
        return sorted(model.model_fields)
    return None


def error_message(err: dict) -> str:
    """The problem of one pydantic error, phrased for a scenario file.

    Parameters
    ----------
    err : dict
        One entry of ``ValidationError.errors()``.

    Returns
    -------
    str
        ``"unknown key (allowed: ...)"``, ``"required key is missing"`` or pydantic's message
        with the offending value.
    """
    kind = err.get("type", "")
    msg = err.get("msg", "invalid value")
    if kind == "extra_forbidden":
        allowed = allowed_keys(tuple(err["loc"][:-1]))
        extra = f" (allowed: {', '.join(allowed)})" if allowed else ""
        return "unknown key" + extra
    if kind == "missing":
        return "required key is missing"
    for prefix in ("Value error, ", "Assertion failed, "):
        if msg.startswith(prefix):
            msg = msg[len(prefix) :]
    inp = err.get("input")
    if kind not in ("value_error",) and not isinstance(inp, (dict, list)):
        msg = f"{msg}, got {inp!r}"
    return msg
