"""``evplan calibrate``: fit the extended vehicle model to the MOTIVES trips and/or lab tests,
or Eq. 3.2 to per-trial means (``--trials``, the fit of ``POST /v1/calibrations``)."""

from __future__ import annotations

import json
import os
from pathlib import Path

HELP = "calibrate the vehicle model on MOTIVES trips and/or dynamometer tests, or on trials"
DESCRIPTION = """\
Fit Km, Kv, Kt, the drivetrain and regeneration efficiencies and the auxiliary power of the
extended model to measured battery power (least squares over 1 Hz samples), with 95 %
cluster-robust confidence intervals (one cluster per trip or test). The mass is fixed
(1919 kg, the car's dynamometer setting): mass and drivetrain efficiency enter only as their
ratio, so only that ratio is identifiable.

  evplan calibrate --motives DIR                  # road trips (default)
  evplan calibrate --motives DIR --lab            # dynamometer tests (high-SOC starts left out)
  evplan calibrate --motives DIR --lab --road     # both
  evplan calibrate --motives DIR --out vehicle.json --json

--motives defaults to the EVPLAN_MOTIVES environment variable. --out writes the vehicle in
the planner's JSON form, usable by `evplan estimate --vehicle` and `evplan route`.

Road trips with both an on-board speed and positions also give gnss_speed_scale, the
on-board per GNSS distance (0.986 on the MOTIVES car): the parameters refer to the on-board
speed's scale, and GNSS speeds are multiplied by it at estimation. The --json output is a
full calibration result, the same object as POST /v1/calibrations answers for series
("vehicle", "parameters", "ci95", "confidence_intervals", "speed_source": "speed" for the
on-board or dynamometer speed, "gnss_speed_scale", ...); given to `evplan estimate
--vehicle`, its scale is applied:

  evplan calibrate --motives DIR --json > calibration.json
  evplan estimate trip.csv --vehicle calibration.json --motives-settings

--trials FILE fits shared Km, Kv and a Kt per terrain (Eq. 3.2) to per-trial means, the
body of POST /v1/calibrations with trials ({"trials": [{"mean_speed_mps", "mean_power_w",
"terrain"}, ...], optional "fallback_Km" and "vehicle"; "store_as" is ignored), with the
same fit and the same --json answer (without vehicle_id and version):

  evplan calibrate --trials examples/trials.json --json
  evplan calibrate --trials trials.json --fallback-km 0.8481

When the trials do not identify Km (two speeds per terrain, as in evplan reproduce), the
fit restarts from --fallback-km [W/N^2] (or the file's fallback_Km) and, if it fails again,
holds Km fixed there and fits Kv and Kt: the answer's note says which. --out needs the
file's vehicle (mass_kg, drivetrain_efficiency, ...).
"""


def add_arguments(parser) -> None:
    parser.add_argument(
        "--motives",
        metavar="DIR",
        default=os.environ.get("EVPLAN_MOTIVES"),
        help="MOTIVES folder (trips/, lab/, manifest.csv); default $EVPLAN_MOTIVES",
    )
    parser.add_argument(
        "--trials",
        metavar="FILE",
        default=None,
        help="per-trial means as the body of POST /v1/calibrations (instead of --motives)",
    )
    parser.add_argument(
        "--fallback-km",
        type=float,
        default=None,
        metavar="KM",
        help="with --trials: Km to fall back on when the trials do not identify it [W/N^2]",
    )
    parser.add_argument("--lab", action="store_true", help="use the dynamometer tests")
    parser.add_argument("--road", action="store_true", help="use the road trips (default)")
    parser.add_argument(
        "--trips", type=int, default=None, metavar="N", help="use only the first N road trips"
    )
    parser.add_argument("--mass-kg", type=float, default=1919.0, help="fixed mass [kg]")
    parser.add_argument("--terrain", default="road", help="terrain label of Kt in --out")
    parser.add_argument("--out", metavar="VEHICLE.json", default=None, help="write the vehicle")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args) -> int:
    from api.services.calibrations import series_document
    from energy_model.calibration import calibrate
    from energy_model.io.motives import list_motives_trips, read_lab_tests, read_motives_trip

    if args.trials is not None:
        return _run_trials(args)
    if args.fallback_km is not None:
        raise ValueError("--fallback-km applies to --trials")
    if not args.motives:
        raise ValueError("--motives DIR is required (or set EVPLAN_MOTIVES), or --trials FILE")
    d = Path(args.motives)
    if not d.is_dir():
        raise ValueError(f"--motives: not a directory: {args.motives}")
    if args.trips is not None and args.trips < 1:
        raise ValueError(f"--trips must be positive, got {args.trips}")
    use_lab = args.lab
    use_road = args.road or not args.lab
    units = []
    if use_road:
        files = list(list_motives_trips(d).values())
        if args.trips is not None:
            files = files[: args.trips]
        if not files:
            raise ValueError(f"--motives: no road trips in {d / 'trips'}")
        units += [read_motives_trip(p) for p in files]
    if use_lab:
        labs = read_lab_tests(d)
        if not labs:
            raise ValueError(f"--motives: no dynamometer tests in {d / 'lab'}")
        units += labs
    result = calibrate(units, mass_kg=args.mass_kg, terrain=args.terrain)
    vehicle = result.vehicle.model_dump(exclude_none=True)
    if args.out:
        Path(args.out).write_text(json.dumps(vehicle, indent=2) + "\n", encoding="utf-8")
    if args.json:
        # the shape of POST /v1/calibrations with series (api.services.calibrations)
        print(json.dumps(series_document(result), allow_nan=False))
        return 0
    print(
        f"calibrated on {result.n_units} {result.source} unit(s), {result.n_samples} samples; "
        f"residual RMS {result.residual_rms_w:.0f} W; intervals {result.ci_method}"
    )
    for name, value in result.parameters.items():
        lo, hi = result.ci95[name]
        print(f"  {name:24s} {value:12.6g}   95 % CI [{lo:.6g}, {hi:.6g}]")
    for name, value in result.fixed.items():
        print(f"  {name:24s} {value:12.6g}   (fixed)")
    if result.gnss_speed_scale is not None:
        print(
            f"  {'gnss_speed_scale':24s} {result.gnss_speed_scale:12.6g}   (on-board per GNSS "
            "distance: evplan estimate --speed-scale, or give this result as --vehicle)"
        )
    print("identifiability:")
    for name, text in result.identifiability.items():
        print(f"  {name}: {text}")
    if args.out:
        print(f"vehicle written to {args.out}")
    return 0


def _run_trials(args) -> int:
    """``--trials FILE``: the trials calibration of ``POST /v1/calibrations``."""
    from energy_model.identification import IdentificationError
    from energy_model.vehicle import Vehicle

    from ..schemas.requests import CalibrationRequest
    from ..services.calibrations import fallback_advice, fit_trials, trials_document

    if args.lab or args.road or args.trips is not None:
        raise ValueError(
            "--trials fits per-trial means; --lab, --road and --trips are for --motives"
        )
    path = Path(args.trials)
    if not path.is_file():
        problem = "is a directory, not a file" if path.is_dir() else "no such file"
        raise ValueError(f"--trials: {problem}: {args.trials}")
    try:
        body = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"--trials: {args.trials} is not JSON: {exc}") from None
    if not isinstance(body, dict):
        raise ValueError(f'--trials: {args.trials} must hold a JSON object with "trials"')
    if args.fallback_km is not None:
        body["fallback_Km"] = args.fallback_km
    try:
        req = CalibrationRequest.model_validate(body)
    except ValueError as exc:  # pydantic's ValidationError names every bad field
        raise ValueError(f"--trials: {args.trials}: {exc}") from None
    if req.trials is None:
        raise ValueError(f'--trials: {args.trials} has no "trials" (series: POST /v1/calibrations)')
    try:
        outcome = fit_trials(req.trials, req.fallback_Km)
    except IdentificationError as exc:
        if req.fallback_Km is None and exc.reason == "optimizer":
            raise ValueError(fallback_advice(exc, "--fallback-km")) from None
        raise
    fit = outcome.fit
    vehicle = None
    if req.vehicle is not None:
        fitted = {"Km": float(fit.Km), "Kv": float(fit.Kv), "Kt": dict(fit.Kt)}
        vehicle = Vehicle(**{**req.vehicle.model_dump(), **fitted})
    if args.out:
        if vehicle is None:
            raise ValueError('--out needs the file\'s "vehicle" (mass_kg, drivetrain_efficiency)')
        data = vehicle.model_dump(exclude_none=True)
        Path(args.out).write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    if args.json:
        # the shape of POST /v1/calibrations with trials (api.services.calibrations)
        doc = trials_document(fit, len(req.trials), vehicle, note=outcome.note)
        print(json.dumps(doc, allow_nan=False))
        return 0
    print(f"calibrated on {len(req.trials)} trial(s); residual RMS {fit.rmse_w:.4g} W")
    for name, value in fit.parameters.items():
        lo, hi = fit.confidence_intervals[name]
        fixed = "   (fixed)" if name in fit.fixed else ""
        print(f"  {name:24s} {value:12.6g}   95 % CI [{lo:.6g}, {hi:.6g}]{fixed}")
    if outcome.note:
        print(f"note: {outcome.note}")
    if args.out:
        print(f"vehicle written to {args.out}")
    return 0
