"""Cost of the GeoJSON answer of a route, beside the plan it describes, in the same run.

    python benchmarks/route_geojson.py [N] [--queries K]

On the N x N benchmark grid (``planner.grid``, default 50), for K random origin-destination
pairs with a battery low enough that most routes charge (soc_initial 0.15, soc_min 0.05,
soc_max 0.8), times ``planner.plan`` and then :func:`api.services.geojson.feature_collection`
of its answer (the walk re-simulated, the features built), and ``POST /v1/routes`` on the
stored grid in-process (ASGI, no sockets) as JSON and as ``?format=geojson``. Prints one JSON
object: p50 / p95 [ms] of each, the answer sizes [bytes], and how many routes charged.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

BATTERY = {"capacity_wh": 40000.0, "soc_initial": 0.15, "soc_min": 0.05, "soc_max": 0.8}


def _ms(values) -> dict:
    a = np.asarray(values) * 1e3
    return {
        "p50": round(float(np.percentile(a, 50)), 3),
        "p95": round(float(np.percentile(a, 95)), 3),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("n", nargs="?", type=int, default=50, help="grid side [nodes]")
    parser.add_argument("--queries", type=int, default=200, help="queries timed")
    args = parser.parse_args(argv)

    import warnings

    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

    import planner
    from api.app import create_app
    from api.services.geojson import feature_collection
    from energy_model.vehicle import Battery, Vehicle
    from planner.energy import edge_energy_wh, edge_time_s
    from planner.grid import grid_network, grid_queries

    spec = grid_network(args.n)
    vehicle = Vehicle.model_validate(spec.pop("vehicle"))
    net = planner.load_network(spec)
    battery = Battery(**BATTERY)
    pairs = grid_queries(args.n, args.queries)
    energy, time_s = edge_energy_wh(net, vehicle), edge_time_s(net, vehicle)

    def query(o, d):
        return {"vehicle": vehicle, "battery": battery, "origin": o, "destination": d}

    for o, d in pairs[:5]:  # compile / load the kernels
        planner.plan(query(o, d), network=net)
    t_plan, t_geo, charged = [], [], 0
    for o, d in pairs:
        t0 = time.perf_counter()
        answer = planner.plan(query(o, d), network=net)
        t1 = time.perf_counter()
        feature_collection(net, energy, time_s, battery, answer, o, d)
        t2 = time.perf_counter()
        t_plan.append(t1 - t0)
        t_geo.append(t2 - t1)
        charged += bool(answer.charging_stops)

    http = {"json": [], "geojson": []}
    size = {"json": [], "geojson": []}
    with TestClient(create_app(None)) as c:
        assert c.put("/v1/networks/grid", json=spec).status_code == 201
        assert c.put("/v1/vehicles/ref", json=vehicle.model_dump(exclude_none=True)).is_success
        body = {"network_id": "grid", "vehicle_id": "ref", "battery": BATTERY}
        for o, d in pairs[:5]:
            c.post("/v1/routes?format=geojson", json={**body, "origin": o, "destination": d})
        for o, d in pairs:
            for fmt in ("json", "geojson"):
                t0 = time.perf_counter()
                r = c.post(f"/v1/routes?format={fmt}", json={**body, "origin": o, "destination": d})
                http[fmt].append(time.perf_counter() - t0)
                assert r.status_code == 200, r.text
                size[fmt].append(len(r.content))
    out = {
        "grid": args.n,
        "queries": len(pairs),
        "charged": charged,
        "plan_ms": _ms(t_plan),
        "feature_collection_ms": _ms(t_geo),
        "http_json_ms": _ms(http["json"]),
        "http_geojson_ms": _ms(http["geojson"]),
        "answer_bytes_p50": {k: int(np.median(v)) for k, v in size.items()},
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
