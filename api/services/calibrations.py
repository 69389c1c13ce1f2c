"""Calibrations (``POST /v1/calibrations``, ``evplan calibrate --json``): one JSON shape of a
result for the HTTP API and the command line.

The shape (:class:`api.schemas.responses.CalibrationResponse`)
--------------------------------------------------------------
Both kinds of calibration answer one object; the keys mean the same in both and in the CLI:

- ``method``: ``"means"`` (per-trial means fitted to Eq. 3.2,
  :func:`energy_model.identification.identify_with_fallback`, the same fit as
  ``evplan reproduce``'s) or ``"series"`` (recorded drives or dynamometer tests fitted to
  the extended model, :func:`energy_model.calibration.calibrate`);
- ``Km`` [W/N^2], ``Kv`` [N s^2/m^2], ``Kt`` ``{terrain: N}``: the calibrated tractive
  parameters (equal to the calibrated vehicle's);
- ``confidence_intervals``: 95 % intervals ``[low, high]`` by ``"Km"``, ``"Kv"``,
  ``"Kt[<terrain>]"`` (and with series every other fitted parameter); ``[Km, Km]`` for a
  fixed ``Km``;
- ``residuals_w``: the residual of every trial [W] (empty with series); ``residual_rms_w``
  their RMS [W] (every sample's, with series);
- ``trials``: trials or drives/tests fitted;
- ``speed_source``: with series ``"speed"`` (the vehicle's own speed: a speed channel, a
  dynamometer) or ``"gnss"`` (positions); null with trials;
- ``gnss_speed_scale``: on-board per GNSS distance of the drives that have both (series with
  ``speed_source`` ``"speed"``), the ``speed_scale`` to estimate with from positions; else null;
- ``note`` (trials): null when the plain fit of ``Km``, ``Kv`` and ``Kt`` succeeded; else
  what was done and why: the fit restarted from the fit at the request's ``fallback_Km``,
  or, when that failed too, ``Km`` held fixed at ``fallback_Km`` with ``Kv`` and ``Kt``
  fitted (then ``fixed`` is ``{"Km": value}``); null with series. Trials whose plain fit
  fails without ``fallback_Km`` answer 422 at ``fallback_Km``;
- ``fixed``: parameters held fixed, with series ``mass_kg`` (and any other), with trials
  ``{"Km": value}`` when ``Km`` was fixed, else null;
- ``vehicle``: the calibrated :class:`energy_model.vehicle.Vehicle` (with trials only when a
  base vehicle was given);
- with series, from :class:`energy_model.calibration.CalibrationResult`: ``parameters`` (every
  fitted parameter, model units), ``std_errors``, ``ci95`` (intervals keyed as
  ``parameters``), ``correlation``, ``identifiability``, ``residual_mean_w``,
  ``n_units`` (= ``trials``), ``n_samples``, ``source`` (``road``, ``lab``, ``both``),
  ``ci_method``, ``options``; null with trials;
- over HTTP also ``vehicle_id`` and ``version`` of the vehicle stored with ``store_as``.

Numbers that are not finite are null.
"""

from __future__ import annotations

from energy_model.vehicle import Vehicle

from ..core.errors import errors_at, numeric_failures
from ..schemas.requests import CALIBRATED_FIELDS, CalibrationRequest
from .estimates import finite, finite_series
from .repository import VEHICLE, Repository
from .traces import check_points, trace_from_model

__all__ = [
    "FALLBACK_KM_SOURCE",
    "SPEED_SOURCES",
    "calibrate_request",
    "calibrated_vehicle",
    "fallback_advice",
    "fit_trials",
    "series_document",
    "trials_document",
]

#: How the note of a trials calibration names the fallback ``Km``.
FALLBACK_KM_SOURCE = "fallback_Km of the request"

#: API speed source -> ``energy_model.calibration.calibrate(speed_source=...)``.
SPEED_SOURCES = {"gnss": "gnss", "speed": "can"}
_API_SPEED_SOURCE = {lib: api for api, lib in SPEED_SOURCES.items()}


def _finite_dict(d) -> dict:
    return {str(k): finite(v) for k, v in dict(d).items()}


def series_document(result, vehicle: Vehicle | None = None) -> dict:
    """The JSON shape (module docstring) of a series calibration.

    Parameters
    ----------
    result : energy_model.calibration.CalibrationResult
    vehicle : Vehicle, optional
        The vehicle to report (a base vehicle with the fitted parameters); the result's own
        vehicle if absent.

    Returns
    -------
    dict
    """
    vehicle = result.vehicle if vehicle is None else vehicle
    terrain = result.vehicle.single_terrain()
    intervals = {}
    for name, pair in result.ci95.items():
        key = f"Kt[{terrain}]" if name == "Kt" else str(name)
        intervals[key] = [finite(p) for p in pair]
    return {
        "method": "series",
        "Km": float(result.vehicle.Km),
        "Kv": float(result.vehicle.Kv),
        "Kt": {terrain: float(result.vehicle.kt(terrain))},
        "confidence_intervals": intervals,
        "residuals_w": [],
        "trials": int(result.n_units),
        "speed_source": _API_SPEED_SOURCE[result.speed_source],
        "parameters": _finite_dict(result.parameters),
        "std_errors": _finite_dict(result.std_errors),
        "ci95": {str(k): [finite(p) for p in pair] for k, pair in result.ci95.items()},
        "fixed": _finite_dict(result.fixed),
        "correlation": {str(k): _finite_dict(row) for k, row in result.correlation.items()},
        "identifiability": {str(k): str(v) for k, v in result.identifiability.items()},
        "residual_rms_w": finite(result.residual_rms_w),
        "residual_mean_w": finite(result.residual_mean_w),
        "n_units": int(result.n_units),
        "n_samples": int(result.n_samples),
        "source": result.source,
        "ci_method": result.ci_method,
        "options": dict(result.options),
        "gnss_speed_scale": finite(result.gnss_speed_scale),
        "note": None,
        "vehicle": vehicle.model_dump(),
    }


#: Keys of the shape that only a series calibration fills (null with trials).
_SERIES_ONLY = (
    "parameters",
    "std_errors",
    "ci95",
    "correlation",
    "identifiability",
    "residual_mean_w",
    "n_units",
    "n_samples",
    "source",
    "ci_method",
    "options",
)


def trials_document(
    fit, n_trials: int, vehicle: Vehicle | None = None, *, note: str | None = None
) -> dict:
    """The JSON shape (module docstring) of a trials calibration.

    Parameters
    ----------
    fit : energy_model.identification.IdentificationResult
        The fit (``fit.fixed`` names a fixed ``Km``).
    n_trials : int
        Trials fitted.
    vehicle : Vehicle, optional
        The calibrated vehicle, when a base was given.
    note : str, optional
        What the fallback did (:attr:`energy_model.identification.FallbackIdentification.note`).
    """
    import numpy as np

    ci: dict[str, list[float | None]] = {}
    for name, value in dict(fit.confidence_intervals or {}).items():
        if isinstance(value, dict):  # {"Kt": {terrain: (lo, hi)}}
            for sub, pair in value.items():
                ci[f"{name}[{sub}]"] = [finite(p) for p in pair]
        else:
            ci[str(name)] = [finite(p) for p in value]
    return {
        "method": "means",
        "Km": float(fit.Km),
        "Kv": float(fit.Kv),
        "Kt": {str(k): float(v) for k, v in dict(fit.Kt).items()},
        "confidence_intervals": ci,
        "residuals_w": finite_series(np.asarray(fit.residuals_w, dtype=float).ravel()),
        "trials": n_trials,
        "speed_source": None,
        "residual_rms_w": finite(fit.rmse_w),
        "gnss_speed_scale": None,
        "fixed": _finite_dict(fit.fixed) if getattr(fit, "fixed", None) else None,
        "note": note,
        **dict.fromkeys(_SERIES_ONLY),
        "vehicle": None if vehicle is None else vehicle.model_dump(),
    }


def calibrated_vehicle(base, fitted: dict) -> Vehicle:
    """A base vehicle (:data:`api.schemas.requests.VehicleBase`) with fitted parameters.

    Parameters
    ----------
    base : VehicleBase
        What the calibration cannot identify.
    fitted : dict
        ``Km``, ``Kv``, ``Kt`` and any other fitted field; they replace the base's.

    Raises
    ------
    fastapi.exceptions.RequestValidationError
        The result is no valid vehicle, 422 at the body.
    """
    data = {**base.model_dump(), **fitted}
    with errors_at(
        ("body",), context="the calibrated parameters do not make a valid vehicle", fields=False
    ):
        return Vehicle(**data)


def _calibrate_series(req: CalibrationRequest, max_points: int):
    from energy_model.calibration import calibrate

    for i, tr in enumerate(req.series):
        check_points(len(tr.time_s), max_points, ("body", "series", i))
    traces = [trace_from_model(tr) for tr in req.series]
    loc = ("body", "series")
    with numeric_failures(loc), errors_at(loc, fields=False):
        result = calibrate(
            traces,
            mass_kg=req.vehicle.mass_kg,
            fixed={"rotating_mass_factor": req.vehicle.rotating_mass_factor},
            speed_source=SPEED_SOURCES[req.speed_source],
            terrain=req.terrain,
        )
    # every fitted parameter replaces the base's (Km, Kv, Kt, efficiencies, auxiliary load)
    fitted = {
        name: getattr(result.vehicle, name) for name in (*CALIBRATED_FIELDS, *result.parameters)
    }
    vehicle = calibrated_vehicle(req.vehicle, fitted)
    return series_document(result, vehicle), vehicle


def fit_trials(trials, fallback_km=None):
    """The fit of per-trial means, for ``POST /v1/calibrations`` and ``evplan calibrate``.

    Parameters
    ----------
    trials : sequence of CalibrationTrial
        The request's trials (mean speed [m/s], mean power [W], terrain).
    fallback_km : float, optional
        The request's ``fallback_Km`` [W/N^2].

    Returns
    -------
    energy_model.identification.FallbackIdentification

    Raises
    ------
    energy_model.identification.IdentificationError
        The fit failed (without ``fallback_km``: ``reason`` ``"optimizer"`` means a
        ``fallback_Km`` could help).
    """
    from energy_model.identification import identify_with_fallback

    return identify_with_fallback(
        [t.mean_speed_mps for t in trials],
        [t.mean_power_w for t in trials],
        [t.terrain for t in trials],
        km_fallback=fallback_km,
        km_fallback_source=FALLBACK_KM_SOURCE,
    )


def fallback_advice(exc, name: str) -> str:
    """The message of a trials fit that failed without a fallback ``Km``.

    Parameters
    ----------
    exc : energy_model.identification.IdentificationError
    name : str
        How the caller names the fallback (``"fallback_Km"``, ``"--fallback-km"``).
    """
    from energy_model.studies.reproduce import TABLE_FIT_KM

    return (
        f"{str(exc).rstrip('.')}; the trials probably do not identify Km (too few distinct "
        f"speeds per terrain, as with evplan reproduce's two); give {name}, a copper-loss "
        f"coefficient [W/N^2] (from a known motor or a similar vehicle; evplan reproduce uses "
        f"{TABLE_FIT_KM:.6g}, the fit of the thesis's Table 5.1): the fit restarts from it, "
        "and if it fails again holds Km fixed there and fits Kv and Kt per terrain"
    )


def _calibrate_trials(req: CalibrationRequest):
    from fastapi.exceptions import RequestValidationError

    from energy_model.identification import IdentificationError

    loc = ("body", "trials")
    try:
        with numeric_failures(loc):
            outcome = fit_trials(req.trials, req.fallback_Km)
    except IdentificationError as exc:
        if req.fallback_Km is None and exc.reason == "optimizer":
            item = {
                "loc": ["body", "fallback_Km"],
                "msg": fallback_advice(exc, "fallback_Km"),
                "type": "value_error",
            }
        else:
            item = {"loc": list(loc), "msg": str(exc), "type": "value_error"}
        raise RequestValidationError([item]) from exc
    fit = outcome.fit
    vehicle = None
    if req.vehicle is not None:
        fitted = {"Km": float(fit.Km), "Kv": float(fit.Kv), "Kt": dict(fit.Kt)}
        vehicle = calibrated_vehicle(req.vehicle, fitted)
    return trials_document(fit, len(req.trials), vehicle, note=outcome.note), vehicle


def calibrate_request(repository: Repository, req: CalibrationRequest, max_points: int) -> dict:
    """Run a calibration request and store its vehicle under ``store_as``.

    Parameters
    ----------
    repository : Repository
    req : CalibrationRequest
    max_points : int
        Largest series [samples] (413 beyond).

    Returns
    -------
    dict
        The shape of the module docstring, with ``vehicle_id`` and ``version``.
    """
    if req.series is not None:
        out, vehicle = _calibrate_series(req, max_points)
    else:
        out, vehicle = _calibrate_trials(req)
    out["vehicle_id"] = out["version"] = None
    if req.store_as is not None and vehicle is not None:
        doc = repository.store.put(
            VEHICLE, req.store_as, vehicle.model_dump_json(exclude_none=True), summary={}
        )
        out["vehicle_id"] = req.store_as
        out["version"] = doc.version
    return out
