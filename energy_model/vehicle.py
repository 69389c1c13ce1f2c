"""The vehicle and its battery: one definition for the library, the planner, the command line,
the HTTP API and scenario files.

A vehicle is the calibrated tractive model of Eq. 3.2 of the thesis (``Km``, ``Kv`` and a
flat-ground ``Kt`` per terrain, all referred to the battery through the drivetrain efficiency)
plus what the extended power model of :mod:`energy_model.power` needs on top: mass, drivetrain
and regeneration efficiencies, auxiliary load, the rotating-mass factor, the speed the planner
assumes where an edge gives none, and optionally a default battery. Every field is in SI units
with the unit in its name or documented beside it, finite, and bounded to physically possible
values, so that no interface can feed the physics a NaN, an infinity or an overflow.

Defaults, each chosen once here:

- ``regen_efficiency = 0``: a vehicle that does not state how much braking energy it recovers
  is assumed to recover none. This errs on the safe side for a dispatcher (the planner never
  promises energy that regeneration may not return) and keeps a descent from reading as a free
  recharge.
- ``auxiliary_power_w = 0``: no load besides traction unless stated.
- ``rotating_mass_factor = 1``: no rotating inertia (only the inertial force of trip-energy
  estimates uses it; the planner's edges are at constant speed).
- ``cruise_speed_mps`` and ``battery`` have no default; what needs them says so.

``drivetrain_efficiency`` has no default: it divides the grade force, so a guess would change
every uphill and downhill energy.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from .checks import first_error

__all__ = [
    "Battery",
    "Vehicle",
    "VehicleError",
    "UnknownTerrainError",
    "parse_vehicle",
    "parse_battery",
    "read_vehicle_file",
    "field_error",
    "MAX_TERRAIN_NAME",
]

MAX_TERRAIN_NAME = 100
"""Longest terrain label [characters]."""


class VehicleError(ValueError):
    """A vehicle or battery field is missing, malformed or out of range.

    Attributes
    ----------
    field : str
        Location of the offending field (``"vehicle.Kt.farm_track"``).
    problem : str
        What is wrong with it.
    """

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}" if field else problem)


class UnknownTerrainError(VehicleError, KeyError):
    """A terrain has no ``Kt`` entry in the vehicle."""

    def __init__(self, terrain: str | None, known, field: str = "terrain"):
        self.terrain = terrain
        self.known = tuple(sorted(known))
        if terrain is None:
            problem = f"the vehicle has several Kt terrains ({', '.join(self.known)}): name one"
        else:
            problem = (
                f"terrain {terrain!r} has no Kt in the vehicle (vehicle.Kt has: "
                f"{', '.join(self.known)})"
            )
        super().__init__(field, problem)

    def __str__(self) -> str:  # KeyError would quote the message
        return ValueError.__str__(self)


def field_error(model: str, *problems: tuple[tuple, str, object]) -> ValidationError:
    """A validation error located at fields inside a model, for a model validator to raise.

    A check that needs several fields runs after them, in a model validator, whose errors
    pydantic locates at the model itself; raised from there, this error keeps its own
    locations (below the model's: ``["body", "battery", "soc_initial"]`` over HTTP).

    Parameters
    ----------
    model : str
        Name of the model (the error's title).
    *problems : (loc, message, value)
        Location of an offending field inside the model (``("soc_initial",)``), what is
        wrong with it, and its value.
    """
    details = [
        InitErrorDetails(
            type=PydanticCustomError("value_error", "{message}", {"message": message}),
            loc=tuple(loc),
            input=value,
        )
        for loc, message, value in problems
    ]
    return ValidationError.from_exception_data(model, details)


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class Battery(_Frozen):
    """Usable battery window of a vehicle (``soc`` as a fraction 0-1).

    The start lies at or below the window's top, ``soc_initial <= soc_max``. The planner
    caps the state of charge at ``soc_max`` after every edge (``s' = min(s - e, soc_max *
    C)``), so a start above it would report the charge dropped at the cap as energy drawn;
    such a battery is refused (give ``soc_max >= soc_initial``). A start below the reserve
    ``soc_min`` is a state the plan can represent: the planner answers it as infeasible,
    with the reason.
    """

    capacity_wh: float = Field(ge=1.0, le=1e9, description="Usable capacity [Wh], 1 to 1e9")
    soc_initial: float = Field(ge=0, le=1, description="State of charge at the start [-]")
    soc_min: float = Field(
        0.0, ge=0, le=1, description="Reserve, never crossed, arrival included [-]"
    )
    soc_max: float = Field(
        1.0, ge=0, le=1, description="Charging limit; regeneration above it is lost [-]"
    )

    @model_validator(mode="after")
    def _window(self):
        if self.soc_min > self.soc_max:
            raise ValueError(f"soc_min must not exceed soc_max ({self.soc_min} > {self.soc_max})")
        if self.soc_initial > self.soc_max:
            message = (
                f"soc_initial {self.soc_initial} is above soc_max {self.soc_max}: the model "
                "caps the state of charge at soc_max, so a start above it is not a state the "
                "plan can represent; give soc_max >= soc_initial"
            )
            raise field_error("Battery", (("soc_initial",), message, self.soc_initial))
        return self


class Vehicle(_Frozen):
    """A calibrated vehicle (Eq. 3.2 of the thesis plus the extended model's parameters).

    ``Kv`` and ``Kt`` are battery-referred, i.e. already divided by the drivetrain efficiency
    (``Kv = rho Cd Af / (2 eta)``, ``Kt = f_rl m g / eta``, Eq. 3.2); ``drivetrain_efficiency``
    divides only the grade and inertial forces (see :func:`energy_model.power.drive_force`).
    """

    name: str | None = Field(None, max_length=200, description="Label, for people")
    Km: float = Field(ge=0, le=1e3, description="Copper-loss coefficient [W/N^2]")
    Kv: float = Field(ge=0, le=1e4, description="Aerodynamic coefficient [N s^2/m^2]")
    Kt: dict[str, Annotated[float, Field(ge=0, le=1e7)]] = Field(
        min_length=1,
        max_length=1000,
        description="Flat-ground rolling force of the unladen vehicle divided by drivetrain "
        "efficiency, per terrain label [N]",
    )
    mass_kg: float = Field(gt=0, le=1e6, description="Unladen mass [kg]")
    drivetrain_efficiency: float = Field(
        gt=0, le=1, description="Drivetrain efficiency, dividing grade and inertial forces [-]"
    )
    regen_efficiency: float = Field(
        0.0,
        ge=0,
        le=1,
        description="Share of negative (braking, downhill) power returned to the battery [-]; "
        "0 when not stated: nothing is promised that may not be recovered",
    )
    auxiliary_power_w: float = Field(0.0, ge=0, le=1e7, description="Constant auxiliary load [W]")
    rotating_mass_factor: float = Field(
        1.0, gt=0, le=3, description="Inertial over static mass (trip energy only) [-]"
    )
    cruise_speed_mps: float | None = Field(
        None, ge=0.01, le=100, description="Speed on edges that give none [m/s], 0.01 to 100"
    )
    battery: Battery | None = Field(None, description="Default battery, if a query gives none")

    @field_validator("Kt")
    @classmethod
    def _kt_labels(cls, value: dict[str, float]) -> dict[str, float]:
        # Each force is bounded (0 to 1e7 N) by its type, so that an error is located at
        # vehicle.Kt.<terrain>.
        for terrain in value:
            if not terrain or len(terrain) > MAX_TERRAIN_NAME:
                raise ValueError(
                    f"terrain labels must have 1 to {MAX_TERRAIN_NAME} characters, "
                    f"got {terrain[:40]!r}"
                )
        return value

    def kt(self, terrain: str | None = None) -> float:
        """Flat-ground ``Kt`` of one terrain [N].

        Parameters
        ----------
        terrain : str, optional
            Terrain label; may be omitted when the vehicle has exactly one.

        Raises
        ------
        UnknownTerrainError
            The vehicle has no ``Kt`` for ``terrain`` (or several and none was named).
        """
        return self.Kt[self.single_terrain(terrain)]

    def single_terrain(self, terrain: str | None = None) -> str:
        """The terrain label to use: ``terrain`` if the vehicle has it, else its only one.

        Raises
        ------
        UnknownTerrainError
            ``terrain`` is not a key of ``Kt``, or it is None and ``Kt`` has several.
        """
        if terrain is None:
            if len(self.Kt) == 1:
                return next(iter(self.Kt))
            raise UnknownTerrainError(None, self.Kt)
        if terrain not in self.Kt:
            raise UnknownTerrainError(terrain, self.Kt)
        return terrain

    def tractive(self, terrain: str | None = None):
        """The thesis model of Eq. 3.2 on one terrain (flat ground, no payload).

        Returns
        -------
        energy_model.tractive.TractiveModel
        """
        from .tractive import TractiveModel

        return TractiveModel(Km=self.Km, Kv=self.Kv, Kt=self.Kt[self.single_terrain(terrain)])

    def with_battery(self, battery: Battery | Mapping | None) -> Vehicle:
        """The same vehicle with another default battery."""
        if battery is not None and not isinstance(battery, Battery):
            battery = parse_battery(battery)
        return self.model_copy(update={"battery": battery})

    def physics_key(self) -> str:
        """A canonical string of every field that changes energy (not name nor battery)."""
        return json.dumps(self.model_dump(exclude={"name", "battery"}), sort_keys=True)


def parse_vehicle(data, field: str = "vehicle") -> Vehicle:
    """A :class:`Vehicle` from itself or a JSON object, errors naming the field.

    Parameters
    ----------
    data : Vehicle or mapping
        The vehicle, or its JSON fields.
    field : str
        Location of the vehicle in its document, for the error message.

    Raises
    ------
    VehicleError
        The first problem, located (``"vehicle.Kt.yard: ..."``).
    """
    if isinstance(data, Vehicle):
        return data
    if not isinstance(data, Mapping):
        raise VehicleError(field, f"must be a JSON object, got {type(data).__name__}")
    try:
        return Vehicle.model_validate(dict(data))
    except ValidationError as err:
        location, message = first_error(err, field)
        raise VehicleError(location, message) from None


def parse_battery(data, field: str = "battery") -> Battery:
    """A :class:`Battery` from itself or a JSON object, errors naming the field."""
    if isinstance(data, Battery):
        return data
    if not isinstance(data, Mapping):
        raise VehicleError(field, f"must be a JSON object, got {type(data).__name__}")
    try:
        return Battery.model_validate(dict(data))
    except ValidationError as err:
        location, message = first_error(err, field)
        raise VehicleError(location, message) from None


def read_vehicle_file(path) -> tuple[Vehicle, float | None]:
    """Read a vehicle JSON file: a vehicle, or a full calibration result holding one.

    Parameters
    ----------
    path : str or path-like
        JSON file with the vehicle's fields, or a calibration result ``{"vehicle": {...},
        "gnss_speed_scale": ..., ...}`` as ``evplan calibrate --json`` prints it.

    Returns
    -------
    (Vehicle, float or None)
        The vehicle and the calibration's ``gnss_speed_scale`` (None for a bare vehicle).

    Raises
    ------
    VehicleError
        The file cannot be read or a field is wrong (the message names the file and field).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise VehicleError(str(path), "vehicle file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise VehicleError(str(path), f"cannot read vehicle file: {exc}") from None
    except json.JSONDecodeError as exc:
        raise VehicleError(str(path), f"not valid JSON: {exc}") from None
    scale = None
    if isinstance(data, dict) and isinstance(data.get("vehicle"), dict):
        raw_scale = data.get("gnss_speed_scale")
        if raw_scale is not None:
            if isinstance(raw_scale, bool) or not isinstance(raw_scale, (int, float)):
                raise VehicleError(
                    f"{path}: gnss_speed_scale", f"must be a number, got {raw_scale!r}"
                )
            scale = float(raw_scale)
        data = data["vehicle"]
    try:
        return parse_vehicle(data), scale
    except VehicleError as err:
        raise VehicleError(f"{path}: {err.field}", err.problem) from None
