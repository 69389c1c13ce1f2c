"""Planner latency on the shared benchmark grid, beside networkx.dijkstra_path in the same run.

    python benchmarks/planner_grid.py N --json [--queries K] [--grid-script PATH]

Builds the N x N grid with the shared generator (imported by path), loads it once, then times
``planner.plan`` per query for three kinds -- ``time`` (time-optimal, the vehicle's battery),
``energy`` (energy-optimal under the battery constraint, the vehicle's battery) and
``charging`` (time-optimal, battery soc_initial 0.15, soc_min 0.05, soc_max 0.8, so most routes
need a charging stop) -- and ``networkx.dijkstra_path`` on travel time over the same graph and
queries. Every planner answer is provably optimal (see planner.search). Numba compilation is
excluded: kernels are compiled (or loaded from numba's on-disk cache) and a few queries are run
before timing. Prints one JSON object (``--json``) or a table.

Reference on this machine class (RouteE Compass 0.19.5, greedy charging, not optimal):
50x50 time 2.1 ms, energy 4.6 ms, charging 8.3 ms; 200x200 time 16.8 ms, energy 54.7 ms,
charging 273 ms; networkx.dijkstra_path 2.2 ms and 77.5 ms.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import networkx as nx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

COMPASS_MS = {
    50: {"time": 2.1, "energy": 4.6, "charging": 8.3, "networkx": 2.2},
    200: {"time": 16.8, "energy": 54.7, "charging": 273.0, "networkx": 77.5},
}
CHARGING_BATTERY = {"capacity_wh": 40000.0, "soc_initial": 0.15, "soc_min": 0.05, "soc_max": 0.8}


def _load_generator(path: Path):
    spec = importlib.util.spec_from_file_location("grid_network", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _pct(values, q):
    return float(np.percentile(np.asarray(values) * 1e3, q))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int, help="grid size N (N x N nodes)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--queries", type=int, default=100, help="number of queries (default 100)")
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
    t0 = time.perf_counter()
    data = gen.build(args.n)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, f"grid_{args.n}.json")
        with open(path, "w") as f:
            json.dump(data, f)
        t1 = time.perf_counter()
        net = load_network(path)
        t2 = time.perf_counter()
    build_s, load_s = t1 - t0, t2 - t1
    vehicle = data["vehicle"]
    pairs = gen.queries(args.n, args.queries)

    # networkx baseline: travel time on the same graph (attribute set outside the timing)
    g = net.graph
    for _u, _v, d in g.edges(data=True):
        d["time_s"] = d["length_m"] / d["speed_mps"]

    kinds = {
        "time": {"objective": "time"},
        "energy": {"objective": "energy"},
        "charging": {"objective": "time", "battery": CHARGING_BATTERY},
    }

    def query(kind, o, d):
        q = {"vehicle": vehicle, "origin": o, "destination": d}
        q.update(kinds[kind])
        return q

    # warm-up: compile / load cached kernels, fill the per-network energy cache
    tw = time.perf_counter()
    warm_up()
    for kind in kinds:
        for o, d in pairs[:3]:
            plan(query(kind, o, d), network=net)
    warm_s = time.perf_counter() - tw

    results = {}
    answers = {}
    for kind in kinds:
        lat, ans = [], []
        for o, d in pairs:
            q = query(kind, o, d)
            ts = time.perf_counter()
            a = plan(q, network=net)
            lat.append(time.perf_counter() - ts)
            ans.append(a)
        answers[kind] = ans
        feas = [a for a in ans if a.feasible]
        results[kind] = {
            "p50_ms": _pct(lat, 50),
            "p95_ms": _pct(lat, 95),
            "mean_ms": float(np.mean(lat) * 1e3),
            "feasible": len(feas),
            "with_charging": sum(1 for a in feas if a.charging_stops),
        }
    lat = []
    nx_time = []
    for o, d in pairs:
        ts = time.perf_counter()
        p = nx.dijkstra_path(g, o, d, weight="time_s")
        lat.append(time.perf_counter() - ts)
        nx_time.append(sum(g.edges[a, b]["time_s"] for a, b in zip(p, p[1:], strict=False)))
    results["networkx_dijkstra_path"] = {
        "p50_ms": _pct(lat, 50),
        "p95_ms": _pct(lat, 95),
        "mean_ms": float(np.mean(lat) * 1e3),
    }
    nx_p50 = results["networkx_dijkstra_path"]["p50_ms"]
    nx_p95 = results["networkx_dijkstra_path"]["p95_ms"]
    for kind in kinds:
        results[kind]["ratio_p50_to_networkx"] = results[kind]["p50_ms"] / nx_p50
        results[kind]["ratio_p95_to_networkx"] = results[kind]["p95_ms"] / nx_p95
    # sanity: no planner route drives faster than networkx's fastest path, and without
    # charging the time-optimal answer is exactly as fast
    mismatch = 0
    for a, t_nx in zip(answers["time"], nx_time, strict=False):
        if a.feasible and a.drive_time_s < t_nx * (1 - 1e-9) - 1e-6:
            mismatch += 1
        if a.feasible and not a.charging_stops and abs(a.total_time_s - t_nx) > 1e-6 * t_nx:
            mismatch += 1
    out = {
        "n": args.n,
        "nodes": net.n_nodes,
        "edges": net.n_edges,
        "chargers": len(net.chargers),
        "queries": len(pairs),
        "build_s": build_s,
        "load_s": load_s,
        "warm_up_s": warm_s,
        "jit_excluded": True,
        "results": results,
        "time_mismatch_vs_networkx": mismatch,
        "reference_compass_ms": COMPASS_MS.get(args.n),
    }
    ref = COMPASS_MS.get(args.n)
    if ref:
        out["ratio_p50_to_compass"] = {k: results[k]["p50_ms"] / ref[k] for k in kinds}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(
            f"grid {args.n}x{args.n}: {net.n_nodes} nodes, {net.n_edges} edges; "
            f"build {build_s:.2f} s, load {load_s:.2f} s, warm-up {warm_s:.2f} s"
        )
        for k, r in results.items():
            extra = f"  x{r['ratio_p50_to_networkx']:.2f} networkx" if k in kinds else ""
            print(f"{k:24s} p50 {r['p50_ms']:8.2f} ms  p95 {r['p95_ms']:8.2f} ms{extra}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
