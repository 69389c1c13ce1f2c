"""``evplan route``: plan one route query from a JSON file."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from . import file_problem

HELP = "plan a battery-feasible route with charging stops for one query (JSON)"
DESCRIPTION = """\
Plan one route query: the fastest (objective "time") or least-energy (objective "energy")
route from origin to destination, with the charging stops needed to keep the battery above
its reserve.

The query file is the planner's query JSON:
  {"network": {...} | "network.json", "vehicle": {...}, "battery": {...},
   "origin": "A", "destination": "B", "objective": "time", "payload_kg": 0}
The network may be inline, a path relative to the query file, or given with --network.

  evplan route query.json --network network.json
  evplan route query.json --json        # the answer JSON, as POST /v1/routes returns it

Exit status: 0 a feasible route, 1 no feasible route (the reason is printed), 2 bad input.
"""


def add_arguments(parser) -> None:
    parser.add_argument("query", metavar="QUERY.json", help="route query (planner query JSON)")
    parser.add_argument(
        "--network",
        metavar="NETWORK.json",
        default=None,
        help="network file (JSON, GeoJSON or GraphML); replaces the query's network",
    )
    parser.add_argument("--json", action="store_true", help="print the answer as JSON")


def _read_json(path: Path, what: str):
    if not path.is_file():
        raise ValueError(f"{path}: {file_problem(path, f'{what} file')}")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}:{exc.lineno}: invalid JSON: {exc.msg}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read {what} file: {exc}") from None


def load_query(query_path, network_path=None):
    """Read a query file and its network; return ``(query dict without network, Network)``.

    Raises ValueError naming the file and the field on bad input.
    """
    from pydantic import ValidationError

    from energy_model.checks import format_location
    from planner import load_network
    from planner.errors import PlannerError
    from planner.models import Query

    qpath = Path(query_path)
    query = _read_json(qpath, "query")
    if not isinstance(query, dict):
        raise ValueError(f"{qpath}: a query must be a JSON object")
    source = query.pop("network", None)
    label = "network"
    if network_path is not None:
        source = Path(network_path)
        label = str(source)
        if not source.is_file():
            raise ValueError(f"{source}: {file_problem(source, 'network file')}")
    elif isinstance(source, str):
        p = Path(source)
        source = p if p.is_absolute() else qpath.parent / p
        label = str(source)
        if not source.is_file():
            raise ValueError(f"{qpath}: network: {file_problem(source)}: {p}")
    elif source is None:
        raise ValueError(f"{qpath}: network: the query has no network; give it inline or --network")
    elif not isinstance(source, dict):
        raise ValueError(f"{qpath}: network: must be an object or a file name")
    try:
        Query.model_validate(query)
    except ValidationError as exc:
        err = exc.errors()[0]
        msg = err["msg"].removeprefix("Value error, ")
        raise ValueError(f"{qpath}: {format_location(err['loc'])}: {msg}") from None
    try:
        network = load_network(source)
    except PlannerError as exc:
        raise ValueError(f"{label}: {exc}") from None
    return query, network


def _hms(seconds) -> str:
    if seconds is None:
        return "-"
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _print_answer(query: dict, answer, network) -> None:
    obj = query.get("objective", "time")
    payload = query.get("payload_kg", 0.0)
    stops = [query["origin"], *query.get("via", []), query["destination"]]
    head = f"{' -> '.join(map(str, stops))} (objective {obj}, payload {payload:g} kg)"
    if not answer.feasible:
        print(f"{head}: no feasible route")
        if answer.reason:
            print(f"  reason: {answer.reason}")
        return
    print(f"{head}: feasible")
    path = answer.path
    shown = path if len(path) <= 14 else path[:6] + ["..."] + path[-6:]
    length = 0.0
    for a, b in zip(path, path[1:], strict=False):
        length += float(network.graph.edges[a, b]["length_m"])
    print(f"Path ({len(path)} nodes, {length / 1000:.2f} km): {' -> '.join(shown)}")
    if answer.charging_stops:
        print("Charging stops:")
        print(f"  {'node':<16} {'added [kWh]':>11} {'time [min]':>10} {'SoC in':>7} {'SoC out':>8}")
        for s in answer.charging_stops:
            print(
                f"  {s.node:<16} {s.energy_wh / 1000:>11.2f} {s.duration_s / 60:>10.1f} "
                f"{100 * s.soc_arrival:>6.1f}% {100 * s.soc_departure:>7.1f}%"
            )
    else:
        print("Charging stops: none")
    print(f"Energy drawn  {answer.energy_wh / 1000:.3f} kWh")
    print(f"Drive time    {_hms(answer.drive_time_s)}")
    print(f"Charge time   {_hms(answer.charge_time_s)}")
    for leg in answer.legs:
        print(f"Leg {leg.origin} -> {leg.destination}: drive {_hms(leg.drive_time_s)}, "
              f"charge {_hms(leg.charge_time_s)}, dwell {_hms(leg.dwell_s)}, "
              f"SoC on arrival {100 * leg.soc_arrival:.1f} %")  # fmt: skip
    print(f"Total time    {_hms(answer.total_time_s)}")
    print(f"Final SoC     {100 * answer.soc_final:.1f} %")


def run(args) -> int:
    from planner import plan
    from planner.errors import PlannerError, PlannerFault

    query, network = load_query(args.query, args.network)
    try:
        answer = plan(query, network=network)
    except PlannerFault:
        raise  # not the input's fault (exit 1)
    except PlannerError as exc:
        field = getattr(exc, "field", None)
        prefix = f"{field}: " if field and field not in str(exc) else ""
        raise ValueError(f"{args.query}: {prefix}{exc}") from None
    if args.json:
        json.dump(answer.model_dump(), sys.stdout)
        sys.stdout.write("\n")
    else:
        _print_answer(query, answer, network)
    return 0 if answer.feasible else 1
