#!/usr/bin/env python3
"""Write the geodetic example network and GNSS traversals of it (seeded, reproducible).

    python examples/make_geodetic.py   # farm_geodetic.json, traversals.json and the fleet files

``farm_geodetic.json``: the bundled farm layout (``scenarios/examples/farm_network.json``:
shed with a 22 kW charger, yard, gravel track loop, paddocks; same node ids, elevations,
terrains and speeds) placed on the ground in the Western Australian wheatbelt, nodes in
``lat_deg`` / ``lon_deg`` (local east/north metres from the layout turned into WGS84 with
:func:`energy_model.gnss.enu_to_geodetic`). Edge lengths are left to the geometry (straight
between nodes), the shape a GNSS traversal is matched to.

``traversals.json``: the body of ``POST /v1/networks/{id}/observations``: three drives of the
tractor (``"vehicle_id": "tractor"``, 500 kg on board) from ``home_paddock`` to
``far_paddock`` along ``PATH``, 1 Hz GNSS fixes. Each drive is simulated: the driver holds a
share (0.75-0.95, per drive) of each edge's posted speed, slows to 1.5 m/s through the gate
at every change of terrain and to a stop at the end (0.5 m/s^2 braking, 0.4 m/s^2
acceleration, a first-order speed response of 3 s), with a short standstill at both ends.
The fixes carry the thesis simulator's positioning error
(:func:`energy_model.studies.simulation.gauss_markov`: a time-correlated part of 1.2 m, time
constant 120 s, plus 0.6 m of white noise, on east and north).

The same drives as a small fleet's logs, for the ``evplan fleet`` examples: ``logs/`` (one
CSV a vehicle, the file stem its id: ``tractor_1`` drove the first two, 30 minutes apart,
``tractor_2`` the third; times in seconds of the day), ``fleet.parquet`` (the same rows as one
Parquet table with a ``vehicle_id`` column), ``fleet.json`` (vehicle per id: ``tractor.json``,
and ``tractor_2`` with a 400 kg heavier implement) and ``shift.jsonl`` (route queries on the
geodetic farm for ``evplan route-batch``, one a line).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from energy_model.gnss import enu_to_geodetic
from energy_model.studies.simulation import gauss_markov

HERE = Path(__file__).resolve().parent
LAYOUT = HERE.parent / "scenarios" / "examples" / "farm_network.json"
ORIGIN = (-31.6450, 117.2210, 0.0)  # the shed [deg, deg, m]
PATH = [
    "home_paddock",
    "track_s1",
    "track_s2",
    "creek_crossing",
    "track_s3",
    "track_e1",
    "track_e2",
    "far_paddock",
]
SEED = 2026
N_DRIVES = 3
PAYLOAD_KG = 500.0
GATE_SPEED_MPS = 1.5
ACCEL_MPS2 = 0.4
BRAKE_MPS2 = 0.5
RESPONSE_S = 3.0
STANDSTILL_S = 5
GM_SIGMA_M, GM_TAU_S, WHITE_SIGMA_M = 1.2, 120.0, 0.6


def geodetic_network(layout: dict) -> dict:
    """The layout with geodetic nodes and geometric edge lengths."""
    nodes = layout["nodes"]
    lat, lon, _ = enu_to_geodetic(
        np.array([n["x_m"] for n in nodes]), np.array([n["y_m"] for n in nodes]), origin=ORIGIN
    )
    return {
        "name": "mixed grazing farm, geodetic (WA wheatbelt)",
        "nodes": [
            {
                "id": n["id"],
                "lat_deg": round(float(la), 7),
                "lon_deg": round(float(lo), 7),
                "elevation_m": n["elevation_m"],
            }
            for n, la, lo in zip(nodes, lat, lon, strict=True)
        ],
        "edges": [{k: v for k, v in e.items() if k != "length_m"} for e in layout["edges"]],
        "chargers": layout["chargers"],
    }


def drive(layout: dict, rng: np.random.Generator) -> dict:
    """One simulated traversal of ``PATH`` at 1 Hz: a ``TraceIn`` body (time, lat, lon)."""
    xy = {n["id"]: (n["x_m"], n["y_m"]) for n in layout["nodes"]}
    edges = {(e["source"], e["target"]): e for e in layout["edges"]}
    legs = [edges[(a, b)] for a, b in zip(PATH[:-1], PATH[1:], strict=True)]
    pts = np.array([xy[k] for k in PATH])
    cum = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
    share = rng.uniform(0.75, 0.95)
    # gates: nodes where the terrain changes; the end is a stop
    slow = [(cum[i], GATE_SPEED_MPS) for i in range(1, len(legs)) if
            legs[i]["terrain"] != legs[i - 1]["terrain"]]  # fmt: skip
    slow.append((cum[-1], 0.0))

    def target(s: float) -> float:
        leg = min(int(np.searchsorted(cum, s, side="right")) - 1, len(legs) - 1)
        v = share * legs[leg]["speed_mps"]
        for s_k, v_k in slow:
            if s_k >= s:
                v = min(v, np.sqrt(v_k * v_k + 2.0 * BRAKE_MPS2 * (s_k - s)))
        return v

    steps, dt = 20, 0.05  # integration steps per 1 s fix
    s, v, along, k = 0.0, 0.0, [], 0
    while s < cum[-1] - 0.05 or v > 0.05:
        if k % steps == 0:
            along.append(s)
        a = (target(s) - v) / RESPONSE_S
        v = max(0.0, v + float(np.clip(a, -BRAKE_MPS2, ACCEL_MPS2)) * dt)
        s = min(s + v * dt, cum[-1])
        k += 1
    along = np.r_[np.zeros(STANDSTILL_S), along, np.full(STANDSTILL_S, cum[-1])]
    n = along.size
    east = np.interp(along, cum, pts[:, 0])
    north = np.interp(along, cum, pts[:, 1])
    east += gauss_markov(n, 1.0, GM_SIGMA_M, GM_TAU_S, rng) + rng.normal(0, WHITE_SIGMA_M, n)
    north += gauss_markov(n, 1.0, GM_SIGMA_M, GM_TAU_S, rng) + rng.normal(0, WHITE_SIGMA_M, n)
    lat, lon, _ = enu_to_geodetic(east, north, origin=ORIGIN)
    return {
        "time_s": [float(k) for k in range(n)],
        "lat_deg": [round(float(x), 7) for x in lat],
        "lon_deg": [round(float(x), 7) for x in lon],
    }


def fleet_files(body: dict, vehicle: dict, out: Path) -> None:
    """``logs/``, ``fleet.parquet``, ``fleet.json`` and ``shift.jsonl`` (module docstring) in
    the folder ``out``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from energy_model.io.csv_trace import write_csv_trace
    from energy_model.trace import Trace

    days = {"tractor_1": [(0, 6 * 3600.0), (1, None)], "tractor_2": [(2, 7 * 3600.0)]}
    (out / "logs").mkdir(exist_ok=True)
    rows = {"vehicle_id": [], "time_s": [], "lat_deg": [], "lon_deg": []}
    for vid, drives in days.items():
        t, lat, lon = [], [], []
        for k, start in drives:
            start = t[-1] + 1800.0 if start is None else start  # logger off for 30 minutes
            tr = body["traces"][k]
            t += [start + x for x in tr["time_s"]]
            lat += tr["lat_deg"]
            lon += tr["lon_deg"]
        write_csv_trace(Trace(t, lat, lon), out / "logs" / f"{vid}.csv")
        rows["vehicle_id"] += [vid] * len(t)
        rows["time_s"] += t
        rows["lat_deg"] += lat
        rows["lon_deg"] += lon
    pq.write_table(pa.table(rows), out / "fleet.parquet")
    heavier = {**vehicle, "mass_kg": vehicle["mass_kg"] + 400.0}
    fleet = {"tractor_1": "tractor.json", "tractor_2": heavier}
    (out / "fleet.json").write_text(json.dumps(fleet, indent=1) + "\n")
    queries = [
        ("morning", "shed", "far_paddock", "time", 0.0, 0.8),
        ("feed_out", "home_paddock", "far_paddock", "energy", 500.0, 0.6),
        ("top_check", "far_paddock", "top_paddock", "time", 0.0, 0.4),
        ("home", "top_paddock", "shed", "time", 0.0, 0.3),
    ]
    lines = []
    for qid, origin, destination, objective, payload, soc in queries:
        battery = {**vehicle["battery"], "soc_initial": soc}
        q = {"id": qid, "vehicle": vehicle, "battery": battery, "origin": origin}
        q |= {"destination": destination, "objective": objective, "payload_kg": payload}
        lines.append(json.dumps(q))
    (out / "shift.jsonl").write_text("\n".join(lines) + "\n")


def main(out: Path = HERE) -> None:
    """Write every file of the module docstring into the folder ``out``."""
    out = Path(out)
    layout = json.loads(LAYOUT.read_text())
    net = geodetic_network(layout)
    rng = np.random.default_rng(SEED)
    body = {
        "traces": [drive(layout, rng) for _ in range(N_DRIVES)],
        "vehicle_id": "tractor",
        "payload_kg": PAYLOAD_KG,
    }
    (out / "farm_geodetic.json").write_text(json.dumps(net, indent=1) + "\n")
    (out / "traversals.json").write_text(json.dumps(body, separators=(",", ":")) + "\n")
    fleet_files(body, json.loads((HERE / "tractor.json").read_text()), out)
    sizes = ", ".join(str(len(t["time_s"])) for t in body["traces"])
    print(f"wrote farm_geodetic.json ({len(net['nodes'])} nodes), traversals.json ({sizes} s)")  # noqa: T201
    print("wrote logs/, fleet.parquet, fleet.json, shift.jsonl")  # noqa: T201


if __name__ == "__main__":
    main()
