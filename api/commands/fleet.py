"""``evplan fleet``: trip energy and per-edge consumption for a whole fleet, on Dask."""

from __future__ import annotations

import json
import math
from pathlib import Path

from . import file_problem
from .dask_options import add_cluster_arguments, cluster_client, progress_callback

HELP = "trip energy and per-edge consumption of a fleet's GNSS logs (Dask)"
DESCRIPTION = """\
Trip energy for every trip of a fleet, and per-edge consumption learned from every
traversal, on a Dask cluster: a local one by default, an existing one with --scheduler
tcp://HOST:PORT (or DASK_SCHEDULER_ADDRESS).

TRACES is a folder or glob of CSV / GPX / NMEA files (gzip too; one vehicle per file, the
vehicle id is the file's stem) or a Parquet dataset with the columns vehicle_id, time_s,
lat_deg, lon_deg[, elevation_m, speed_mps]. Trips are split where the logger was off for more
than --gap-s seconds.

  evplan fleet estimate logs/ --vehicle truck.json --out trips.parquet
  evplan fleet estimate 'logs/*.csv.gz' --vehicles fleet.json --out trips.csv --workers 2
  evplan fleet estimate fleet.parquet --vehicle truck.json --out trips.parquet \\
      --scheduler tcp://10.0.0.5:8786
  evplan fleet observe logs/ --network mine.json --vehicle truck.json --out obs.json

estimate writes one row per trip (vehicle_id, file, trip, start/end time, samples, duration,
distance, energy_wh, average_power_w, Q, q_rule, error) as Parquet (.parquet) or CSV (any
other suffix); a file or trip that cannot be estimated has its error in the row and empty
numbers, and never fails the batch. observe writes the per-edge statistics (count, mean,
sum of squared deviations, per payload class), partitions merged exactly, as JSON
{"records": [...]} (the body of POST /v1/networks/{id}/observations and what the planner
loads), or as a Parquet / CSV table.

--vehicles MAP.json maps vehicle ids to vehicles: {"truck_07": {...vehicle fields...} or
"truck.json", ...}; ids not in it use --vehicle.
"""


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    est = sub.add_parser(
        "estimate",
        help="energy of every trip: one row per trip",
        description="Energy [Wh] and average power [W] of every trip in a fleet's logs.",
    )
    obs = sub.add_parser(
        "observe",
        help="per-edge consumption statistics from every traversal",
        description="Per-edge energy statistics of every traversal of a network, merged "
        "exactly over the partitions.",
    )
    for p in (est, obs):
        p.add_argument("traces", metavar="TRACES", help="folder, glob or Parquet dataset")
        p.add_argument("--vehicle", metavar="V.json", default=None, help="vehicle (JSON)")
        p.add_argument(
            "--vehicles", metavar="MAP.json", default=None, help="vehicle per vehicle_id (JSON)"
        )
        p.add_argument("--out", metavar="PATH", required=True, help="output file")
        p.add_argument(
            "--gap-s",
            type=float,
            default=60.0,
            help="split trips where samples are more than this apart [s] (default 60)",
        )
        p.add_argument(
            "--min-samples",
            type=int,
            default=30,
            help="shorter trips are reported, not estimated (default 30)",
        )
        p.add_argument("--payload-kg", type=float, default=0.0, help="payload [kg] (default 0)")
        p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        add_cluster_arguments(p)
    est.add_argument(
        "--terrain", default=None, help="terrain of the vehicles' Kt (default: their only one)"
    )
    est.add_argument(
        "--method",
        choices=("proposed", "two_point", "unbiased"),
        default="proposed",
        help="velocity estimator (default: proposed)",
    )
    obs.add_argument("--network", metavar="NET", required=True, help="network file")
    obs.add_argument("--payload-bin-kg", type=float, default=250.0, help="payload class width [kg]")


def _vehicle_file(path, label):
    from energy_model.vehicle import VehicleError, read_vehicle_file

    if Path(path).is_dir():
        raise ValueError(f"{label}: {path}: is a directory, not a vehicle file")
    try:
        vehicle, _scale = read_vehicle_file(path)
    except VehicleError as err:
        raise ValueError(f"{label}: {err}") from None
    return vehicle


def load_vehicles(args):
    """``(vehicle or None, {vehicle_id: Vehicle})`` from ``--vehicle`` and ``--vehicles``."""
    from energy_model.vehicle import VehicleError, parse_vehicle

    if args.vehicle is None and args.vehicles is None:
        raise ValueError("--vehicle or --vehicles is required")
    vehicle = None if args.vehicle is None else _vehicle_file(args.vehicle, "--vehicle")
    vehicles = {}
    if args.vehicles is not None:
        path = Path(args.vehicles)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (FileNotFoundError, IsADirectoryError):
            raise ValueError(f"--vehicles: {file_problem(path)}: {path}") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"--vehicles: {path}: not a readable JSON file: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError(f"--vehicles: {path}: expected an object vehicle_id -> vehicle")
        for vid, value in data.items():
            if isinstance(value, str):
                vehicles[str(vid)] = _vehicle_file(path.parent / value, f"--vehicles: {vid}")
            else:
                try:
                    vehicles[str(vid)] = parse_vehicle(value, f"{vid}")
                except VehicleError as err:
                    raise ValueError(f"--vehicles: {path}: {err}") from None
    return vehicle, vehicles


def _check_args(args) -> None:
    if not math.isfinite(args.gap_s) or args.gap_s <= 0:
        raise ValueError(f"--gap-s must be a positive number of seconds, got {args.gap_s}")
    if args.min_samples < 4:
        raise ValueError(f"--min-samples must be at least 4, got {args.min_samples}")
    if not math.isfinite(args.payload_kg) or args.payload_kg < 0:
        raise ValueError(f"--payload-kg must be a non-negative number, got {args.payload_kg}")


def run(args) -> int:
    _check_args(args)
    vehicle, vehicles = load_vehicles(args)
    on_done, close = progress_callback(not args.quiet and not args.json, "file")
    try:
        if args.action == "estimate":
            summary = _estimate(args, vehicle, vehicles, on_done)
        else:
            summary = _observe(args, vehicle, vehicles, on_done)
    finally:
        close()
    if args.json:
        print(json.dumps(summary, allow_nan=False))
        return 0
    for key, value in summary.items():
        if key != "errors":
            print(f"{key:<16} {value}")
    for err in summary.get("errors", [])[:10]:
        print(f"  error: {err}")
    return 0


def _estimate(args, vehicle, vehicles, on_done) -> dict:
    from energy_model.fleet import estimate_trips, trace_sources, write_table

    sources = trace_sources(args.traces)
    if vehicle is not None and args.terrain is not None:
        vehicle.single_terrain(args.terrain)  # an unknown terrain is bad input, not a row
    options = {"method": args.method, "terrain": args.terrain, "payload_kg": args.payload_kg}
    with cluster_client(args) as client:
        rows = estimate_trips(
            sources,
            vehicle,
            vehicles=vehicles,
            client=client,
            gap_s=args.gap_s,
            min_samples=args.min_samples,
            options=options,
            on_done=on_done,
        )
    out = write_table(rows, args.out)
    good = [r for r in rows if not r["error"]]
    return {
        "out": str(out),
        "units": len(sources),
        "trips": sum(1 for r in rows if r["trip"] is not None),
        "estimated": len(good),
        "failed": len(rows) - len(good),
        "energy_wh": float(sum(r["energy_wh"] for r in good)),
        "distance_m": float(sum(r["distance_m"] for r in good)),
        "errors": [
            f"{r['file']}" + ("" if r["trip"] is None else f" trip {r['trip']}") + f": {r['error']}"
            for r in rows
            if r["error"]
        ],
    }


def _observe(args, vehicle, vehicles, on_done) -> dict:
    from planner.fleet_observations import observe_fleet, write_observations
    from planner.network import load_network

    net_path = Path(args.network)
    if not net_path.is_file():
        raise ValueError(f"--network: {file_problem(net_path)}: {net_path}")
    network = load_network(net_path)
    with cluster_client(args) as client:
        result = observe_fleet(
            args.traces,
            network,
            vehicle,
            vehicles=vehicles,
            client=client,
            payload_kg=args.payload_kg,
            payload_bin_kg=args.payload_bin_kg,
            gap_s=args.gap_s,
            min_samples=args.min_samples,
            on_done=on_done,
        )
    out = write_observations(result, args.out)
    return {
        "out": str(out),
        "units": result["units"],
        "trips": result["trips"],
        "traversals": result["traversals"],
        "edges": len(result["records"]),
        "errors": result["errors"],
    }
