"""``evplan estimate``: trip energy and average power of one GNSS trace."""

from __future__ import annotations

import json
from pathlib import Path

from . import file_problem

HELP = "estimate a trip's energy [Wh] and average power [W] from a GNSS trace"
DESCRIPTION = """\
Estimate the battery energy of one trip from positions, elevation and time only, with a
calibrated vehicle (extended model: acceleration, grade, regeneration, auxiliary load).

The trace is CSV (time_s, lat_deg, lon_deg[, elevation_m] or common aliases), GPX or NMEA;
the format comes from the file name unless --format is given. The vehicle is a JSON file:
either the output of `evplan calibrate --out` or the planner's vehicle JSON
  {"Km", "Kv", "Kt": {terrain: N}, "mass_kg", "drivetrain_efficiency",
   "regen_efficiency", "auxiliary_power_w", "cruise_speed_mps"}.

  evplan estimate trip.gpx --vehicle vehicle.json
  evplan estimate trip.csv --vehicle vehicle.json --method two_point --json

Methods: proposed (optimal weights, automatic queue size), two_point (the thesis
baseline), unbiased (proposed with the noise-bias correction), can_speed (uses the trace's
speed_mps column instead of positions).

The automatic queue size comes from the noise estimate of the positions (--auto-q noise,
the default) or, with --auto-q speed, from an independent speed in the trace (an NMEA log's
RMC speed over ground, a CSV speed_mps column): the queue whose speed is closest to it.

  evplan estimate drive.nmea --vehicle vehicle.json --auto-q speed

--speed-scale C multiplies the GNSS speeds (and accelerations, distance) by C, the
calibration's gnss_speed_scale, so that they are on the speed scale the vehicle was
calibrated on; a full calibration result (`evplan calibrate --json`) as --vehicle supplies
it.
"""


def add_arguments(parser) -> None:
    parser.add_argument("trace", metavar="TRACE", help="trace file (CSV, GPX or NMEA; .gz ok)")
    parser.add_argument(
        "--vehicle", metavar="VEHICLE.json", required=True, help="calibrated vehicle (JSON)"
    )
    parser.add_argument(
        "--format", choices=("csv", "gpx", "nmea"), default=None, help="trace format"
    )
    parser.add_argument(
        "--method",
        choices=("proposed", "two_point", "unbiased", "can_speed"),
        default="proposed",
        help="velocity estimator (default: proposed)",
    )
    parser.add_argument("--Q", type=int, default=None, help="velocity queue size (default: auto)")
    parser.add_argument(
        "--auto-q",
        choices=("noise", "speed"),
        default="noise",
        help="how the automatic queue size is chosen: noise (from the positions' noise "
        "estimate, default) or speed (the queue whose speed is closest, RMS, to the trace's "
        "independent speed_mps channel: NMEA RMC speed over ground or a CSV speed_mps "
        "column; not with --Q, --method two_point or can_speed)",
    )
    parser.add_argument(
        "--terrain", default=None, help="terrain of a planner vehicle's Kt map (default: only one)"
    )
    parser.add_argument(
        "--gnss-lag-s", type=float, default=0.0, help="position latency to remove [s] (default 0)"
    )
    parser.add_argument(
        "--motives-settings",
        action="store_true",
        help="use the queue settings cross-validated on the MOTIVES trips (1 Hz car logs): "
        "automatic Q, speed-banded acceleration queue, no glitch filter, 0.13 s lag",
    )
    parser.add_argument(
        "--speed-scale",
        type=float,
        default=None,
        metavar="C",
        help="multiply GNSS speeds by C to map them onto the speed scale the vehicle was "
        "calibrated on (the calibration's gnss_speed_scale; default: taken from a full "
        "calibration result given as --vehicle, else 1)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def load_vehicle(path, terrain=None):
    """Read ``--vehicle`` (a vehicle, or a full calibration result) and pick its terrain.

    Returns
    -------
    (Vehicle, str, float or None)
        The vehicle, the terrain label of its ``Kt`` to use, and the calibration's
        ``gnss_speed_scale`` (None for a bare vehicle).
    """
    from energy_model.vehicle import UnknownTerrainError, VehicleError, read_vehicle_file

    if Path(path).is_dir():
        raise ValueError(f"--vehicle: {path}: is a directory, not a vehicle file")
    try:
        vehicle, scale = read_vehicle_file(path)
    except VehicleError as err:
        raise ValueError(f"--vehicle: {err}") from None
    try:
        terrain = vehicle.single_terrain(terrain)
    except UnknownTerrainError as err:
        raise ValueError(f"{path}: --terrain: {err.problem}") from None
    return vehicle, terrain, scale


def run(args) -> int:
    import math

    from api.services.estimates import Q_RULES
    from energy_model.io import read_trace
    from energy_model.trip_energy import MOTIVES_SETTINGS, estimate_trip_energy

    if args.Q is not None and args.Q < 1:
        raise ValueError(f"--Q must be a positive integer, got {args.Q}")
    auto_q = getattr(args, "auto_q", "noise")
    if auto_q == "speed":
        if args.Q is not None:
            raise ValueError(
                f"--auto-q speed chooses the queue from the trace's speed: give --Q {args.Q} "
                "or --auto-q speed, not both"
            )
        if args.method in ("two_point", "can_speed"):
            raise ValueError(
                f"--auto-q speed chooses the velocity queue; --method {args.method} has "
                f"{'Q = 1' if args.method == 'two_point' else 'none'}"
            )
    path = Path(args.trace)
    if not path.is_file():
        raise ValueError(f"TRACE: {file_problem(path)}: {args.trace}")
    vehicle, terrain, calibration_scale = load_vehicle(args.vehicle, args.terrain)
    trace = read_trace(path, format=args.format)
    if auto_q == "speed" and "speed_mps" not in trace.channels:
        channels = ", ".join(sorted(trace.channels)) or "none"
        raise ValueError(
            f"--auto-q speed needs a speed_mps channel in {path.name} (NMEA: an RMC speed over "
            f"ground on every epoch; CSV: a speed_mps column; GPX has none); its channels: "
            f"{channels}. Use --auto-q noise"
        )
    options = {"Q": args.Q, "gnss_lag_s": args.gnss_lag_s}
    if args.motives_settings:
        options = dict(MOTIVES_SETTINGS)
        if args.Q is not None:
            options["Q"] = args.Q
    if args.method in ("two_point", "can_speed"):
        options.pop("acceleration_Q", None)
        if args.method == "two_point":
            options.pop("Q", None)
    if auto_q == "speed":
        options["q_reference"] = "speed_mps"
    scale = getattr(args, "speed_scale", None)
    if scale is None and args.method != "can_speed":
        scale = calibration_scale
    if scale is not None:
        if not math.isfinite(scale) or not 0.5 < scale < 2.0:
            raise ValueError(f"--speed-scale must be a factor between 0.5 and 2, got {scale}")
        if args.method == "can_speed" and scale != 1.0:
            raise ValueError("--speed-scale maps GNSS speeds; --method can_speed has none")
        if args.method != "can_speed":
            options["speed_scale"] = scale
    est = estimate_trip_energy(trace, vehicle, method=args.method, terrain=terrain, **options)
    noise = est.noise_sigma_m if math.isfinite(est.noise_sigma_m) else None
    out = {
        "trace": str(path),
        "method": est.method,
        "energy_wh": est.energy_wh,
        "average_power_w": est.average_power_w,
        "duration_s": est.duration_s,
        "distance_m": est.distance_m,
        "Q": est.Q,
        "q_rule": Q_RULES[est.q_rule],  # as in the HTTP API's estimate
        "noise_sigma_m": noise,
        "speed_scale": options.get("speed_scale", 1.0),
        "points": len(trace),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"trace          {path}")
        print(f"method         {est.method} (Q = {est.Q}, {out['q_rule']})")
        print(f"energy         {est.energy_wh:.1f} Wh")
        print(f"average power  {est.average_power_w:.1f} W")
        print(f"duration       {est.duration_s:.0f} s")
        print(f"distance       {est.distance_m:.0f} m")
        if out["speed_scale"] != 1.0:
            print(f"speed scale    {out['speed_scale']:.4f} (GNSS speeds onto the calibration's)")
    return 0
