"""``evplan calibrate``: fit the extended vehicle model to the MOTIVES trips and/or lab tests."""

from __future__ import annotations

import json
import os
from pathlib import Path

HELP = "calibrate the vehicle model on MOTIVES road trips and/or dynamometer tests"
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
"""


def add_arguments(parser) -> None:
    parser.add_argument(
        "--motives",
        metavar="DIR",
        default=os.environ.get("EVPLAN_MOTIVES"),
        help="MOTIVES folder (trips/, lab/, manifest.csv); default $EVPLAN_MOTIVES",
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

    if not args.motives:
        raise ValueError("--motives DIR is required (or set EVPLAN_MOTIVES)")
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
