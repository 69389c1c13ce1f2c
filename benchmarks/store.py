#!/usr/bin/env python3
"""Stored-document throughput over HTTP: SQLite against PostgreSQL, one and two instances.

    python benchmarks/store.py [--requests 2000] [--concurrency 8] [--n 20] [--repeat 3] [--json]

Steps, all in one run, for each backend (a fresh SQLite file; a fresh database on a
throw-away PostgreSQL server started from the machine's binaries, as the tests do) and for
one and two ``evplan serve`` instances on that database:

1. start the instances (uvicorn, one worker each) on 127.0.0.1;
2. store the ``--n`` x ``--n`` benchmark grid (``planner.grid.grid_network``) and its
   reference vehicle once;
3. ``PUT /v1/vehicles/{id}``: ``--requests`` writes of new ids (each one transaction,
   acknowledged after commit);
4. ``GET /v1/vehicles/ref``: ``--requests`` reads of one stored vehicle;
5. ``POST /v1/routes`` by stored ids (``network_id``, ``vehicle_id``): ``--requests`` route
   queries of ``planner.grid.grid_queries``, each looking up the two revisions in the store
   and planning on the cached network.

A load generator (asyncio, keep-alive connections, pre-encoded requests) keeps
``--concurrency`` requests in flight, spread evenly over the instances. Figures: requests per
second and p50 / p99 latency [ms] per operation, the median of ``--repeat`` runs of every
configuration, interleaved (each run's requests per second are listed too); SQLite with one
instance is the baseline measured in the same run. The load generator runs on the same
machine as the instances and the database server, so the figures are relative, not a
capacity.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.pg_server import PgServer, find_bin_dir, free_port  # noqa: E402

OPERATIONS = ("put", "get", "route")


def _start(db: str) -> tuple[subprocess.Popen, int]:
    import httpx

    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("EVPLAN_")}
    cmd = [sys.executable, "-m", "api.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    cmd += ["--db", db, "--log-level", "warning", "--no-access-log"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 120
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"evplan serve --db {db} exited with {proc.returncode}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                return proc, port
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError("evplan serve did not answer /healthz within 120 s")
        time.sleep(0.1)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def _request(method: str, port: int, path: str, body: bytes = b"") -> bytes:
    head = f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
    if body:
        head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
    return (head + "\r\n").encode() + body


async def _read_response(reader) -> int:
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.split(b"\r\n")
    status = int(lines[0].split()[1])
    length = 0
    for line in lines[1:]:
        if line[:15].lower() == b"content-length:":
            length = int(line[15:])
    if length:
        await reader.readexactly(length)
    return status


async def _load(ports: list[int], requests: list[list[bytes]], concurrency: int):
    """``requests[k]`` go to ``ports[k]``; ``concurrency`` connections spread over them."""
    queues = [list(reversed(list(enumerate(reqs)))) for reqs in requests]
    latencies = [[0.0] * len(reqs) for reqs in requests]
    failures = []

    async def worker(k):
        reader, writer = await asyncio.open_connection("127.0.0.1", ports[k])
        queue = queues[k]
        try:
            while queue:
                i, req = queue.pop()
                t0 = time.perf_counter()
                writer.write(req)
                status = await _read_response(reader)
                latencies[k][i] = time.perf_counter() - t0
                if status >= 300:
                    failures.append(status)
        finally:
            writer.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(worker(c % len(ports)) for c in range(concurrency)))
    wall = time.perf_counter() - t0
    if failures:
        raise RuntimeError(f"{len(failures)} requests failed, first status {failures[0]}")
    return [x for lat in latencies for x in lat], wall


def _run(ports, requests, concurrency):
    try:
        import uvloop

        return uvloop.run(_load(ports, requests, concurrency))
    except ImportError:
        return asyncio.run(_load(ports, requests, concurrency))


def _figures(latencies: list[float], wall_s: float) -> dict:
    lat_ms = np.asarray(latencies) * 1e3
    return {
        "rps": round(len(latencies) / wall_s, 1),
        "p50_ms": round(float(np.percentile(lat_ms, 50)), 3),
        "p99_ms": round(float(np.percentile(lat_ms, 99)), 3),
        "requests": len(latencies),
    }


def measure(db: str, instances: int, args) -> dict:
    """Figures of every operation against ``instances`` services on the database ``db``."""
    import httpx

    from planner.grid import grid_network, grid_queries

    grid = grid_network(args.n)
    vehicle = grid.pop("vehicle")  # the grid's reference vehicle
    procs = []
    try:
        for _ in range(instances):
            procs.append(_start(db))
        ports = [port for _, port in procs]
        with httpx.Client(base_url=f"http://127.0.0.1:{ports[0]}", timeout=60) as c:
            c.put("/v1/networks/grid", json=grid).raise_for_status()
            c.put("/v1/vehicles/ref", json=vehicle).raise_for_status()
        vehicle_bytes = json.dumps(vehicle).encode()
        pairs = grid_queries(args.n, args.requests)
        queries = [pairs[i % len(pairs)] for i in range(args.requests)]
        per = [range(k, args.requests, instances) for k in range(instances)]
        requests = {
            "put": [
                [
                    _request("PUT", ports[k], f"/v1/vehicles/w{instances}-{i}", vehicle_bytes)
                    for i in per[k]
                ]
                for k in range(instances)
            ],  # fmt: skip
            "get": [
                [_request("GET", ports[k], "/v1/vehicles/ref") for _ in per[k]]
                for k in range(instances)
            ],
            "route": [
                [
                    _request(
                        "POST",
                        ports[k],
                        "/v1/routes",
                        json.dumps(
                            {
                                "network_id": "grid",
                                "vehicle_id": "ref",
                                "origin": queries[i][0],
                                "destination": queries[i][1],
                                "objective": "time",
                            }
                        ).encode(),
                    )
                    for i in per[k]
                ]
                for k in range(instances)
            ],
        }
        # warm-up: compile the planner kernels, load the network into every instance
        warm = [[r[: max(1, len(r) // 20)] for r in requests["route"]]]
        _run(ports, warm[0], instances)
        out = {}
        for op in OPERATIONS:
            lat, wall = _run(ports, requests[op], args.concurrency)
            out[op] = _figures(lat, wall)
        return out
    finally:
        for proc, _ in procs:
            _stop(proc)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--requests", type=int, default=2000, help="requests per operation")
    ap.add_argument("--concurrency", type=int, default=8, help="requests in flight")
    ap.add_argument("--n", type=int, default=20, help="grid size (n x n nodes)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of every configuration")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.requests < 1 or args.concurrency < 1 or args.n < 2 or args.repeat < 1:
        ap.error("--requests, --concurrency and --repeat must be >= 1, --n >= 2")

    # a termination still stops the instances and the database server (the finally blocks)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    bin_dir = find_bin_dir()
    server = None if bin_dir is None else PgServer(bin_dir).__enter__()
    runs: dict = {}  # (backend, instances) -> list of figures, one per repeat
    try:
        with tempfile.TemporaryDirectory(prefix="evplan-bench-") as tmp:
            # the configurations interleaved, so that a change of the machine's load during
            # the run touches them all alike; the median over the repeats is reported
            for rep in range(args.repeat):
                for instances in (1, 2):
                    db = str(Path(tmp) / f"store-{instances}-{rep}.sqlite")
                    runs.setdefault(("sqlite", instances), []).append(measure(db, instances, args))
                    if server is not None:
                        url = server.create_database(f"bench_{instances}_{rep}")
                        runs.setdefault(("postgresql", instances), []).append(
                            measure(url, instances, args)
                        )
    finally:
        if server is not None:
            server.stop()
    results: dict = {"sqlite": {}, "postgresql": {}}
    for (backend, instances), figs in runs.items():
        results[backend][str(instances)] = {
            op: {
                key: float(np.median([f[op][key] for f in figs]))
                for key in ("rps", "p50_ms", "p99_ms")
            }
            | {"requests": figs[0][op]["requests"], "rps_runs": [f[op]["rps"] for f in figs]}
            for op in OPERATIONS
        }
    if server is None:
        results["postgresql"] = {"skipped": "no PostgreSQL server binaries on this machine"}
    report = {
        "requests_per_operation": args.requests,
        "concurrency": args.concurrency,
        "grid_n": args.n,
        "repeat": args.repeat,
        "cpu_count": os.cpu_count(),
        "baseline": "sqlite, 1 instance",
        "results": results,
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{args.requests} requests per operation, concurrency {args.concurrency}, "
          f"{args.n}x{args.n} grid, {os.cpu_count()} CPUs")  # fmt: skip
    print(f"{'operation':<10}{'backend':<12}{'inst':>5}{'req/s':>10}{'p50 ms':>9}{'p99 ms':>9}"
          f"{'vs base':>9}")  # fmt: skip
    for op in OPERATIONS:
        base = results["sqlite"]["1"][op]["rps"]
        for backend in ("sqlite", "postgresql"):
            for inst in ("1", "2"):
                fig = results[backend].get(inst)
                if not isinstance(fig, dict):
                    continue
                f = fig[op]
                print(
                    f"{op:<10}{backend:<12}{inst:>5}{f['rps']:>10.0f}{f['p50_ms']:>9.2f}"
                    f"{f['p99_ms']:>9.2f}{f['rps'] / base:>8.2f}x"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
