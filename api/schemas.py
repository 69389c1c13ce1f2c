"""Request and response models of the HTTP API, split by direction.

The planner's own models (:mod:`planner.models`) are reused for the formats the planner issue
defines (network, vehicle, battery, answer); everything else the service adds lives here.
Units are in the field names; ``soc`` is a fraction 0-1.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from planner.models import Answer, Battery, NetworkSpec, Vehicle

__all__ = [
    "ID_PATTERN",
    "Answer",
    "CalibrationRequest",
    "CalibrationResponse",
    "CalibrationTrial",
    "Deleted",
    "ErrorBody",
    "ErrorItem",
    "EstimateRequest",
    "EstimateResponse",
    "EstimateSeries",
    "Health",
    "NetworkDocument",
    "NetworkInfo",
    "NetworkPage",
    "NetworkPut",
    "ObservationRequest",
    "ObservationResponse",
    "ObservationsDocument",
    "RouteRequest",
    "TraceIn",
    "VehicleBase",
    "VehicleDocument",
    "VehiclePage",
]

#: Ids of stored documents: 1-128 characters, letters, digits, ``.``, ``_`` and ``-``.
ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$"
DocId = Annotated[str, Field(pattern=ID_PATTERN, description="Stored document id")]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid")


# --------------------------------------------------------------------------------------------
# errors and health
# --------------------------------------------------------------------------------------------
class ErrorItem(BaseModel):
    """One problem: where (``loc``, a path into the request) and what (``msg``)."""

    loc: list[str | int] = Field(description='Path of the offending input, e.g. ["body", "origin"]')
    msg: str = Field(description="What is wrong")
    type: str = Field(description="Machine-readable kind of problem")


class ErrorBody(BaseModel):
    """The body of every error response (4xx)."""

    detail: list[ErrorItem]


class Health(BaseModel):
    status: Literal["ok"]
    version: str
    database: str = Field(description='"sqlite" file or "memory"')


# --------------------------------------------------------------------------------------------
# routes
# --------------------------------------------------------------------------------------------
class RouteRequest(_Request):
    """The planner's query, with the network and the vehicle inline or by stored id."""

    network: NetworkSpec | None = Field(None, description="Inline network (or give network_id)")
    network_id: DocId | None = Field(None, description="Id of a stored network")
    vehicle: Vehicle | None = Field(None, description="Inline vehicle (or give vehicle_id)")
    vehicle_id: DocId | None = Field(None, description="Id of a stored vehicle")
    battery: Battery | None = Field(None, description="Battery; the vehicle's own if absent")
    origin: str = Field(min_length=1, description="Origin node id")
    destination: str = Field(min_length=1, description="Destination node id")
    objective: Literal["time", "energy"] = "time"
    payload_kg: float = Field(0.0, ge=0, allow_inf_nan=False, description="Payload [kg]")

    @model_validator(mode="after")
    def _exactly_one(self):
        if (self.network is None) == (self.network_id is None):
            raise ValueError("give exactly one of network and network_id")
        if (self.vehicle is None) == (self.vehicle_id is None):
            raise ValueError("give exactly one of vehicle and vehicle_id")
        return self


# --------------------------------------------------------------------------------------------
# stored networks and vehicles
# --------------------------------------------------------------------------------------------
class _Stored(BaseModel):
    id: str
    version: int = Field(description="1 on creation, +1 on every replacement")
    created_at: float = Field(description="Unix time of creation [s]")
    updated_at: float = Field(description="Unix time of the last write [s]")


class NetworkInfo(_Stored):
    nodes: int = Field(description="Number of nodes")
    edges: int = Field(description="Number of directed edges")
    chargers: int = Field(description="Number of chargers")


class NetworkPut(NetworkInfo):
    created: bool = Field(description="True if the id was new")


class NetworkDocument(NetworkInfo):
    network: NetworkSpec


class _Page(BaseModel):
    total: int = Field(description="Number of stored documents")
    limit: int
    offset: int
    next_offset: int | None = Field(description="Offset of the next page; null on the last page")


class NetworkPage(_Page):
    items: list[NetworkInfo]


class Deleted(BaseModel):
    id: str
    deleted: Literal[True]


class VehicleDocument(_Stored):
    vehicle: Vehicle
    created: bool | None = Field(None, description="On PUT: true if the id was new")


class VehiclePage(_Page):
    items: list[VehicleDocument]


# --------------------------------------------------------------------------------------------
# traces, estimates, observations
# --------------------------------------------------------------------------------------------
class TraceIn(_Request):
    """A GNSS trace: sample times and WGS84 positions, same length, times strictly increasing."""

    time_s: list[Finite] = Field(min_length=2, description="Sample times [s], strictly increasing")
    lat_deg: list[Annotated[float, Field(ge=-90, le=90)]] = Field(description="Latitude [deg]")
    lon_deg: list[Annotated[float, Field(ge=-180, le=180)]] = Field(description="Longitude [deg]")
    elevation_m: list[Finite] | None = Field(None, description="Height [m]")
    power_w: list[Finite] | None = Field(
        None, description="Measured electrical power, if monitored [W]"
    )
    speed_mps: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]] | None = Field(
        None,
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
    """A trace and a vehicle: estimate power and trip energy from positions alone."""

    trace: TraceIn
    vehicle: Vehicle | None = Field(None, description="Inline vehicle (or give vehicle_id)")
    vehicle_id: DocId | None = Field(None, description="Id of a stored vehicle")
    terrain: str | None = Field(
        None,
        min_length=1,
        description="Which vehicle.Kt entry applies; needed when the vehicle has several",
    )
    method: Method = Field("proposed", description="Velocity estimator")
    Q: int | None = Field(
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
    speed_scale: float = Field(
        1.0,
        gt=0.5,
        lt=2.0,
        allow_inf_nan=False,
        description="Factor mapping GNSS speeds (and accelerations, distance) onto the speed "
        "scale the vehicle was calibrated on: a calibration's gnss_speed_scale (on-board per "
        "GNSS distance of its trips); 1 leaves them [-]",
    )
    include_series: bool = Field(True, description="Return the per-sample series")

    @model_validator(mode="after")
    def _one_vehicle(self):
        if (self.vehicle is None) == (self.vehicle_id is None):
            raise ValueError("give exactly one of vehicle and vehicle_id")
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


class EstimateSeries(BaseModel):
    time_s: list[float | None] = Field(description="Sample times [s]")
    speed_mps: list[float | None] = Field(description="Estimated speed [m/s]")
    power_w: list[float | None] = Field(description="Instantaneous power consumption (IPC) [W]")


class EstimateResponse(BaseModel):
    energy_wh: float | None = Field(description="Trip energy [Wh]")
    average_power_w: float | None = Field(description="Average power [W]")
    duration_s: float | None = Field(description="Duration covered by the estimate [s]")
    distance_m: float | None = Field(description="Distance travelled [m]")
    Q: int = Field(description="Queue size used")
    q_rule: Literal["given", "noise", "speed", "none"] = Field(
        description='How Q was chosen: "given" (the request\'s Q, or Q = 1 of two_point), '
        '"noise" (auto_q "noise"), "speed" (auto_q "speed", against the speed_mps channel) '
        'or "none" (a trace that never moves: no queue was needed)'
    )
    noise_sigma_m: float | None = Field(
        description="Positioning noise estimated from the trace [m]"
    )
    method: str
    points: int = Field(description="Number of trace samples")
    speed_scale: float = Field(1.0, description="Speed factor applied to the GNSS kinematics [-]")
    series: EstimateSeries | None = None


class ObservationRequest(_Request):
    """GNSS traces of traversals of a stored network, to update per-edge consumption."""

    traces: list[TraceIn] = Field(min_length=1)
    vehicle: Vehicle | None = Field(None, description="Inline vehicle (or give vehicle_id)")
    vehicle_id: DocId | None = Field(None, description="Id of a stored vehicle")
    payload_kg: float = Field(0.0, ge=0, allow_inf_nan=False, description="Payload [kg]")

    @model_validator(mode="after")
    def _one_vehicle(self):
        if (self.vehicle is None) == (self.vehicle_id is None):
            raise ValueError("give exactly one of vehicle and vehicle_id")
        return self


class ObservationResponse(BaseModel):
    network_id: str
    traversals: int = Field(description="Edge traversals recorded from these traces")
    edges_updated: int = Field(description="Distinct directed edges updated")
    energy_wh: float = Field(description="Energy of the recorded traversals [Wh]")
    version: int = Field(description="Version of the network's observation record")


class ObservationsDocument(BaseModel):
    network_id: str
    version: int
    updated_at: float
    records: list[dict[str, Any]] = Field(description="Per-edge running means with counts")


# --------------------------------------------------------------------------------------------
# calibrations
# --------------------------------------------------------------------------------------------
class CalibrationTrial(_Request):
    """One trial with electrical monitoring, reduced to its means."""

    mean_speed_mps: float = Field(
        gt=0, le=1000, allow_inf_nan=False, description="Mean speed [m/s]"
    )
    mean_power_w: float = Field(
        ge=-1e9, le=1e9, allow_inf_nan=False, description="Mean electrical power [W]"
    )
    terrain: str = Field(min_length=1, max_length=100, description="Terrain label")


class VehicleBase(_Request):
    """What a calibration cannot identify, needed to store the result as a vehicle."""

    name: str | None = None
    mass_kg: float = Field(gt=0, allow_inf_nan=False, description="Unladen mass [kg]")
    drivetrain_efficiency: float = Field(gt=0, le=1, description="Drivetrain efficiency [-]")
    regen_efficiency: float = Field(
        0.0, ge=0, le=1, description="Share of negative power recovered"
    )
    auxiliary_power_w: float = Field(
        0.0, ge=0, allow_inf_nan=False, description="Auxiliary load [W]"
    )
    cruise_speed_mps: float | None = Field(None, gt=0, allow_inf_nan=False)
    battery: Battery | None = None


class CalibrationRequest(_Request):
    """Trials with electrical monitoring -> vehicle parameters with confidence intervals.

    Either ``trials``: per-trial means, fitted to Eq. 3.2 (shared ``Km``, ``Kv``, a ``Kt`` per
    terrain) by non-linear least squares; or ``series``: recorded drives with a ``power_w``
    channel, fitted to the extended model (acceleration, grade, regeneration, auxiliary load)
    with speed from the positions (``speed_source="gnss"``) or from each drive's own
    ``speed_mps`` channel (``speed_source="speed"``, the on-board speed: no errors in
    variables); ``vehicle.mass_kg`` is then required (mass is not identifiable apart from the
    drivetrain efficiency) and ``terrain`` labels the one ``Kt``.
    """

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
    store_as: DocId | None = Field(None, description="Store the result as this vehicle id")
    vehicle: VehicleBase | None = Field(
        None,
        description="Mass, efficiencies etc. of the vehicle; required with store_as or series",
    )

    @model_validator(mode="after")
    def _consistent(self):
        if (self.trials is None) == (self.series is None):
            raise ValueError("give exactly one of trials and series")
        if self.store_as is not None and self.vehicle is None:
            raise ValueError("store_as needs vehicle (mass_kg, drivetrain_efficiency, ...)")
        if self.series is not None:
            if self.vehicle is None:
                raise ValueError("series needs vehicle (at least mass_kg)")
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


class CalibrationResponse(BaseModel):
    Km: float = Field(description="Copper-loss coefficient [W/N^2]")
    Kv: float = Field(description="Aerodynamic coefficient [N s^2/m^2]")
    Kt: dict[str, float] = Field(description="Flat-ground force per terrain [N]")
    confidence_intervals: dict[str, list[float | None]] = Field(
        description='95 % intervals [low, high] by parameter ("Km", "Kv", "Kt[terrain]")'
    )
    residuals_w: list[float | None] = Field(
        description="Fit residual per trial [W] (empty with series)"
    )
    method: Literal["means", "series"] = Field("means", description="Which data were fitted")
    speed_source: Literal["gnss", "speed"] | None = Field(
        None,
        description='With series: where speed came from ("gnss" positions or the "speed" '
        "channel); null with trials",
    )
    parameters: dict[str, float | None] | None = Field(
        None, description="With series: every fitted parameter, in model units"
    )
    identifiability: dict[str, str] | None = Field(
        None, description="With series: what each parameter can and cannot be told apart from"
    )
    residual_rms_w: float | None = Field(None, description="RMS of model minus measured power [W]")
    gnss_speed_scale: float | None = Field(
        None,
        description='With series and speed_source "speed": on-board per GNSS distance of the '
        "drives, the speed_scale to estimate with from positions [-]",
    )
    trials: int
    vehicle: Vehicle | None = Field(None, description="The calibrated vehicle, if a base was given")
    vehicle_id: str | None = None
    version: int | None = Field(None, description="Version of the stored vehicle")
