"""``evplan scenario``: run what-if range studies from scenario files."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .dask_options import add_cluster_arguments, cluster_client

HELP = "run a what-if range study from a scenario file (TOML)"
DESCRIPTION = """\
Run a what-if range study described by a scenario file (TOML): a vehicle, a battery, a route
network (a file or the benchmark grid generator), route queries and sweeps over payload,
battery capacity, initial SoC, terrain coefficients, charger power and speed.

  evplan scenario run scenarios/examples/mine_haul.toml --out mine_results
  evplan scenario check scenarios/examples/farm.toml

`run` writes results.csv, results.json (one row per query and combination of swept values:
feasibility, energy, drive/charge/total time, final SoC, charging stops) and PNG plots into
the output directory. The file format is documented in the scenarios package (its module
docstring); the example files are in scenarios/examples/.
"""


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    run = sub.add_parser(
        "run",
        help="plan every combination and write the table and plots",
        description="Plan every query for every combination of swept values; write "
        "results.csv, results.json and PNG plots.",
    )
    run.add_argument("file", metavar="FILE", help="scenario file (TOML)")
    run.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="output directory (default: <file stem>_results in the current directory)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    add_cluster_arguments(run, local_default=False)  # plan on Dask: --scheduler / --workers
    run.add_argument(
        "--json", action="store_true", help="print the results table as one JSON object"
    )
    check = sub.add_parser(
        "check",
        help="validate a scenario file without running it",
        description="Validate a scenario file and print what it would compute.",
    )
    check.add_argument("file", metavar="FILE", help="scenario file (TOML)")
    check.add_argument("--json", action="store_true", help="print the summary as JSON")


def _fmt(value, scale=1.0, digits=1, unit=""):
    if value is None:
        return "-"
    return f"{value * scale:.{digits}f}{unit}"


def _print_table(result, limit: int = 60) -> None:
    scenario = result.scenario
    swept = [a.key for a in scenario.axes]
    extra = [k for k in swept if k not in ("payload_kg", "capacity_wh", "soc_initial")]
    head = (
        f"{'query':<14} {'payload[t]':>10} {'cap[kWh]':>9} {'soc0':>5} "
        + "".join(f"{k:>14}" for k in extra)
        + f" {'ok':>3} {'energy[kWh]':>11} {'time[min]':>9} {'socF':>5} {'stops':<20}"
    )
    print(head)
    for row in result.rows[:limit]:
        stops = ",".join(row["charging_nodes"]) if row["charging_nodes"] else "-"
        line = (
            f"{row['query'][:14]:<14} {row['payload_kg'] / 1000:>10.1f} "
            f"{row['capacity_wh'] / 1000:>9.1f} {row['soc_initial']:>5.2f} "
            + "".join(f"{'-' if row[k] is None else format(row[k], 'g'):>14}" for k in extra)
            + f" {'yes' if row['feasible'] else 'no':>3} {_fmt(row['energy_wh'], 1e-3, 2):>11} "
            f"{_fmt(row['total_time_s'], 1 / 60, 1):>9} {_fmt(row['soc_final'], 1, 2):>5} "
            f"{stops[:20]:<20}"
        )
        print(line)
    if len(result.rows) > limit:
        print(f"... {len(result.rows) - limit} more rows in results.csv")


def run(args) -> int:
    from scenarios import load_scenario, run_scenario

    if Path(args.file).is_dir():
        raise ValueError(f"{args.file}: is a directory, not a scenario file")
    if args.action == "check":
        scenario = load_scenario(args.file)
        if args.json:
            print(json.dumps(scenario.summary()))
            return 0
        print(f"{args.file}: ok: {scenario.name}")
        print(f"  {len(scenario.queries)} queries, {scenario.combinations} plans")
        for a in scenario.axes:
            vals = ", ".join(f"{v:g}" for v in a.values)
            only = f" (queries: {', '.join(sorted(a.queries))})" if a.queries else ""
            print(f"  sweep {a.key}: {vals}{only}")
        return 0

    progress = not args.quiet and not args.json
    with cluster_client(args, local_default=False) as client:
        result = run_scenario(args.file, out_dir=args.out, progress=progress, client=client)
    if args.json:
        payload = result.to_json()
        payload["files"] = {k: str(v) for k, v in result.files.items()}
        json.dump(payload, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return 0
    if not args.quiet:
        _print_table(result)
        print()
    n = len(result.rows)
    print(
        f"{result.scenario.name}: {n} plans, {result.feasible_count} feasible; "
        f"wrote {len(result.files)} files to {result.out_dir}"
    )
    if not args.quiet:
        for name, path in result.files.items():
            print(f"  {name:<22} {path}")
    return 0
