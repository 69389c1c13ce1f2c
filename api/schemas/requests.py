"""Request models of the HTTP API (what clients send).

Vehicles and batteries are :class:`energy_model.vehicle.Vehicle` and
:class:`energy_model.vehicle.Battery`; what a calibration needs besides the fitted parameters
(:data:`VehicleBase`) is derived from ``Vehicle``'s own fields, so the bounds and defaults are
those of the one vehicle definition.

Every number is a :data:`planner.models.Number` (a finite JSON number; a string such as
``"5"`` or a boolean is refused: 422 "Input should be a valid number" at the field) or a
:data:`planner.models.Integer`, and every model refuses unknown keys.
"""

from __future__ import annotations

import copy
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)

from energy_model.vehicle import Battery, Vehicle
from planner.models import MAX_DWELL_S, MAX_ID_LENGTH, MAX_VIA, Integer, NetworkSpec, Number

__all__ = [
    "ID_PATTERN",
    "EXAMPLE_NETWORK",
    "EXAMPLE_VEHICLE",
    "json_body",
    "DocId",
    "CALIBRATED_FIELDS",
    "CalibrationRequest",
    "CalibrationTrial",
    "EstimateRequest",
    "ObservationRequest",
    "ObservationRecordIn",
    "RouteRequest",
    "TraceIn",
    "VehicleBase",
]

#: Ids of stored documents: 1-128 characters, letters, digits, ``.``, ``_`` and ``-``.
ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$"
DocId = Annotated[str, Field(pattern=ID_PATTERN, description="Stored document id")]

#: Most samples a JSON trace may hold (the service's ``max_trace_points`` may be lower).
MAX_TRACE_SAMPLES = 1_000_000


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid")


#: The README's tractor (stored as ``tractor``), for the examples of the request models.
EXAMPLE_VEHICLE = {
    "Km": 2.78e-5,
    "Kv": 1.946,
    "Kt": {"yard": 738.4, "farm_track": 1661.4, "paddock": 3322.8},
    "mass_kg": 3200.0,
    "drivetrain_efficiency": 0.85,
    "regen_efficiency": 0.5,
    "auxiliary_power_w": 800.0,
    "cruise_speed_mps": 5.0,
    "battery": {"capacity_wh": 22000.0, "soc_initial": 0.8, "soc_min": 0.1, "soc_max": 1.0},
}

#: A two-node network in local metres with a charger, for the examples.
EXAMPLE_NETWORK = {
    "nodes": [
        {"id": "shed", "x_m": 0.0, "y_m": 0.0, "elevation_m": 0.0},
        {"id": "paddock", "x_m": 800.0, "y_m": 0.0, "elevation_m": 4.0},
    ],
    "edges": [
        {"source": "shed", "target": "paddock", "length_m": 800.0, "terrain": "farm_track"},
        {"source": "paddock", "target": "shed", "length_m": 800.0, "terrain": "farm_track"},
    ],
    "chargers": [{"node": "shed", "power_w": 22000.0}],
}


def _example_trace(n: int = 30) -> dict:
    """A straight run north at about 5 m/s, 1 Hz, as the JSON trace model."""
    return {
        "time_s": [float(k) for k in range(n)],
        "lat_deg": [round(-23.0 + 4.5e-5 * k, 7) for k in range(n)],
        "lon_deg": [120.0] * n,
    }


def _one_of(*pairs: tuple[str, str]) -> dict:
    """JSON Schema: for each pair exactly one of the two fields (what the model enforces)."""
    return {
        "allOf": [
            {"oneOf": [{"required": [a]}, {"required": [b]}], "not": {"required": [a, b]}}
            for a, b in pairs
        ]
    }


def json_body(model: type[BaseModel]) -> dict:
    """``openapi_extra`` of an operation that reads ``model`` as its JSON body itself (parsed
    once, in the worker pool): the request body refers to the model's component."""
    ref = {"$ref": f"#/components/schemas/{model.__name__}"}
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": ref}}}}


def _exactly_one(model, a: str, b: str) -> None:
    if (getattr(model, a) is None) == (getattr(model, b) is None):
        raise ValueError(f"give exactly one of {a} and {b}")


# --------------------------------------------------------------------------------------------
# routes
# --------------------------------------------------------------------------------------------
class RouteRequest(_Request):
    """The planner's query, with the network and the vehicle inline or by stored id:
    exactly one of ``network`` / ``network_id`` and one of ``vehicle`` / ``vehicle_id``."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            **_one_of(("network", "network_id"), ("vehicle", "vehicle_id")),
            "examples": [
                {
                    "network": EXAMPLE_NETWORK,
                    "vehicle": EXAMPLE_VEHICLE,
                    "origin": "shed",
                    "destination": "paddock",
                    "objective": "time",
                    "payload_kg": 500.0,
                },
                {
                    "network_id": "farm",
                    "vehicle_id": "tractor",
                    "battery": {
                        "capacity_wh": 22000.0,
                        "soc_initial": 0.15,
                        "soc_min": 0.1,
                        "soc_max": 1.0,
                    },
                    "origin": "home_paddock",
                    "destination": "far_paddock",
                    "objective": "time",
                    "payload_kg": 500.0,
                },
            ],
        },
    )

    network: NetworkSpec | None = Field(None, description="Inline network (or give network_id)")
    network_id: DocId | None = Field(None, description="Id of a stored network")
    vehicle: Vehicle | None = Field(None, description="Inline vehicle (or give vehicle_id)")
    vehicle_id: DocId | None = Field(None, description="Id of a stored vehicle")
    battery: Battery | None = Field(None, description="Battery; the vehicle's own if absent")
    origin: str = Field(min_length=1, max_length=200, description="Origin node id")
    destination: str = Field(min_length=1, max_length=200, description="Destination node id")
    objective: Literal["time", "energy"] = "time"
    payload_kg: Number = Field(0.0, ge=0, le=1e7, description="Payload [kg], at most 1e7")
    via: list[Annotated[str, Field(min_length=1, max_length=MAX_ID_LENGTH)]] = Field(
        default_factory=list, max_length=MAX_VIA, description="Stops visited in order (a job)"
    )
    dwell_s: list[Annotated[Number, Field(ge=0, le=MAX_DWELL_S)]] | None = Field(
        None, max_length=MAX_VIA, description="Standing time at each via stop [s]"
    )

    @model_validator(mode="after")
    def _one_network_one_vehicle(self):
        _exactly_one(self, "network", "network_id")
        _exactly_one(self, "vehicle", "vehicle_id")
        if self.dwell_s is not None and len(self.dwell_s) != len(self.via):
            raise ValueError(f"dwell_s: one value per via stop ({len(self.via)})")
        return self


# --------------------------------------------------------------------------------------------
# traces, estimates, observations
# --------------------------------------------------------------------------------------------
class TraceIn(_Request):
    """A GNSS trace: sample times and WGS84 positions, times strictly increasing.

    Every array present has as many samples as ``time_s`` (at most 1,000,000; the service's
    ``max_trace_points`` may be lower: 413)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "description": "A GNSS trace. Every array present must have exactly as many "
            "samples as time_s (equal lengths; checked, 422 naming the array), time_s "
            "strictly increasing."
        },
    )

    time_s: list[Annotated[Number, Field(ge=-1e11, le=1e11)]] = Field(
        min_length=2,
        max_length=MAX_TRACE_SAMPLES,
        description="Sample times [s], strictly increasing, |t| <= 1e11",
    )
    lat_deg: list[Annotated[Number, Field(ge=-90, le=90)]] = Field(
        max_length=MAX_TRACE_SAMPLES, description="Latitude [deg]"
    )
    lon_deg: list[Annotated[Number, Field(ge=-180, le=180)]] = Field(
        max_length=MAX_TRACE_SAMPLES, description="Longitude [deg]"
    )
    elevation_m: list[Annotated[Number, Field(ge=-1e5, le=1e5)]] | None = Field(
        None, max_length=MAX_TRACE_SAMPLES, description="Height [m], |h| <= 1e5"
    )
    power_w: list[Annotated[Number, Field(ge=-1e9, le=1e9)]] | None = Field(
        None,
        max_length=MAX_TRACE_SAMPLES,
        description="Measured electrical power, if monitored [W], |P| <= 1e9",
    )
    speed_mps: list[Annotated[Number, Field(ge=0, le=1e3)]] | None = Field(
        None,
        max_length=MAX_TRACE_SAMPLES,
        description="An independent speed over ground (on-board / CAN, a receiver's Doppler "
        'speed), if logged [m/s]; used by calibrations with speed_source "speed" and by '
        'estimates with auto_q "speed" (to choose Q), ignored by observations',
    )
    name: str = Field("", max_length=200)

    @model_validator(mode="after")
    def _shape(self):
        n = len(self.time_s)
        for label in ("lat_deg", "lon_deg", "elevation_m", "power_w", "speed_mps"):
            values = getattr(self, label)
            if values is not None and len(values) != n:
                raise ValueError(f"{label} has {len(values)} samples, time_s has {n}")
        t = self.time_s
        for i in range(1, n):
            if not t[i] > t[i - 1]:
                raise ValueError(
                    f"time_s must be strictly increasing (time_s[{i}] = {t[i]} follows {t[i - 1]})"
                )
        return self


Method = Literal["proposed", "two_point", "unbiased"]
AutoQ = Literal["noise", "speed"]


class EstimateRequest(_Request):
    """A trace and a vehicle: estimate power and trip energy from positions alone; exactly
    one of ``vehicle`` / ``vehicle_id``."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            **_one_of(("vehicle", "vehicle_id")),
            "examples": [
                {
                    "trace": _example_trace(),
                    "vehicle": EXAMPLE_VEHICLE,
                    "terrain": "farm_track",
                    "include_series": False,
                }
            ],
        },
    )

    trace: TraceIn
    vehicle: Vehicle | None = Field(None, description="Inline vehicle (or give vehicle_id)")
    vehicle_id: DocId | None = Field(None, description="Id of a stored vehicle")
    terrain: str | None = Field(
        None,
        min_length=1,
        max_length=100,
        description="Which vehicle.Kt entry applies; needed when the vehicle has several",
    )
    method: Method = Field("proposed", description="Velocity estimator")
    Q: Integer | None = Field(
        None, ge=1, le=200, description="Queue size; chosen from the trace if absent (auto_q)"
    )
    auto_q: AutoQ = Field(
        "noise",
        description='How Q is chosen when absent: "noise" (from the noise estimate of the '
        'positions alone, the default) or "speed" (the queue whose speed is closest, RMS at '
        "the queue centre, to the trace's independent speed_mps channel: an on-board speed, "
        "or for NMEA uploads the receiver's RMC speed over ground; needs that channel, not "
        'with Q, nor with method "two_point", whose Q is 1)',
    )
    speed_scale: Number = Field(
        1.0,
        gt=0.5,
        lt=2.0,
        description="Factor mapping GNSS speeds (and accelerations, distance) onto the speed "
        "scale the vehicle was calibrated on: a calibration's gnss_speed_scale (on-board per "
        "GNSS distance of its trips); 1 leaves them [-]",
    )
    include_series: bool = Field(True, description="Return the per-sample series")

    @model_validator(mode="after")
    def _one_vehicle(self):
        _exactly_one(self, "vehicle", "vehicle_id")
        return self

    @field_validator("auto_q")
    @classmethod
    def _auto_q_alone(cls, value, info: ValidationInfo):
        # method and Q are declared (so validated) before auto_q
        if value == "speed" and info.data.get("Q") is not None:
            raise ValueError(
                f'auto_q "speed" chooses Q from the speed_mps channel: give Q='
                f'{info.data["Q"]} or auto_q "speed", not both'
            )
        if value == "speed" and info.data.get("method") == "two_point":
            raise ValueError('auto_q "speed" chooses Q, but method "two_point" has Q = 1')
        return value


class ObservationRecordIn(_Request):
    """Per-edge statistics of traversals (``evplan fleet observe``; the record format of
    ``planner.observations.ObservationStore.to_records``), merged exactly."""

    source: str = Field(min_length=1, max_length=128)
    target: str = Field(min_length=1, max_length=128)
    payload_class: Integer = Field(ge=0, le=1_000_000)
    payload_bin_kg: Number = Field(250.0, gt=0, le=1e7)
    count: Integer = Field(ge=1, le=10**12)
    mean_energy_wh: Number = Field(
        ge=-1e9,
        le=1e9,
        description="Mean battery energy of a traversal [Wh]; physically bounded by the edge "
        "(api.services.observations.energy_bounds_wh)",
    )
    m2_wh2: Number = Field(0.0, ge=0, le=1e30)


class ObservationRequest(_Request):
    """GNSS traces of traversals of a stored network, to update per-edge consumption; or
    per-edge statistics already computed from traversals (``records``): exactly one of
    ``traces`` / ``records``, and with traces exactly one of ``vehicle`` / ``vehicle_id``."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            **_one_of(("traces", "records")),
            "examples": [
                {"traces": [_example_trace()], "vehicle_id": "tractor", "payload_kg": 0.0}
            ],
        },
    )

    traces: list[TraceIn] | None = Field(None, min_length=1, max_length=1000)
    records: list[ObservationRecordIn] | None = Field(
        None, min_length=1, max_length=1_000_000, description="Per-edge statistics (no vehicle)"
    )
    vehicle: Vehicle | None = Field(None, description="Inline vehicle (or give vehicle_id)")
    vehicle_id: DocId | None = Field(None, description="Id of a stored vehicle")
    payload_kg: Number = Field(0.0, ge=0, le=1e7, description="Payload [kg], at most 1e7")

    @model_validator(mode="after")
    def _one_vehicle(self):
        _exactly_one(self, "traces", "records")
        if self.traces is not None:
            _exactly_one(self, "vehicle", "vehicle_id")
        return self


# --------------------------------------------------------------------------------------------
# calibrations
# --------------------------------------------------------------------------------------------
class CalibrationTrial(_Request):
    """One trial with electrical monitoring, reduced to its means."""

    mean_speed_mps: Number = Field(gt=0, le=1000, description="Mean speed [m/s]")
    mean_power_w: Number = Field(ge=-1e9, le=1e9, description="Mean electrical power [W]")
    terrain: str = Field(min_length=1, max_length=100, description="Terrain label")


#: The tractive parameters a calibration identifies (Eq. 3.2); every other field of
#: :class:`energy_model.vehicle.Vehicle` is in :data:`VehicleBase`.
CALIBRATED_FIELDS = ("Km", "Kv", "Kt")

VehicleBase = create_model(
    "VehicleBase",
    __config__=Vehicle.model_config,
    __doc__="What a calibration cannot identify, needed to store the result as a vehicle: "
    "every field of Vehicle except Km, Kv and Kt, with the same bounds and defaults.",
    **{
        name: (field.annotation, copy.copy(field))
        for name, field in Vehicle.model_fields.items()
        if name not in CALIBRATED_FIELDS
    },
)


class CalibrationRequest(_Request):
    """Trials with electrical monitoring -> vehicle parameters with confidence intervals.

    Either ``trials``: per-trial means, fitted to Eq. 3.2 (shared ``Km``, ``Kv``, a ``Kt`` per
    terrain) by non-linear least squares; or ``series``: recorded drives with a ``power_w``
    channel, fitted to the extended model (acceleration, grade, regeneration, auxiliary load)
    with speed from the positions (``speed_source="gnss"``) or from each drive's own
    ``speed_mps`` channel (``speed_source="speed"``, the on-board speed: no errors in
    variables); ``vehicle.mass_kg`` is then required (mass is not identifiable apart from the
    drivetrain efficiency) and ``terrain`` labels the one ``Kt``.

    With trials, ``fallback_Km`` [W/N^2] is the copper-loss coefficient to fall back on when
    the trials do not identify ``Km`` (few distinct speeds per terrain): the full fit is
    restarted from the fit at that ``Km``, and if it fails again ``Km`` is held fixed there
    and ``Kv``, ``Kt`` fitted (:func:`energy_model.identification.identify_with_fallback`;
    the answer's ``note`` says which, ``fixed`` holds a fixed ``Km``). There is no default:
    without it such trials answer 422 at ``fallback_Km``.
    """

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            **_one_of(("trials", "series")),
            "examples": [
                {
                    "trials": [
                        {"mean_speed_mps": v, "mean_power_w": p, "terrain": t}
                        for t, kt in (("yard", 738.4), ("farm_track", 1661.4))
                        for v in (1.0, 2.0, 3.0, 4.0)
                        for p in [
                            round(2.78e-5 * (1.946 * v * v + kt) ** 2 + (1.946 * v * v + kt) * v, 3)
                        ]  # fmt: skip
                    ]
                }
            ],
        },
    )

    trials: list[CalibrationTrial] | None = Field(None, min_length=3, max_length=10000)
    series: list[TraceIn] | None = Field(None, min_length=1, max_length=50)
    terrain: str = Field(
        "road", min_length=1, max_length=100, description="Terrain label of Kt with series"
    )
    speed_source: Literal["gnss", "speed"] = Field(
        "gnss",
        description='With series: speed and acceleration from the positions ("gnss") or from '
        "every series' speed_mps channel (\"speed\", the vehicle's own speed)",
    )
    fallback_Km: Number | None = Field(
        None,
        ge=0,
        le=1e3,
        description="With trials: copper-loss coefficient to fall back on when the trials do "
        "not identify Km; the fit restarts from it, else holds Km fixed at it [W/N^2]",
    )
    store_as: DocId | None = Field(None, description="Store the result as this vehicle id")
    vehicle: VehicleBase | None = Field(
        None,
        description="Mass, efficiencies etc. of the vehicle; required with store_as or series",
    )

    @model_validator(mode="after")
    def _consistent(self):
        _exactly_one(self, "trials", "series")
        if self.store_as is not None and self.vehicle is None:
            raise ValueError("store_as needs vehicle (mass_kg, drivetrain_efficiency, ...)")
        if self.series is not None:
            if self.vehicle is None:
                raise ValueError("series needs vehicle (at least mass_kg)")
            if self.fallback_Km is not None:
                raise ValueError("fallback_Km applies to trials; series fit Km with the rest")
            for i, tr in enumerate(self.series):
                if tr.power_w is None:
                    raise ValueError(f"series[{i}] has no power_w: the fit needs measured power")
            if self.speed_source == "speed":
                for i, tr in enumerate(self.series):
                    if tr.speed_mps is None:
                        raise ValueError(
                            f"series[{i}].speed_mps is missing: speed_source 'speed' needs "
                            "the vehicle's speed channel in every series"
                        )
        elif self.speed_source == "speed":
            raise ValueError(
                "speed_source 'speed' applies to series; trials carry their mean speeds"
            )
        return self
