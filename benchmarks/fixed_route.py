"""Fixed-route charging (E-VRP-NL instance shipped with frvcpy): the planner beside frvcpy.

    python benchmarks/fixed_route.py --json [--routes K] [--repeat R]

frvcpy (PyPI; Froger, Mendoza, Jabali, Laporte, Computers & Operations Research 2019) solves
the fixed-route vehicle charging problem exactly and ships an instance (40 customers, 9
stations of three charging types with concave piecewise-linear charging functions) with the
known optimal durations of 133 routes. Each route becomes a layered planner network: the
route's stops in order and, between two consecutive stops, a private copy of every station,
the copies fully connected, so that the only freedom is where and how much to charge. Arc
energy comes through a vehicle with ``Km = Kv = 0`` and ``Kt = 3600 N`` (the energy [Wh] of an
arc is then its length [m]); arc time is the instance's travel time plus the service time at
the arc's head, as frvcpy counts it. frvcpy's charging functions are piecewise linear in time,
i.e. piecewise constant power: the planner's curve steps down over 1e-10 of the SoC window.

Per route, the planner's and frvcpy's solve times (median of ``--repeat`` solves each, wall
and CPU time of the solving thread: on a shared machine the CPU time is the steadier figure)
are measured in the same run, and the planner's duration is compared with the known optimum.
Prints one JSON object (``--json``) or a table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

STEP = 1e-10  # width of the step between constant-power segments [SoC fraction]


def frvcpy_data():
    """``(instance dict, {route name: {"route", "obj"}})`` shipped with frvcpy, or None."""
    try:
        import frvcpy
    except ImportError:
        return None
    base = Path(frvcpy.__file__).resolve().parent / "test" / "data"
    inst = json.loads((base / "frvcpy-instance.json").read_text())
    routes = json.loads((base / "testdata.json").read_text())
    return inst, routes


def charger_curve(bp: dict, max_q: float):
    """Rated power [W] and curve ``[[soc, power_w], ...]`` of a frvcpy charging function."""
    t = [3600.0 * x for x in bp["time"]]
    q = list(bp["charge"])
    powers = [(q[i + 1] - q[i]) * 3600.0 / (t[i + 1] - t[i]) for i in range(len(q) - 1)]
    curve = []
    for i, p in enumerate(powers):
        a = q[i] / max_q + (STEP if i else 0.0)
        curve += [[a, p], [q[i + 1] / max_q, p]]
    return powers[0], curve


def route_query(inst: dict, route, q_init: float) -> dict:
    """The planner query (layered network inline) of one fixed route."""
    E, T, proc = inst["energy_matrix"], inst["time_matrix"], inst["process_times"]
    max_q = float(inst["max_q"])
    types = {b["cs_type"]: b for b in inst["breakpoints_by_type"]}
    css = [(c["node_id"], types[c["cs_type"]]) for c in inst["css"]]
    nodes, edges, chargers = [], [], []

    def node(name):
        nodes.append({"id": name, "x_m": 0.0, "y_m": 0.0})

    def arc(a, b, i, j):
        e = max(float(E[i][j]), 1e-9)
        t = max(3600.0 * (float(T[i][j]) + float(proc[j])), 1e-9)
        edges.append(
            {"source": a, "target": b, "length_m": e, "speed_mps": e / t, "terrain": "arc"}
        )

    stops = [f"s{k}" for k in range(len(route))]
    for s in stops:
        node(s)
    for k in range(len(route) - 1):
        a, b = route[k], route[k + 1]
        arc(stops[k], stops[k + 1], a, b)
        copies = []
        for sid, bp in css:
            name = f"c{k}_{sid}"
            node(name)
            power, curve = charger_curve(bp, max_q)
            chargers.append({"node": name, "power_w": power, "curve": curve})
            copies.append((name, sid))
            arc(stops[k], name, a, sid)
            arc(name, stops[k + 1], sid, b)
        for n1, i in copies:
            for n2, j in copies:
                if i != j:
                    arc(n1, n2, i, j)
    vehicle = {
        "Km": 0.0,
        "Kv": 0.0,
        "Kt": {"arc": 3600.0},
        "mass_kg": 1000.0,
        "drivetrain_efficiency": 1.0,
        "regen_efficiency": 0.0,
        "auxiliary_power_w": 0.0,
    }
    return {
        "network": {"nodes": nodes, "edges": edges, "chargers": chargers},
        "vehicle": vehicle,
        "battery": {
            "capacity_wh": max_q,
            "soc_initial": q_init / max_q,
            "soc_min": 0.0,
            "soc_max": 1.0,
        },
        "origin": stops[0],
        "destination": stops[-1],
        "objective": "time",
    }


def _median_time(fn, repeat):
    """Median wall and CPU (this thread) time of ``repeat`` calls [s], and the last result."""
    wall, cpu = [], []
    out = None
    for _ in range(repeat):
        c0, t0 = time.thread_time(), time.perf_counter()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return statistics.median(wall), statistics.median(cpu), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--routes", type=int, default=0, help="first K routes only (0: all 133)")
    ap.add_argument("--repeat", type=int, default=3, help="solves per route and solver")
    args = ap.parse_args(argv)
    data = frvcpy_data()
    if data is None:
        print("frvcpy is not installed (pip install frvcpy)", file=sys.stderr)
        return 2
    import io
    from contextlib import redirect_stdout

    from frvcpy import solver

    import planner

    inst, routes = data
    names = sorted(routes, key=lambda s: int(s.rsplit("_", 1)[1]))
    if args.routes:
        names = names[: args.routes]
    q_init = float(inst["max_q"])
    planner.warm_up()
    rows = []
    for name in names:
        route, obj = routes[name]["route"], float(routes[name]["obj"])
        query = route_query(inst, route, q_init)
        net = planner.load_network(query["network"])
        q = {k: v for k, v in query.items() if k != "network"}
        planner.plan(q, network=net)  # per-network caches, as a service holds them
        t_pl, c_pl, ans = _median_time(
            lambda q=q, net=net: planner.plan(q, network=net), args.repeat
        )

        def frv(route=route):
            with redirect_stdout(io.StringIO()):
                return solver.Solver(inst, route, q_init).solve()

        t_fr, c_fr, (fr_obj, _) = _median_time(frv, args.repeat)
        rows.append(
            {
                "route": name,
                "stops": len(route),
                "known_optimum_h": obj,
                "planner_h": ans.total_time_s / 3600.0 if ans.feasible else None,
                "frvcpy_h": fr_obj,
                "planner_ms": 1e3 * t_pl,
                "frvcpy_ms": 1e3 * t_fr,
                "planner_cpu_ms": 1e3 * c_pl,
                "frvcpy_cpu_ms": 1e3 * c_fr,
                "exact": bool(ans.reason and "exact" in ans.reason),
            }
        )
    gaps = [
        (r["planner_h"] - r["known_optimum_h"]) / r["known_optimum_h"]
        for r in rows
        if r["planner_h"] is not None
    ]
    pl = [r["planner_ms"] for r in rows]
    fr = [r["frvcpy_ms"] for r in rows]
    pl_cpu = [r["planner_cpu_ms"] for r in rows]
    fr_cpu = [r["frvcpy_cpu_ms"] for r in rows]
    out = {
        "routes": len(rows),
        "infeasible": sum(r["planner_h"] is None for r in rows),
        "max_gap_rel": max(gaps) if gaps else None,
        "min_gap_rel": min(gaps) if gaps else None,
        "planner_median_ms": statistics.median(pl),
        "planner_worst_ms": max(pl),
        "frvcpy_median_ms": statistics.median(fr),
        "frvcpy_worst_ms": max(fr),
        "planner_cpu_median_ms": statistics.median(pl_cpu),
        "planner_cpu_worst_ms": max(pl_cpu),
        "frvcpy_cpu_median_ms": statistics.median(fr_cpu),
        "frvcpy_cpu_worst_ms": max(fr_cpu),
        "worst_ratio": max(pl) / max(fr),
        "cpu_worst_ratio": max(pl_cpu) / max(fr_cpu),
        "all_exact": all(r["exact"] for r in rows),
        "per_route": rows,
    }
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            if k != "per_route":
                print(f"{k:>20}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
