"""Fleet trip energy and batch routing on Dask: serial against one and two workers, same run.

    python benchmarks/fleet.py --json [--vehicle-days 100] [--queries 2000] [--format parquet]

**Fleet estimate.** A synthetic fleet from the project's seeded generator
(:func:`energy_model.studies.fleet_simulation.synthetic_vehicle_day`: full 86,400 s days at
1 Hz, trips of 15-45 min separated by logger-off gaps, 1.5 m GNSS noise) is written as a
Parquet dataset (one file per vehicle-day, ``vehicle_id, time_s, lat_deg, lon_deg,
elevation_m``) or as CSV files, then estimated by :func:`energy_model.fleet.estimate_trips`
serially in this process, and on the library's local cluster
(:func:`energy_model.cluster.local_cluster`) of one and of two single-threaded worker
processes (one task per vehicle-day, each reading its own file). The serial run gets the
workers' one BLAS / OpenMP thread too (set before numpy is imported). Reported: vehicle-days
(traces) per second, trips per second, samples per second, the per-trip cost (serial wall
time / trips, and CPU time / trips, which other processes on a shared machine do not
inflate), the CPU seconds of the workers (their overhead against the serial CPU time,
``cpu_over_serial``), the scaling efficiency ``t_serial / (k t_k)`` of ``k`` workers against
the serial run, the resident memory of each worker after its run, and the CPU seconds of
this process (client and scheduler) during the run. Every Dask run's table is checked equal
to the serial one. Cluster start-up and the workers' first imports (a warm-up task) are not
in the timings; start-up is reported beside them. Wall-clock efficiency needs the cores to
itself: on a machine shared with other work, compare the CPU seconds (and see
``load_average_1min``).

The default is the issue's 100 vehicle-days (about 0.6 s of CPU per vehicle-day, a few
minutes for the whole benchmark on 2 cores).

**Route batch.** ``--queries`` route queries on the 50 x 50 benchmark grid
(:func:`planner.grid_network`, the reference vehicle, ``grid_queries``) through
:func:`planner.plan_many`: serial, one and two workers (the network broadcast once per
cluster, by the warm-up batch, which also loads the compiled kernels in every worker), each
run three times, the median reported as queries per second and efficiency, with the CPU
seconds of the workers (per run) and of this process; the answers are checked equal.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# The serial baseline on the workers' terms: one BLAS / OpenMP thread (before numpy loads).
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

VEHICLE = {
    "Km": 2.78e-5,
    "Kv": 1.946,
    "Kt": {"farm_track": 1661.4},
    "mass_kg": 3200.0,
    "drivetrain_efficiency": 0.85,
    "regen_efficiency": 0.5,
    "auxiliary_power_w": 800.0,
    "cruise_speed_mps": 5.0,
}


def write_fleet(root: Path, vehicle_days: int, fmt: str, seed: int = 0) -> dict:
    """Write the synthetic fleet; returns its size."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from energy_model.io import write_csv_trace
    from energy_model.studies.fleet_simulation import synthetic_vehicle_day

    samples = 0
    for v in range(vehicle_days):
        tr = synthetic_vehicle_day(seed + v, name=f"truck_{v:03d}")
        samples += len(tr)
        if fmt == "parquet":
            table = pa.table(
                {
                    "vehicle_id": [f"truck_{v:03d}"] * len(tr),
                    "time_s": tr.time_s,
                    "lat_deg": tr.lat_deg,
                    "lon_deg": tr.lon_deg,
                    "elevation_m": tr.elevation_m,
                }
            )
            pq.write_table(table, root / f"truck_{v:03d}.parquet")
        else:
            write_csv_trace(tr, root / f"truck_{v:03d}.csv")
    return {"vehicle_days": vehicle_days, "samples": samples}


def start_cluster(n_workers: int):
    from distributed import Client

    from energy_model.cluster import local_cluster

    t0 = time.perf_counter()
    cluster = local_cluster(n_workers, silence_logs=logging.ERROR)  # as dask_client's
    client = Client(cluster)
    client.wait_for_workers(n_workers)
    return cluster, client, time.perf_counter() - t0


def worker_rss_mb(client) -> list[float]:
    def rss():
        import psutil

        return psutil.Process().memory_info().rss / 2**20

    return sorted(round(v, 1) for v in client.run(rss).values())


def worker_cpu_s(client) -> float:
    """CPU seconds (user + system) used so far by all worker processes."""

    def cpu():
        import psutil

        t = psutil.Process().cpu_times()
        return t.user + t.system

    return float(sum(client.run(cpu).values()))


def bench_fleet(root: Path, size: dict, workers: list[int]) -> dict:
    from energy_model.fleet import estimate_trips, trace_sources

    sources = trace_sources(root)
    # warm-up of this process's imports on one small slice, not timed
    estimate_trips(sources[:1], VEHICLE)
    t0, c0 = time.perf_counter(), time.process_time()
    serial = estimate_trips(sources, VEHICLE)
    t_serial, c_serial = time.perf_counter() - t0, time.process_time() - c0
    trips = sum(1 for r in serial if r["trip"] is not None)
    failed = sum(1 for r in serial if r["error"])
    runs = {"serial": {"wall_s": round(t_serial, 2), "cpu_s": round(c_serial, 2)}}
    for k in workers:
        cluster, client, t_start = start_cluster(k)
        try:
            estimate_trips(sources[:k], VEHICLE, client=client)  # warm-up: imports per worker
            c0 = worker_cpu_s(client)
            t0, p0 = time.perf_counter(), time.process_time()
            rows = estimate_trips(sources, VEHICLE, client=client)
            wall, client_cpu = time.perf_counter() - t0, time.process_time() - p0
            cpu = worker_cpu_s(client) - c0
            if rows != serial:
                raise SystemExit(f"{k} workers: the table differs from the serial one")
            runs[f"dask_{k}"] = {
                "workers": k,
                "wall_s": round(wall, 2),
                "efficiency": round(t_serial / (k * wall), 3),
                "speedup": round(t_serial / wall, 3),
                "worker_rss_mb": worker_rss_mb(client),
                "cluster_start_s": round(t_start, 2),
                "cpu_s": round(cpu, 2),
                "cpu_over_serial": round(cpu / c_serial, 3),
                "client_cpu_s": round(client_cpu, 2),
            }
        finally:
            client.close()
            cluster.close()
    for run in runs.values():
        wall = run["wall_s"]
        run["traces_per_s"] = round(size["vehicle_days"] / wall, 3)
        run["trips_per_s"] = round(trips / wall, 2)
        run["samples_per_s"] = round(size["samples"] / wall)
    return {
        **size,
        "trips": trips,
        "failed_trips": failed,
        "per_trip_cost_s": round(t_serial / trips, 4),
        "per_trip_cpu_s": round(c_serial / trips, 4),
        "per_vehicle_day_cost_s": round(t_serial / size["vehicle_days"], 3),
        "runs": runs,
    }


#: Each route batch runs this many times; the median time is reported (a batch is about a
#: second, short enough for other work on the machine to skew one run).
ROUTE_REPEATS = 3


def _median_run(run):
    """``(result, median wall [s], median CPU of this process [s])`` of ROUTE_REPEATS runs."""
    walls, cpus = [], []
    for _ in range(ROUTE_REPEATS):
        t0, c0 = time.perf_counter(), time.process_time()
        result = run()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return result, sorted(walls)[ROUTE_REPEATS // 2], sorted(cpus)[ROUTE_REPEATS // 2]


def bench_routes(n_queries: int, workers: list[int]) -> dict:
    from planner import grid_network, grid_queries, plan_many
    from planner.network import load_network

    spec = grid_network(50)
    net = load_network(spec)
    vehicle = spec["vehicle"]
    pairs = grid_queries(50, n_queries)
    queries = [
        {"id": k, "vehicle": vehicle, "origin": o, "destination": d,
         "objective": "energy" if k % 2 else "time"}
        for k, (o, d) in enumerate(pairs)
    ]  # fmt: skip
    plan_many(queries[:20], net)  # compiled kernels loaded, edge energies cached
    serial, t_serial, c_serial = _median_run(lambda: plan_many(queries, net))
    runs = {"serial": {"wall_s": round(t_serial, 3), "cpu_s": round(c_serial, 3)}}
    for k in workers:
        cluster, client, t_start = start_cluster(k)
        try:
            plan_many(queries[: 20 * k], net, client=client, chunk_size=20)  # warm-up
            c0 = worker_cpu_s(client)
            got, wall, client_cpu = _median_run(lambda c=client: plan_many(queries, net, client=c))
            cpu = (worker_cpu_s(client) - c0) / ROUTE_REPEATS
            if got != serial:
                raise SystemExit(f"{k} workers: answers differ from the serial ones")
            runs[f"dask_{k}"] = {
                "workers": k,
                "wall_s": round(wall, 3),
                "cpu_s": round(cpu, 3),
                "client_cpu_s": round(client_cpu, 3),
                "efficiency": round(t_serial / (k * wall), 3),
                "speedup": round(t_serial / wall, 3),
                "worker_rss_mb": worker_rss_mb(client),
                "cluster_start_s": round(t_start, 2),
            }
        finally:
            client.close()
            cluster.close()
    for run in runs.values():
        run["queries_per_s"] = round(len(queries) / run["wall_s"], 1)
    return {
        "grid": "50x50",
        "queries": len(queries),
        "feasible": sum(1 for a in serial if a.get("feasible")),
        "per_query_cost_ms": round(1e3 * t_serial / len(queries), 3),
        "runs": runs,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--vehicle-days", type=int, default=100, help="synthetic vehicle-days")
    ap.add_argument("--queries", type=int, default=2000, help="route queries on the 50x50 grid")
    ap.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="cluster sizes")
    ap.add_argument("--skip-routes", action="store_true", help="only the fleet estimate")
    args = ap.parse_args(argv)
    t_all = time.perf_counter()
    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "fleet"
        root.mkdir()
        size = write_fleet(root, args.vehicle_days, args.format)
        fleet = bench_fleet(root, size, args.workers)
    fleet["format"] = args.format
    out = {"fleet_estimate": fleet}
    if not args.skip_routes:
        out["route_batch"] = bench_routes(args.queries, args.workers)
    out["machine_cores"] = os.cpu_count()
    # other processes on the machine take cores from the workers: the 1-minute load average
    # at the start and the end says how contended the run was
    out["load_average_1min"] = [round(load_start, 2), round(os.getloadavg()[0], 2)]
    out["total_s"] = round(time.perf_counter() - t_all, 1)
    if args.json:
        print(json.dumps(out))
        return 0
    f = fleet
    print(
        f"fleet estimate: {f['vehicle_days']} vehicle-days, {f['samples']} samples, "
        f"{f['trips']} trips ({f['format']}); per trip {f['per_trip_cost_s'] * 1e3:.1f} ms"
    )
    for name, r in f["runs"].items():
        eff = f"  efficiency {r['efficiency']:.2f}" if "efficiency" in r else ""
        mem = f"  worker RSS {r['worker_rss_mb']} MB" if "worker_rss_mb" in r else ""
        print(f"  {name:<8} {r['wall_s']:>8.2f} s  {r['traces_per_s']:.3f} traces/s{eff}{mem}")
    print(f"load average (1 min) at start and end: {out['load_average_1min']}")
    if "route_batch" in out:
        rb = out["route_batch"]
        print(f"route batch: {rb['queries']} queries on the 50x50 grid")
        for name, r in rb["runs"].items():
            eff = f"  efficiency {r['efficiency']:.2f}" if "efficiency" in r else ""
            print(f"  {name:<8} {r['wall_s']:>8.3f} s  {r['queries_per_s']:.0f} queries/s{eff}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
