#!/usr/bin/env python3
"""Liveness and cheap requests while the worker pool is saturated, and a cold start.

    python benchmarks/api_load.py [--probes 300] [--slow-clients 4] [--trace-points 50000]
                                  [--slow estimate|curved-route] [--grid-n 200]
                                  [--work-workers 2] [--no-work-processes] [--no-cold] [--json]

Steps, all in one run, against ``evplan serve`` in a subprocess on 127.0.0.1 (fresh SQLite
file, one uvicorn worker):

1. cold start: the server starts with an empty numba cache (``NUMBA_CACHE_DIR`` a new
   directory, as after a fresh install); a route query is sent at once, and ``/readyz`` is
   polled: time until ready [s] and latency of that first route query [s];
2. idle baseline: ``--probes`` sequential ``GET /healthz`` and ``GET /v1/vehicles/ute``
   (a stored-document read), 20 ms apart, p50 / p99 [ms];
3. saturated: ``--slow-clients`` clients each post estimates of a ``--trace-points`` GNSS
   trace back to back (about 1 s of work each here), more than the ``--work-workers``
   computation workers, while the same probes run: p50 / p99 [ms] beside the baseline and
   their ratio, and how many slow requests were answered 200 or 503 (queue full / over
   budget). The estimates run in worker processes (the server's default with a database
   file); ``--no-work-processes`` runs them in the server's worker threads instead, for the
   comparison. ``--slow curved-route`` posts time queries across a stored ``--grid-n``
   grid with a curved charger on every third node instead (searched in Python, by charging
   function propagation: in worker processes too). The machine's load average is printed
   with the figures: other programs competing for the cores lengthen both columns.

The goal is a ``/healthz`` p99 under 50 ms while slow work runs.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

GOAL_P99_MS = 50.0

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.grid import grid_network  # noqa: E402
from tests.api.test_app import one_terrain, straight_trace  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(db: str, env_extra: dict, flags=()) -> tuple[subprocess.Popen, str]:
    port = _free_port()
    env = {**os.environ, **env_extra}
    cmd = [sys.executable, "-m", "api.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    cmd += ["--db", db, "--log-level", "warning", "--no-access-log", *flags]
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.05)
    proc.kill()
    raise RuntimeError("the server did not start")


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _probe(url: str, n: int) -> dict:
    out = {"healthz": [], "vehicle": []}
    with httpx.Client(base_url=url, timeout=30) as c:
        for _ in range(n):
            for name, path in (("healthz", "/healthz"), ("vehicle", "/v1/vehicles/ute")):
                t0 = time.perf_counter()
                r = c.get(path)
                dt = time.perf_counter() - t0
                if r.status_code != 200:
                    raise RuntimeError(f"{path}: {r.status_code} {r.text}")
                out[name].append(dt * 1e3)
            time.sleep(0.02)
    return {k: {"p50_ms": float(np.percentile(v, 50)), "p99_ms": float(np.percentile(v, 99))}
            for k, v in out.items()}  # fmt: skip


def cold_start(tmp: str, grid: dict, vehicle: dict) -> dict:
    cache = tempfile.mkdtemp(prefix="numba-cold-", dir=tmp)
    t_start = time.perf_counter()
    proc, url = _start(os.path.join(tmp, "cold.sqlite"), {"NUMBA_CACHE_DIR": cache})
    try:
        t_live = time.perf_counter() - t_start
        query = {"network": grid, "vehicle": vehicle, "origin": "0", "destination": "24"}
        first = {}

        def route():
            t0 = time.perf_counter()
            r = httpx.post(url + "/v1/routes", json=query, timeout=600)
            first["latency_s"] = time.perf_counter() - t0
            first["status"] = r.status_code

        th = threading.Thread(target=route)
        th.start()
        while httpx.get(url + "/readyz", timeout=30).status_code != 200:
            time.sleep(0.1)
        t_ready = time.perf_counter() - t_start
        th.join(600)
        t0 = time.perf_counter()
        again = httpx.post(url + "/v1/routes", json=query, timeout=60)
        warm = time.perf_counter() - t0
        assert again.status_code == 200
    finally:
        _stop(proc)
    return {
        "live_after_s": t_live,
        "ready_after_s": t_ready,
        "first_route_latency_s": first.get("latency_s"),
        "first_route_status": first.get("status"),
        "route_after_ready_ms": warm * 1e3,
    }


def _curved_route(url: str, n: int) -> tuple[str, bytes]:
    """Store the N x N grid with a curved charger on every third node; the path and body of
    a time query across it (its search runs in Python: charging function propagation)."""
    net = grid_network(n)
    vehicle = net.pop("vehicle")
    curve = [[0.0, 20000.0], [0.5, 20000.0], [0.8, 12000.0], [1.0, 4000.0]]
    ids = [node["id"] for node in net["nodes"]]
    net["chargers"] = [{"node": k, "power_w": 20000.0, "curve": curve} for k in ids[::3]]
    with httpx.Client(base_url=url, timeout=600) as c:
        assert c.put("/v1/networks/curved", json=net).status_code in (200, 201)
        assert c.put("/v1/vehicles/grid", json=vehicle).status_code in (200, 201)
    battery = {"capacity_wh": 3000.0, "soc_initial": 0.12, "soc_min": 0.1, "soc_max": 1.0}
    query = {"network_id": "curved", "vehicle_id": "grid", "battery": battery,
             "origin": ids[0], "destination": ids[-1], "payload_kg": 1500.0}  # fmt: skip
    return "/v1/routes", json.dumps(query).encode()


def saturation(tmp: str, args) -> dict:
    flags = ["--work-workers", str(args.work_workers), "--work-queue", "8"]
    if args.no_work_processes:
        flags.append("--no-work-processes")
    proc, url = _start(os.path.join(tmp, "load.sqlite"), {}, flags)
    try:
        with httpx.Client(base_url=url, timeout=60) as c:
            assert c.put("/v1/vehicles/ute", json=one_terrain()).status_code in (200, 201)
            while c.get("/readyz").status_code != 200:
                time.sleep(0.1)
        if args.slow == "curved-route":
            path, body = _curved_route(url, args.grid_n)
        else:
            path = "/v1/estimates"
            body = json.dumps(
                {
                    "trace": straight_trace(args.trace_points),
                    "vehicle_id": "ute",
                    "include_series": False,
                }  # fmt: skip
            ).encode()
        idle = _probe(url, args.probes)
        stop = threading.Event()
        codes: list[int] = []

        def slow_client():
            with httpx.Client(base_url=url, timeout=600) as c:
                while not stop.is_set():
                    r = c.post(path, content=body, headers={"content-type": "application/json"})
                    codes.append(r.status_code)

        threads = [threading.Thread(target=slow_client) for _ in range(args.slow_clients)]
        for th in threads:
            th.start()
        time.sleep(1.0)  # let the pool fill
        load_before = os.getloadavg()[0]
        busy = _probe(url, args.probes)
        load_after = os.getloadavg()[0]
        stop.set()
        for th in threads:
            th.join(600)
    finally:
        _stop(proc)
    ratio = {k: busy[k]["p99_ms"] / idle[k]["p99_ms"] for k in busy}
    return {
        "slow": args.slow,
        "work_in": "threads" if args.no_work_processes else "processes",
        "work_workers": args.work_workers,
        "idle": idle,
        "saturated": busy,
        "p99_ratio_saturated_to_idle": ratio,
        "goal_healthz_p99_ms": GOAL_P99_MS,
        "goal_met": busy["healthz"]["p99_ms"] < GOAL_P99_MS,
        "load_average_1min": [load_before, load_after],
        "cores": os.cpu_count(),
        "slow_answered_200": codes.count(200),
        "slow_answered_503": codes.count(503),
        "slow_other": len(codes) - codes.count(200) - codes.count(503),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--probes", type=int, default=300)
    p.add_argument("--slow-clients", type=int, default=4)
    p.add_argument("--trace-points", type=int, default=50_000)
    p.add_argument(
        "--slow",
        choices=("estimate", "curved-route"),
        default="estimate",
        help="the slow requests: estimates of --trace-points traces, or time queries across "
        "a stored --grid-n grid with curved chargers",
    )
    p.add_argument("--grid-n", type=int, default=200, help="grid size for --slow curved-route")
    p.add_argument("--work-workers", type=int, default=2)
    p.add_argument(
        "--no-work-processes",
        action="store_true",
        help="estimates and curved route searches in the server's worker threads, not in "
        "worker processes (the comparison)",
    )
    p.add_argument("--no-cold", action="store_true", help="skip the cold start")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    g = grid_network(5)
    vehicle = g.pop("vehicle")
    with tempfile.TemporaryDirectory(prefix="evplan-load-") as tmp:
        out = {} if args.no_cold else {"cold_start": cold_start(tmp, g, vehicle)}
        out.update(saturation(tmp, args))
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    if "cold_start" in out:
        cs = out["cold_start"]
        print(f"cold start (empty numba cache): live after {cs['live_after_s']:.1f} s, "
              f"ready after {cs['ready_after_s']:.1f} s, first route query "
              f"{cs['first_route_latency_s']:.1f} s (status {cs['first_route_status']}), "
              f"after ready {cs['route_after_ready_ms']:.1f} ms")  # fmt: skip
    slow = (f"{args.trace_points}-point estimates" if args.slow == "estimate"
            else f"time queries across a {args.grid_n}x{args.grid_n} curved grid")  # fmt: skip
    print(f"saturation: {out['work_workers']} workers ({out['work_in']}), "
          f"{args.slow_clients} clients posting {slow}; "
          f"load average {out['load_average_1min'][0]:.1f} -> "
          f"{out['load_average_1min'][1]:.1f} on {out['cores']} cores")  # fmt: skip
    for name in ("healthz", "vehicle"):
        i, s = out["idle"][name], out["saturated"][name]
        r = out["p99_ratio_saturated_to_idle"][name]
        print(f"{name:8s} idle p50 {i['p50_ms']:.2f} ms p99 {i['p99_ms']:.2f} ms | "
              f"saturated p50 {s['p50_ms']:.2f} ms p99 {s['p99_ms']:.2f} ms | "
              f"p99 ratio {r:.2f}")  # fmt: skip
    met = "met" if out["goal_met"] else "NOT met"
    print(f"goal /healthz p99 < {GOAL_P99_MS:g} ms under saturation: {met}")
    print(f"slow requests: {out['slow_answered_200']} answered 200, "
          f"{out['slow_answered_503']} 503, {out['slow_other']} other")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
