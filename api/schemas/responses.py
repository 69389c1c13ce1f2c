"""Response models of the HTTP API (what the service answers).

A route answer is the planner's :class:`planner.models.Answer`, a stored vehicle an
:class:`energy_model.vehicle.Vehicle`.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from energy_model.vehicle import Vehicle
from planner.models import Answer, ChargingStop, NetworkSpec

__all__ = [
    "Answer",
    "RouteAnswer",
    "CalibrationResponse",
    "Deleted",
    "ErrorBody",
    "ErrorItem",
    "EstimateResponse",
    "EstimateSeries",
    "Health",
    "Readiness",
    "NetworkDocument",
    "NetworkInfo",
    "NetworkPage",
    "NetworkPut",
    "ObservationResponse",
    "ObservationsDocument",
    "VehicleDocument",
    "VehiclePage",
]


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
    version: str = Field(description="Version of the installed evplan package")
    api_version: str = Field(description="Version of the HTTP API (the /v1 paths)")
    database: str = Field(description='"sqlite" file, "memory" or "postgresql"')
    instance: str = Field(
        description="The server process that answered, host:pid (with --workers N, one of N)"
    )


class Readiness(BaseModel):
    ready: bool = Field(description="The planner's kernels are compiled")
    warm_up_s: float | None = Field(None, description="Time the warm-up took [s], once done")
    detail: str = Field(description='"ready", "warming up" or why the warm-up failed')


# --------------------------------------------------------------------------------------------
# stored networks and vehicles
# --------------------------------------------------------------------------------------------
class _Stored(BaseModel):
    id: str
    version: int = Field(description="1 on creation, +1 on every replacement")
    created_at: float = Field(description="Unix time of creation [s]")
    updated_at: float = Field(description="Unix time of the last write [s]")


class _Page(BaseModel):
    total: int = Field(description="Number of stored documents")
    limit: int
    offset: int
    next_offset: int | None = Field(description="Offset of the next page; null on the last page")


class Deleted(BaseModel):
    id: str
    deleted: Literal[True]


class NetworkInfo(_Stored):
    nodes: int = Field(description="Number of nodes")
    edges: int = Field(description="Number of directed edges")
    chargers: int = Field(description="Number of chargers")


class NetworkPut(NetworkInfo):
    created: bool = Field(description="True if the id was new")


class NetworkDocument(NetworkInfo):
    network: NetworkSpec


class NetworkPage(_Page):
    items: list[NetworkInfo]


class VehicleDocument(_Stored):
    vehicle: Vehicle | None = Field(
        description="The stored vehicle; null only in a list item whose stored body is no "
        "longer a valid vehicle (then problem says why)"
    )
    created: bool | None = Field(None, description="On PUT: true if the id was new")
    problem: str | None = Field(
        None,
        description="In a list: why the stored body is not a valid vehicle any more (stored "
        "by an older version); PUT it again to repair it",
    )


class VehiclePage(_Page):
    items: list[VehicleDocument]


# --------------------------------------------------------------------------------------------
# routes
# --------------------------------------------------------------------------------------------
class RouteStop(ChargingStop):
    model_config = ConfigDict(allow_inf_nan=False)

    energy_wh: float = Field(ge=0, description="Energy added [Wh]")
    duration_s: float = Field(ge=0, description="Charging time [s]")
    soc_arrival: float = Field(ge=0, le=1, description="SoC on arrival [-]")
    soc_departure: float = Field(ge=0, le=1, description="SoC on departure [-]")


class RouteAnswer(Answer):
    """The planner's :class:`planner.models.Answer` as the service answers it: every figure
    finite, and a feasible answer has its energy, times and final SoC (each finite, times
    non-negative, SoC in 0-1). That the SoC obeys the battery's reserve is checked by
    :func:`api.services.planning.checked_answer`, which knows the battery."""

    model_config = ConfigDict(allow_inf_nan=False)

    charging_stops: list[RouteStop] = Field(default_factory=list)
    energy_wh: float | None = Field(None, description="Energy drawn from the battery [Wh]")
    drive_time_s: float | None = Field(None, ge=0, description="Driving time [s]")
    charge_time_s: float | None = Field(None, ge=0, description="Charging time [s]")
    total_time_s: float | None = Field(None, ge=0, description="Driving plus charging [s]")
    soc_final: float | None = Field(None, ge=0, le=1, description="SoC on arrival [-]")
    extra_start_energy_wh: float | None = Field(
        None, ge=0, description="When short of energy: least extra start energy that would do [Wh]"
    )

    @model_validator(mode="after")
    def _feasible_has_figures(self):
        if self.feasible:
            for name in ("energy_wh", "drive_time_s", "charge_time_s", "total_time_s"):
                if getattr(self, name) is None:
                    raise ValueError(f"a feasible answer has {name}")
            if self.soc_final is None:
                raise ValueError("a feasible answer has soc_final")
        return self


# --------------------------------------------------------------------------------------------
# estimates, observations
# --------------------------------------------------------------------------------------------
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
class CalibrationResponse(BaseModel):
    """A calibration result (the shape of :func:`api.services.calibrations.series_document`
    and :func:`api.services.calibrations.trials_document`; ``evplan calibrate --json`` prints
    the same object without ``vehicle_id`` and ``version``).

    Fields marked "series" are null for a trials calibration (``method`` ``"means"``).
    """

    method: Literal["means", "series"] = Field(
        "means", description='Which data were fitted: per-trial "means" or recorded "series"'
    )
    Km: float = Field(description="Copper-loss coefficient [W/N^2]")
    Kv: float = Field(description="Aerodynamic coefficient [N s^2/m^2]")
    Kt: dict[str, float] = Field(description="Flat-ground force per terrain [N]")
    confidence_intervals: dict[str, list[float | None]] = Field(
        description='95 % intervals [low, high] by parameter ("Km", "Kv", "Kt[terrain]", and '
        "with series the other fitted parameters)"
    )
    residuals_w: list[float | None] = Field(
        description="Fit residual per trial [W] (empty with series)"
    )
    trials: int = Field(description="Trials (means) or drives (series) fitted")
    speed_source: Literal["gnss", "speed"] | None = Field(
        None,
        description='Series: where speed came from ("gnss" positions, or "speed": the '
        "vehicle's own speed channel, a dynamometer's speed for lab tests); null with trials",
    )
    parameters: dict[str, float | None] | None = Field(
        None, description="Series: every fitted parameter, in model units"
    )
    std_errors: dict[str, float | None] | None = Field(
        None, description="Series: cluster-robust standard errors, same units"
    )
    ci95: dict[str, list[float | None]] | None = Field(
        None, description="Series: 95 % intervals [low, high] keyed as parameters"
    )
    fixed: dict[str, float | None] | None = Field(
        None,
        description="Parameters held fixed: with series mass_kg always; with trials "
        '{"Km": value} when Km was held at fallback_Km (its interval [Km, Km]), else null',
    )
    correlation: dict[str, dict[str, float | None]] | None = Field(
        None, description="Series: correlation of the fitted parameters' estimates [-]"
    )
    identifiability: dict[str, str] | None = Field(
        None, description="Series: what each parameter can and cannot be told apart from"
    )
    residual_rms_w: float | None = Field(None, description="RMS of model minus measured power [W]")
    residual_mean_w: float | None = Field(
        None, description="Series: mean of model minus measured power [W]"
    )
    n_units: int | None = Field(None, description="Series: drives or tests fitted (= trials)")
    n_samples: int | None = Field(None, description="Series: samples fitted")
    source: Literal["road", "lab", "both"] | None = Field(
        None, description='Series: "road" drives, "lab" dynamometer tests or "both"'
    )
    ci_method: str | None = Field(
        None, description='Series: "cluster-robust" or "naive" (too few drives) intervals'
    )
    options: dict[str, Any] | None = Field(None, description="Series: options of the fit")
    gnss_speed_scale: float | None = Field(
        None,
        description='Series with speed_source "speed": on-board per GNSS distance of the '
        "drives, the speed_scale to estimate with from positions [-]",
    )
    note: str | None = Field(
        None,
        description="Trials: what was done when the plain fit failed (restarted from "
        "fallback_Km, or Km fixed there, and why); null when the plain fit succeeded and "
        "with series",
    )
    vehicle: Vehicle | None = Field(None, description="The calibrated vehicle, if a base was given")
    vehicle_id: str | None = Field(None, description="Id it was stored as (store_as)")
    version: int | None = Field(None, description="Version of the stored vehicle")
