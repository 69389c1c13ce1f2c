"""Planner latency with curved chargers on the shared grid, beside networkx.dijkstra_path.

    python benchmarks/planner_curved.py N --json [--queries K] [--objective time|energy]
        [--grid-script PATH]

The N x N grid of the shared generator (imported by path) with its chargers replaced by a
curved charger on every third node (node order): rated 150, 50 or 22 kW in turn, full power to
SoC 0.5, then falling linearly to 60 % at 0.8 and to 20 % at 1.0. Time-optimal queries with a
10 kWh battery at soc_initial 0.12, soc_min 0.10, soc_max 1.0 (most routes must charge, often
more than once); ``--objective energy`` asks for the least energy, ties broken by time,
instead. Reports p50 / p95 / worst planner latency, how many answers say they are
exact (and how many fell back to the grid label search at the exact search's label cap)
and the networkx.dijkstra_path p50 on travel time over the same graph and queries,
all measured in the same run. Numba compilation is excluded (warm-up first).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import networkx as nx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BATTERY = {"capacity_wh": 10000.0, "soc_initial": 0.12, "soc_min": 0.10, "soc_max": 1.0}
POWERS_W = (150e3, 50e3, 22e3)


def curved_chargers(node_ids):
    """A curved charger on every third node, powers in turn from :data:`POWERS_W`."""
    out = []
    for k, node in enumerate(node_ids[::3]):
        p = POWERS_W[k % len(POWERS_W)]
        curve = [[0.0, p], [0.5, p], [0.8, 0.6 * p], [1.0, 0.2 * p]]
        out.append({"node": node, "power_w": p, "curve": curve})
    return out


def _load_generator(path: Path):
    spec = importlib.util.spec_from_file_location("grid_network", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _ms(values, q):
    return float(np.percentile(np.asarray(values) * 1e3, q))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int, help="grid size N (N x N nodes)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--queries", type=int, default=100, help="number of queries (default 100)")
    ap.add_argument(
        "--objective", choices=("time", "energy"), default="time", help="query objective"
    )
    ap.add_argument(
        "--grid-script",
        type=Path,
        default=ROOT.parent / "shared" / "bench" / "grid_network.py",
        help="path of the shared grid generator",
    )
    args = ap.parse_args(argv)
    if not args.grid_script.exists():
        print(f"grid generator not found: {args.grid_script}", file=sys.stderr)
        return 2

    from planner import load_network, plan, warm_up

    gen = _load_generator(args.grid_script)
    data = gen.build(args.n)
    data["chargers"] = curved_chargers([nd["id"] for nd in data["nodes"]])
    vehicle = data.pop("vehicle")
    net = load_network(data)
    pairs = gen.queries(args.n, args.queries)
    g = net.graph
    for _u, _v, d in g.edges(data=True):
        d["time_s"] = d["length_m"] / d["speed_mps"]

    def query(o, d):
        return {
            "vehicle": vehicle,
            "battery": BATTERY,
            "origin": o,
            "destination": d,
            "objective": args.objective,
        }

    warm_up()
    for o, d in pairs[:3]:
        plan(query(o, d), network=net)
    lat, answers = [], []
    for o, d in pairs:
        ts = time.perf_counter()
        a = plan(query(o, d), network=net)
        lat.append(time.perf_counter() - ts)
        answers.append(a)
    nx_lat = []
    for o, d in pairs:
        ts = time.perf_counter()
        nx.dijkstra_path(g, o, d, weight="time_s")
        nx_lat.append(time.perf_counter() - ts)
    nx_p50 = _ms(nx_lat, 50)
    feas = [a for a in answers if a.feasible]
    res = {
        "p50_ms": _ms(lat, 50),
        "p95_ms": _ms(lat, 95),
        "worst_ms": float(max(lat) * 1e3),
        "mean_ms": float(np.mean(lat) * 1e3),
        "feasible": len(feas),
        "with_charging": sum(1 for a in feas if a.charging_stops),
        "max_charging_stops": max((len(a.charging_stops) for a in feas), default=0),
        "exact": sum(1 for a in feas if a.reason and "exact" in a.reason),
        # answers of the grid label search after the exact search met its label cap
        "label_cap_fallbacks": sum(1 for a in feas if a.reason and "grid" in a.reason),
    }
    out = {
        "n": args.n,
        "nodes": net.n_nodes,
        "edges": net.n_edges,
        "chargers": len(net.chargers),
        "queries": len(pairs),
        "objective": args.objective,
        "battery": BATTERY,
        "jit_excluded": True,
        "planner": res,
        "networkx_dijkstra_path_p50_ms": nx_p50,
        "ratio_p95_to_networkx_p50": res["p95_ms"] / nx_p50,
        "ratio_worst_to_networkx_p50": res["worst_ms"] / nx_p50,
        "goal": {"p95_ratio_max": 20.0, "worst_ratio_max": 100.0},
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(
            f"grid {args.n}x{args.n} curved, {args.objective}: p50 {res['p50_ms']:.2f} ms, "
            f"p95 {res['p95_ms']:.2f} ms, worst {res['worst_ms']:.1f} ms; "
            f"networkx p50 {nx_p50:.2f} ms; "
            f"{res['exact']}/{res['feasible']} exact"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
