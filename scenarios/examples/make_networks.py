#!/usr/bin/env python3
"""Write the route networks of the bundled scenarios (mine and farm) as network JSON.

    python scenarios/examples/make_networks.py   # writes mine_network.json and farm_network.json

Both networks are hand-laid: nodes in local metres (``x_m``, ``y_m``) with elevations,
directed edges listed in both directions (speeds may differ uphill and downhill), lengths
measured along the track (3-D distance times a winding factor), and chargers.

Mine (open pit, 150 m deep): a loading face ``pit`` on the pit floor (250 m) with the one
charger, a steep east ramp (10 %, 1.5 km) and a gentler, longer west ramp (7 %, 2.15 km) up
to the rim (402 m), a haul road to the ``crusher`` (412 m, ore) and to the ``waste_dump``
(tipping head 440 m, reached by a 6 % dump ramp). Loaded trucks climb at 11 km/h on ramps
and descend at 20 km/h (retarder limit); 35 km/h on the haul road, 12 km/h on the pit floor,
10 km/h on the tipping area.

Farm (mixed grazing, 2 km x 1.2 km, 96-165 m): the machinery ``shed`` with the one charger
(22 kW AC), a concrete yard, a gravel track loop along the fence lines with gates into six
paddocks, a creek flat at the low point and a hill paddock at the top; paddock centres are
joined across the grass through internal gates. Tractor speeds: 8 km/h in the yard, 20 km/h
on the track, 10 km/h across paddocks.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _edges(a, b, nodes, terrain, speed_up_kph, speed_down_kph=None, winding=1.0, length=None):
    """Both directions of a link; the uphill direction gets ``speed_up_kph``.

    The length is ``length`` [m] when given, else the 3-D distance times ``winding``.
    """
    pa, pb = nodes[a], nodes[b]
    if length is None:
        length = winding * math.dist(pa, pb)
    speed_down_kph = speed_up_kph if speed_down_kph is None else speed_down_kph
    out = []
    for s, t in ((a, b), (b, a)):
        up = nodes[t][2] >= nodes[s][2]
        kph = speed_up_kph if up else speed_down_kph
        out.append(
            {
                "source": s,
                "target": t,
                "length_m": round(length, 1),
                "terrain": terrain,
                "speed_mps": round(kph / 3.6, 3),
            }
        )
    return out


def _network(nodes, links, chargers, name):
    return {
        "name": name,
        "nodes": [
            {"id": k, "x_m": x, "y_m": y, "elevation_m": z} for k, (x, y, z) in nodes.items()
        ],
        "edges": [e for (a, b, *rest) in links for e in _edges(a, b, nodes, *rest)],
        "chargers": chargers,
    }


def mine() -> dict:
    # id: (x_m, y_m, elevation_m)
    nodes = {
        "pit": (0.0, 0.0, 250.0),
        "pit_exit": (300.0, 0.0, 252.0),
        # east ramp: 4 x 375 m at 10 % (switchbacks on the pit wall)
        "ramp_e1": (600.0, 220.0, 289.5),
        "ramp_e2": (350.0, 420.0, 327.0),
        "ramp_e3": (650.0, 620.0, 364.5),
        "rim_e": (400.0, 850.0, 402.0),
        # west ramp: 5 x 430 m at 7 %
        "ramp_w1": (0.0, -300.0, 282.0),
        "ramp_w2": (-400.0, -150.0, 312.0),
        "ramp_w3": (-550.0, 250.0, 342.0),
        "ramp_w4": (-400.0, 650.0, 372.0),
        "rim_w": (-150.0, 950.0, 402.0),
        # surface haul roads
        "rim_junction": (300.0, 1150.0, 405.0),
        "crusher": (300.0, 2350.0, 412.0),
        "dump_toe": (1150.0, 1450.0, 410.0),
        "waste_dump": (1600.0, 1550.0, 440.0),
        "tip_head": (1750.0, 1600.0, 440.0),
    }
    H, R, P, T = "haul_road", "ramp", "pit_floor", "tip_area"
    # (a, b, terrain, uphill km/h, downhill km/h[, winding factor[, length_m]])
    links = [
        ("pit", "pit_exit", P, 12.0, 12.0),
        ("pit_exit", "ramp_e1", R, 11.0, 20.0, 1.0, 375.0),
        ("ramp_e1", "ramp_e2", R, 11.0, 20.0, 1.0, 375.0),
        ("ramp_e2", "ramp_e3", R, 11.0, 20.0, 1.0, 375.0),
        ("ramp_e3", "rim_e", R, 11.0, 20.0, 1.0, 375.0),
        ("pit_exit", "ramp_w1", R, 11.0, 20.0, 1.0, 430.0),
        ("ramp_w1", "ramp_w2", R, 11.0, 20.0, 1.0, 430.0),
        ("ramp_w2", "ramp_w3", R, 11.0, 20.0, 1.0, 430.0),
        ("ramp_w3", "ramp_w4", R, 11.0, 20.0, 1.0, 430.0),
        ("ramp_w4", "rim_w", R, 11.0, 20.0, 1.0, 430.0),
        ("rim_e", "rim_junction", H, 35.0, 35.0),
        ("rim_w", "rim_junction", H, 35.0, 35.0, 1.4),
        ("rim_junction", "crusher", H, 35.0, 35.0),
        ("rim_junction", "dump_toe", H, 35.0, 35.0),
        ("dump_toe", "waste_dump", R, 11.0, 20.0),
        ("waste_dump", "tip_head", T, 10.0, 10.0),
    ]
    net = _network(nodes, links, [], "open-pit mine, 150 m deep")
    net["chargers"] = [
        {
            "node": "pit",
            "power_w": 600000.0,
            # constant-current phase to 80 %, then tapering
            "curve": [[0.0, 600000.0], [0.8, 600000.0], [1.0, 150000.0]],
        }
    ]
    return net


def farm() -> dict:
    nodes = {
        "shed": (0.0, 0.0, 118.0),
        "yard_gate": (100.0, 0.0, 118.0),
        # track along the west fence, north
        "track_n1": (100.0, 400.0, 125.0),
        "track_n2": (100.0, 800.0, 140.0),
        "track_n3": (100.0, 1200.0, 152.0),
        # track along the south fence, east to the creek
        "track_s1": (500.0, 0.0, 112.0),
        "track_s2": (900.0, 0.0, 100.0),
        "creek_crossing": (1300.0, 0.0, 96.0),
        "track_s3": (1700.0, 0.0, 104.0),
        # track along the north fence
        "track_t1": (500.0, 1200.0, 160.0),
        "track_t2": (900.0, 1200.0, 158.0),
        "track_t3": (1300.0, 1200.0, 145.0),
        "track_t4": (1700.0, 1200.0, 130.0),
        # track along the east fence
        "track_e1": (1700.0, 400.0, 112.0),
        "track_e2": (1700.0, 800.0, 120.0),
        # paddock centres
        "home_paddock": (400.0, 300.0, 120.0),
        "hill_paddock": (500.0, 900.0, 165.0),
        "creek_flat": (1100.0, 250.0, 98.0),
        "east_paddock": (1400.0, 600.0, 115.0),
        "top_paddock": (1150.0, 950.0, 150.0),
        "far_paddock": (2000.0, 1000.0, 128.0),
    }
    Y, K, G = "yard", "farm_track", "paddock"
    track = [
        ("shed", "yard_gate", Y, 8.0, 8.0),
        ("yard_gate", "track_n1", K, 20.0, 20.0, 1.1),
        ("track_n1", "track_n2", K, 20.0, 20.0, 1.1),
        ("track_n2", "track_n3", K, 20.0, 20.0, 1.1),
        ("track_n3", "track_t1", K, 20.0, 20.0, 1.1),
        ("track_t1", "track_t2", K, 20.0, 20.0, 1.1),
        ("track_t2", "track_t3", K, 20.0, 20.0, 1.1),
        ("track_t3", "track_t4", K, 20.0, 20.0, 1.1),
        ("yard_gate", "track_s1", K, 20.0, 20.0, 1.1),
        ("track_s1", "track_s2", K, 20.0, 20.0, 1.1),
        ("track_s2", "creek_crossing", K, 12.0, 12.0, 1.1),
        ("creek_crossing", "track_s3", K, 12.0, 12.0, 1.1),
        ("track_s3", "track_e1", K, 20.0, 20.0, 1.1),
        ("track_e1", "track_e2", K, 20.0, 20.0, 1.1),
        ("track_e2", "track_t4", K, 20.0, 20.0, 1.1),
    ]
    paddock = [
        # gates from the track
        ("track_n1", "home_paddock", G, 10.0, 10.0, 1.05),
        ("track_s1", "home_paddock", G, 10.0, 10.0, 1.05),
        ("track_n2", "hill_paddock", G, 10.0, 10.0, 1.05),
        ("track_t1", "hill_paddock", G, 10.0, 10.0, 1.05),
        ("track_s2", "creek_flat", G, 10.0, 10.0, 1.05),
        ("creek_crossing", "creek_flat", G, 10.0, 10.0, 1.05),
        ("track_e1", "east_paddock", G, 10.0, 10.0, 1.05),
        ("track_e2", "east_paddock", G, 10.0, 10.0, 1.05),
        ("track_t2", "top_paddock", G, 10.0, 10.0, 1.05),
        ("track_t3", "top_paddock", G, 10.0, 10.0, 1.05),
        ("track_t4", "far_paddock", G, 10.0, 10.0, 1.05),
        ("track_e2", "far_paddock", G, 10.0, 10.0, 1.05),
        # across paddocks through internal gates
        ("home_paddock", "hill_paddock", G, 10.0, 10.0, 1.05),
        ("home_paddock", "creek_flat", G, 10.0, 10.0, 1.05),
        ("creek_flat", "east_paddock", G, 10.0, 10.0, 1.05),
        ("hill_paddock", "top_paddock", G, 10.0, 10.0, 1.05),
        ("top_paddock", "east_paddock", G, 10.0, 10.0, 1.05),
    ]
    net = _network(nodes, track + paddock, [], "mixed grazing farm")
    net["chargers"] = [{"node": "shed", "power_w": 22000.0}]
    return net


def main() -> None:
    for name, build in (("mine_network.json", mine), ("farm_network.json", farm)):
        path = HERE / name
        net = build()
        path.write_text(json.dumps(net, indent=1) + "\n")
        print(f"wrote {path.name}: {len(net['nodes'])} nodes, {len(net['edges'])} edges")  # noqa: T201


if __name__ == "__main__":
    main()
