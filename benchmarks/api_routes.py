#!/usr/bin/env python3
"""``POST /v1/routes`` over loopback HTTP against a stored grid network, beside the library call.

    python benchmarks/api_routes.py [--n 50] [--queries 300] [--concurrency 8] [--json]

Steps, all in one run:

1. write the standard N x N benchmark grid with ``grid_network.py`` (``--grid-script``; default
   ``../shared/bench/grid_network.py`` next to the project) and take its query set (origin /
   destination pairs from ``random.Random(7)``) and reference vehicle;
2. the library: ``planner.plan(query, network)`` with a network preloaded by
   ``planner.load_network(path)``, sequentially, per query [ms];
3. the service: ``evplan serve`` (uvicorn, uvloop/httptools when installed) in a subprocess on
   127.0.0.1 with a fresh SQLite file; the network is stored once with ``PUT
   /v1/networks/grid`` and the vehicle with ``PUT /v1/vehicles/ref``; every request is
   ``{"network_id": "grid", "vehicle_id": "ref", "origin", "destination", "objective"}``,
   validated and routed by FastAPI like any other and planned in a worker thread (the event
   loop never runs the search), so the figures include that thread hand-off;
4. a load generator (asyncio, keep-alive connections, pre-encoded requests) sends the same
   queries with ``--concurrency`` requests in flight, then one at a time.

5. for scale, the same requests one at a time to a constant-answer ASGI app on the same
   uvicorn setup (the floor of any Python ASGI service here, client included), and to a
   bare asyncio server that answers every request with constant bytes without any HTTP
   framework (the floor of the load generator and the loopback alone).

Figures: requests per second, p50/p99 latency [ms] at the given concurrency and at
concurrency 1, and the library's p50/p99. The HTTP overhead at p50 is
``(p50_http - p50_library) / p50_library`` at concurrency 1 (the same request stream, one at
a time); at concurrency 8 the per-request cost ``1 / rps`` is compared with the library's mean
time per call (latency there is mostly queueing behind the other requests in flight, which
the library call alone never sees).
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.util
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_GRID = ROOT.parent / "shared" / "bench" / "grid_network.py"


async def floor_app(scope, receive, send):
    """The least an ASGI app can do: read the body, answer a constant (the HTTP floor)."""
    if scope["type"] != "http":
        return
    while (await receive()).get("more_body"):
        pass
    body = b'{"feasible": true}'
    headers = [(b"content-type", b"application/json"), (b"content-length", b"%d" % len(body))]
    await send({"type": "http.response.start", "status": 200, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class _RawFloor(asyncio.Protocol):
    """Answer every request (headers + Content-Length body) with constant bytes."""

    RESPONSE = (
        b"HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: 18\r\n\r\n"
        b'{"feasible": true}'
    )

    def connection_made(self, transport):
        self.transport = transport
        self.buf = b""

    def data_received(self, data):
        self.buf += data
        while True:
            end = self.buf.find(b"\r\n\r\n")
            if end < 0:
                return
            length = 0
            for line in self.buf[:end].split(b"\r\n")[1:]:
                if line[:15].lower() == b"content-length:":
                    length = int(line[15:])
            if len(self.buf) < end + 4 + length:
                return
            self.buf = self.buf[end + 4 + length :]
            self.transport.write(self.RESPONSE)


def _raw_floor_server(port: int) -> None:
    async def serve():
        loop = asyncio.get_running_loop()
        server = await loop.create_server(_RawFloor, "127.0.0.1", port)
        async with server:
            await server.serve_forever()

    try:
        import uvloop

        uvloop.run(serve())
    except ImportError:
        asyncio.run(serve())


def _floor_latencies(command_for_port, cwd, env, bodies, passes: int) -> list[list[float]]:
    """Start a floor server, send ``bodies`` one at a time (one warm-up pass, then ``passes``),
    stop it; the latencies of each pass."""
    port = _free_port()
    proc = _start(command_for_port(port), cwd, env, port)
    try:
        requests = [_request_bytes(port, "/v1/routes", b) for b in bodies]
        _run_load(port, requests, 1)
        return [_run_load(port, requests, 1)[0] for _ in range(passes)]
    finally:
        _stop(proc)


def _start(cmd, cwd, env, port):
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, start_new_session=True)
    deadline = time.monotonic() + 60
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1):
                return proc
        except OSError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            _stop(proc)
            raise RuntimeError(f"server did not start: {' '.join(cmd)}")
        time.sleep(0.1)


def _stop(proc) -> None:
    if proc.poll() is not None:
        return
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _load_grid_module(path: Path):
    spec = importlib.util.spec_from_file_location("grid_network", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _pct(values, q) -> float:
    return float(np.percentile(np.asarray(values) * 1e3, q))


# ---------------------------------------------------------------------------------------------
# load generator: raw HTTP/1.1 over asyncio streams, keep-alive
# ---------------------------------------------------------------------------------------------
def _get_bytes(port: int, path: str) -> bytes:
    return f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode()


def _request_bytes(port: int, path: str, body: bytes, extra_headers: str = "") -> bytes:
    return (
        f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
        f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n{extra_headers}\r\n"
    ).encode() + body


async def _read_response(reader) -> tuple[int, bytes]:
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.split(b"\r\n")
    status = int(lines[0].split()[1])
    length = 0
    for line in lines[1:]:
        if line[:15].lower() == b"content-length:":
            length = int(line[15:])
    body = await reader.readexactly(length) if length else b""
    return status, body


async def _load(port: int, requests: list[bytes], concurrency: int) -> tuple[list[float], float]:
    queue = list(enumerate(requests))
    queue.reverse()
    latencies = [0.0] * len(requests)
    failures = []

    async def worker():
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        try:
            while queue:
                i, req = queue.pop()
                t0 = time.perf_counter()
                writer.write(req)
                status, body = await _read_response(reader)
                latencies[i] = time.perf_counter() - t0
                if status != 200:
                    failures.append((status, body[:200]))
        finally:
            writer.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(worker() for _ in range(concurrency)))
    wall = time.perf_counter() - t0
    if failures:
        raise RuntimeError(f"{len(failures)} requests failed, first: {failures[0]}")
    return latencies, wall


def _run_load(port, requests, concurrency):
    try:
        import uvloop

        return uvloop.run(_load(port, requests, concurrency))
    except ImportError:
        return asyncio.run(_load(port, requests, concurrency))


# ---------------------------------------------------------------------------------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="grid size N (default 50)")
    ap.add_argument("--queries", type=int, default=300, help="queries per pass (default 300)")
    ap.add_argument("--concurrency", type=int, default=8, help="requests in flight (default 8)")
    ap.add_argument("--objective", choices=["time", "energy"], default="time")
    ap.add_argument("--workers", type=int, default=1, help="uvicorn worker processes")
    ap.add_argument("--grid-script", type=Path, default=DEFAULT_GRID, help="grid_network.py")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved passes; medians reported")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--raw-floor-server", type=int, metavar="PORT", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.raw_floor_server:
        _raw_floor_server(args.raw_floor_server)
        return 0
    if not args.grid_script.exists():
        ap.error(f"--grid-script: not found: {args.grid_script}")
    if args.queries < 10 or args.concurrency < 1 or args.n < 2 or args.repeat < 1:
        ap.error("--queries >= 10, --concurrency >= 1, --n >= 2 and --repeat >= 1 are needed")

    import planner

    tmp = Path(tempfile.mkdtemp(prefix="evplan-bench-"))
    grid_path = tmp / f"grid{args.n}.json"
    subprocess.run(
        [sys.executable, str(args.grid_script), str(args.n), str(grid_path)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    grid = json.loads(grid_path.read_text())
    vehicle = grid["vehicle"]
    pairs = _load_grid_module(args.grid_script).queries(args.n, args.queries)

    # -- library: preloaded network, sequential ------------------------------------------------
    network = planner.load_network(grid_path)
    queries = [
        {"vehicle": vehicle, "origin": o, "destination": d, "objective": args.objective}
        for o, d in pairs
    ]
    answers = [planner.plan(q, network) for q in queries]  # warm-up: compile, fill caches

    def library_pass():
        lat = []
        for q in queries:
            t0 = time.perf_counter()
            planner.plan(q, network)
            lat.append(time.perf_counter() - t0)
        return lat

    # -- service -------------------------------------------------------------------------------
    port = _free_port()
    env = dict(os.environ)
    env.pop("EVPLAN_API_KEY", None)
    cmd = [sys.executable, "-m", "api.cli", "serve", "--port", str(port), "--db", str(tmp / "db")]
    cmd += ["--workers", str(args.workers), "--log-level", "warning", "--no-access-log"]
    server = subprocess.Popen(cmd, cwd=ROOT, env=env, start_new_session=True)
    try:
        import httpx

        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if server.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("the server did not start")
            time.sleep(0.1)
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as c:
            net_doc = {k: grid[k] for k in ("nodes", "edges", "chargers")}
            r = c.put("/v1/networks/grid", json=net_doc)
            r.raise_for_status()
            c.put("/v1/vehicles/ref", json=vehicle).raise_for_status()
        bodies = [
            json.dumps(
                {
                    "network_id": "grid",
                    "vehicle_id": "ref",
                    "origin": o,
                    "destination": d,
                    "objective": args.objective,
                }  # fmt: skip
            ).encode()
            for o, d in pairs
        ]
        requests = [_request_bytes(port, "/v1/routes", b) for b in bodies]
        # warm-up: every worker loads the network, compiles its kernels
        _run_load(port, requests * max(1, args.workers), args.concurrency)
        # the answers are the library's
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as c:
            for b, a in list(zip(bodies, answers, strict=True))[:20]:
                got = c.post("/v1/routes", content=b, headers={"content-type": "application/json"})
                if got.json() != json.loads(a.model_dump_json()):
                    raise RuntimeError("HTTP answer differs from the library's")
        # passes interleaved, so that load from elsewhere on the machine hits all alike
        passes = []
        for _ in range(args.repeat):
            lib = library_pass()
            conc, wall_c = _run_load(port, requests, args.concurrency)
            seq, wall_1 = _run_load(port, requests, 1)
            passes.append((lib, conc, wall_c, seq, wall_1))
        health, _ = _run_load(port, [_get_bytes(port, "/healthz")] * len(requests), 1)
    finally:
        _stop(server)
    # the floors: the same requests, one at a time, to a constant-answer ASGI app on the same
    # uvicorn setup, and to a bare asyncio server answering constant bytes
    here = Path(__file__).resolve()
    fcmd = [sys.executable, "-m", "uvicorn", "api_routes:floor_app", "--log-level", "warning"]
    fcmd += ["--no-access-log"]
    for mod, opt in (("uvloop", "--loop"), ("httptools", "--http")):
        if importlib.util.find_spec(mod) is not None:
            fcmd += [opt, mod]
    floor = _floor_latencies(
        lambda p: [*fcmd, "--port", str(p)], here.parent, env, bodies, args.repeat
    )
    raw_floor = _floor_latencies(
        lambda p: [sys.executable, str(here), "--raw-floor-server", str(p)],
        ROOT,
        env,
        bodies,
        args.repeat,
    )

    def med(fn):
        return statistics.median(fn(*p) for p in passes)

    lib_mean = med(lambda lib, *_: statistics.fmean(lib))
    out = {
        "grid": args.n,
        "queries": len(pairs),
        "objective": args.objective,
        "workers": args.workers,
        "concurrency": args.concurrency,
        "repeat": args.repeat,
        "library": {
            "p50_ms": med(lambda lib, *_: _pct(lib, 50)),
            "p99_ms": med(lambda lib, *_: _pct(lib, 99)),
            "mean_ms": lib_mean * 1e3,
        },
        "http": {
            "rps": med(lambda lib, conc, wall_c, *_: len(conc) / wall_c),
            "p50_ms": med(lambda lib, conc, *_: _pct(conc, 50)),
            "p99_ms": med(lambda lib, conc, *_: _pct(conc, 99)),
        },
        "http_sequential": {
            "rps": med(lambda lib, conc, wall_c, seq, wall_1: len(seq) / wall_1),
            "p50_ms": med(lambda lib, conc, wall_c, seq, wall_1: _pct(seq, 50)),
            "p99_ms": med(lambda lib, conc, wall_c, seq, wall_1: _pct(seq, 99)),
        },
    }
    out["healthz_sequential_p50_ms"] = _pct(health, 50)
    # medians over passes, as for the other figures
    out["http_floor_sequential_p50_ms"] = statistics.median(_pct(f, 50) for f in floor)
    out["transport_floor_sequential_p50_ms"] = statistics.median(_pct(f, 50) for f in raw_floor)
    lp50 = out["library"]["p50_ms"]
    out["http_overhead_p50_ms"] = out["http_sequential"]["p50_ms"] - lp50
    out["http_overhead_p50_pct"] = 100.0 * out["http_overhead_p50_ms"] / lp50
    per_request_ms = 1e3 / out["http"]["rps"]
    out["http_per_request_ms_at_concurrency"] = per_request_ms
    out["http_overhead_per_request_pct_at_concurrency"] = (
        100.0 * (per_request_ms - lib_mean * 1e3) / (lib_mean * 1e3)
    )
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.n}x{args.n} grid, {len(pairs)} {args.objective} queries, "
              f"{args.workers} worker(s), medians of {args.repeat} passes")  # fmt: skip
        print(f"library call      p50 {lp50:8.3f} ms  p99 {out['library']['p99_ms']:8.3f} ms"
              f"  mean {lib_mean * 1e3:.3f} ms")  # fmt: skip
        h, s = out["http"], out["http_sequential"]
        print(f"HTTP c={args.concurrency:<3d}        p50 {h['p50_ms']:8.3f} ms  p99 "
              f"{h['p99_ms']:8.3f} ms  {h['rps']:8.0f} req/s")  # fmt: skip
        print(f"HTTP c=1          p50 {s['p50_ms']:8.3f} ms  p99 {s['p99_ms']:8.3f} ms"
              f"  {s['rps']:8.0f} req/s")  # fmt: skip
        print(f"GET /healthz c=1  p50 {out['healthz_sequential_p50_ms']:8.3f} ms "
              "(the round trip of the smallest request)")  # fmt: skip
        print(f"HTTP floor c=1    p50 {out['http_floor_sequential_p50_ms']:8.3f} ms "
              "(constant-answer ASGI app, same server and client)")  # fmt: skip
        print(f"bare floor c=1    p50 {out['transport_floor_sequential_p50_ms']:8.3f} ms "
              "(bare asyncio server, constant bytes: client + loopback)")  # fmt: skip
        print(f"HTTP overhead at p50 (c=1): {out['http_overhead_p50_ms']:.3f} ms = "
              f"{out['http_overhead_p50_pct']:.0f} % of the library call")  # fmt: skip
        print(f"per request at c={args.concurrency}: {per_request_ms:.3f} ms vs library mean "
              f"{lib_mean * 1e3:.3f} ms: "
              f"{out['http_overhead_per_request_pct_at_concurrency']:.0f} % overhead")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
