"""GeoJSON answers of ``POST /v1/routes`` (``Accept: application/geo+json`` or
``?format=geojson``), for GIS tools and the dispatch page.

The answer's walk is re-simulated with :func:`planner.search.simulate_walk`, the simulation
every answer of :func:`planner.plan` comes from, on the same per-edge energies (with the
observations recorded on a stored network) and times, so the per-edge figures add up to the
answer's totals.

The FeatureCollection holds, each feature with a ``kind`` property:

- ``"route"``: the whole walk as one LineString; totals, and per-edge arrays aligned with
  consecutive coordinate pairs (``edge_energy_wh`` [Wh], ``edge_time_s`` [s], ``edge_soc_end``
  [-], ``edge_length_m`` [m], ``edge_terrain``);
- ``"edge"``: one LineString per edge of the walk in order (``seq`` from 0), with scalar
  properties (``energy_wh``, ``time_s``, ``soc_start``, ``soc_end``, ``distance_end_m``, ...),
  for styling by SoC or energy in a GIS;
- ``"charging_stop"``: a Point per stop (``energy_wh``, ``duration_s``, ``duration_min``,
  ``soc_arrival``, ``soc_departure``, ``power_w`` of the charger, ``distance_m`` along the
  route);
- ``"via"``: a Point per via stop of a job (``dwell_s``, ``dwell_energy_wh``, ``soc_arrival``,
  ``soc_departure`` after standing, ``distance_m``);
- ``"origin"`` and ``"destination"``: Points (also for an infeasible answer).

A job with via stops is replayed leg by leg (``answer.legs``): each leg starts with what the
previous one arrived with less what its standing time drew; edges and stops carry ``leg``.

Positions are ``[lon_deg, lat_deg, elevation_m]`` (RFC 7946, WGS84) for a geodetic network;
a network given in local metres has ``[x_m, y_m, elevation_m]`` and the collection says so in
its ``properties.coordinates`` (``"wgs84"`` or ``"local_m"``). ``properties.answer`` is the
JSON answer itself (``feasible``, ``reason``, ``extra_start_energy_wh``, ...), beside the
battery of the query (``capacity_wh`` [Wh], ``soc_initial``, ``soc_min``, ``soc_max`` [-]).
"""

from __future__ import annotations

from typing import Any

from planner.models import Answer

from ..schemas.requests import RouteRequest
from .repository import Repository

__all__ = [
    "GEOJSON_MEDIA_TYPE",
    "GEOJSON_RESPONSES",
    "ARRIVAL_TOLERANCE",
    "feature_collection",
    "route_geojson",
    "route_geojson_text",
    "wants_geojson",
]

GEOJSON_MEDIA_TYPE = "application/geo+json"

ARRIVAL_TOLERANCE = 1e-9
"""Largest difference of the replayed and the answer's arrival SoC at a stop [-]."""

#: The GeoJSON alternative of a route answer, for the OpenAPI description.
GEOJSON_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "The answer; as a GeoJSON FeatureCollection with "
        "`Accept: application/geo+json` or `?format=geojson`",
        "content": {
            GEOJSON_MEDIA_TYPE: {
                "schema": {
                    "type": "object",
                    "required": ["type", "features", "properties"],
                    "properties": {
                        "type": {"const": "FeatureCollection"},
                        "features": {"type": "array", "items": {"type": "object"}},
                        "properties": {"type": "object"},
                    },
                }
            }
        },
    }
}


def wants_geojson(accept: str | None, format: str | None) -> bool:
    """Whether a route request asks for GeoJSON.

    Parameters
    ----------
    accept : str or None
        The ``Accept`` header.
    format : str or None
        The ``format`` query parameter (``"json"`` or ``"geojson"``); it wins over ``accept``.
    """
    if format is not None:
        return format == "geojson"
    if not accept:
        return False
    for part in accept.split(","):
        media = part.split(";")[0].strip().lower()
        if media == GEOJSON_MEDIA_TYPE:
            return True
    return False


def _position(net, i: int, geodetic: bool) -> list[float]:
    attrs = net.graph.nodes[net.node_ids[i]]
    z = float(net.elevation_m[i])
    if geodetic:
        return [float(attrs["lon_deg"]), float(attrs["lat_deg"]), z]
    return [float(net.x_m[i]), float(net.y_m[i]), z]


def _point(net, i: int, geodetic: bool, properties: dict) -> dict:
    return {
        "type": "Feature",
        "geometry": {"type": "Point", "coordinates": _position(net, i, geodetic)},
        "properties": properties,
    }


def _place_stops(net, energy_wh, time_s, chargers, battery, edges, path, stops) -> dict:
    """Walk position of every charging stop, ``{position: departure SoC [Wh]}``: the first
    visit of the stop's node whose simulated arrival is the stop's ``soc_arrival``."""
    from planner.search import simulate_walk

    C = battery.capacity_wh
    placed: dict[int, float] = {}
    start = 0
    for k, stop in enumerate(stops):
        for p in range(start, len(edges)):
            if path[p] != stop.node:
                continue
            arrival = simulate_walk(net, energy_wh, time_s, chargers, battery, edges[:p], placed)
            if abs(arrival["s_end"] - stop.soc_arrival * C) <= ARRIVAL_TOLERANCE * C:
                placed[p] = stop.soc_departure * C
                start = p + 1
                break
        else:
            raise ValueError(
                f"charging_stops[{k}]: no visit of {stop.node!r} on the path arrives at "
                f"soc_arrival {stop.soc_arrival}"
            )
    return placed


def _edges_of(net, path: list[str], where: str) -> list[int]:
    edges = []
    for i, (a, b) in enumerate(zip(path, path[1:], strict=False)):
        k = net.edge_index.get((a, b))
        if k is None:
            raise ValueError(f"{where}[{i}]: no edge {a!r} -> {b!r} in the network")
        edges.append(k)
    return edges


def _legs(answer: Answer) -> list[tuple[str, list[str], list, float, float | None]]:
    """``(where, path, stops, dwell_s, energy_wh)`` per leg; one leg without via stops."""
    if answer.legs:
        return [
            (
                f"legs[{j}].path",
                [str(n) for n in leg.path],
                list(leg.charging_stops),
                leg.dwell_s,
                leg.energy_wh,
            )
            for j, leg in enumerate(answer.legs)
        ]
    return [("path", [str(n) for n in answer.path], list(answer.charging_stops), 0.0, None)]


def feature_collection(
    net, energy_wh, time_s, battery, answer: Answer, origin=None, destination=None
) -> dict:
    """The GeoJSON FeatureCollection of an answer on a loaded network.

    Parameters
    ----------
    net : planner.network.Network
        The network the answer was planned on.
    energy_wh, time_s : numpy.ndarray
        The per-edge energy [Wh] and time [s] the planner used (``net.edge_keys`` order).
    battery : energy_model.vehicle.Battery
        The query's battery.
    answer : planner.models.Answer
        The planner's answer for that query.
    origin, destination : str, optional
        The query's origin and destination, marked also when the answer is infeasible.

    Returns
    -------
    dict
        The FeatureCollection (see the module docstring); every number finite.

    Raises
    ------
    ValueError
        The path, the legs or the stops of a feasible answer do not belong to the network,
        or their re-simulation does not give the answer's state of charge.
    """
    from planner.search import charger_table, simulate_walk

    geodetic = bool(net.node_ids) and "lat_deg" in net.graph.nodes[net.node_ids[0]]
    C = battery.capacity_wh
    props: dict[str, Any] = {
        "answer": answer.model_dump(mode="json"),
        "coordinates": "wgs84" if geodetic else "local_m",
        "soc_initial": battery.soc_initial,
        "soc_min": battery.soc_min,
        "soc_max": battery.soc_max,
        "capacity_wh": C,
    }
    path = [str(n) for n in answer.path]
    origin = path[0] if path else origin
    destination = path[-1] if path else destination
    ends = [
        _point(net, net.index_of(node, kind), geodetic, {"kind": kind, "node": str(node)})
        for kind, node in (("origin", origin), ("destination", destination))
        if node is not None
    ]
    if not answer.feasible or len(path) < 2:
        return {"type": "FeatureCollection", "properties": props, "features": ends}

    chargers = charger_table(net, C)
    tolerance = ARRIVAL_TOLERANCE * C
    s_wh = battery.soc_initial * C
    distance = 0.0
    soc_low = battery.soc_initial
    coords: list[list[float]] = []
    edge_features: list[dict] = []
    stop_features: list[dict] = []
    via_features: list[dict] = []
    legs = _legs(answer)
    for j, (where, leg_path, stops, dwell_s, leg_energy_wh) in enumerate(legs):
        leg_battery = battery.model_copy(update={"soc_initial": s_wh / C})
        edges = _edges_of(net, leg_path, where)
        placed = _place_stops(net, energy_wh, time_s, chargers, leg_battery, edges, leg_path, stops)
        sim = simulate_walk(net, energy_wh, time_s, chargers, leg_battery, edges, placed)
        socs = [s / C for s in sim["soc_wh"]]
        departure = {pos: y / C for (pos, _node, _a, y, _dt) in sim["stops"]}
        nodes = [net.index_of(n) for n in leg_path]
        leg_coords = [_position(net, i, geodetic) for i in nodes]
        coords += leg_coords if not coords else leg_coords[1:]
        by_position = dict(zip(sorted(placed), stops, strict=True))
        for i, k in enumerate(edges):
            if i in by_position:
                stop = by_position[i]
                stop_features.append(
                    _point(
                        net,
                        nodes[i],
                        geodetic,
                        {
                            "kind": "charging_stop",
                            "seq": len(stop_features),
                            "leg": j,
                            "node": stop.node,
                            "energy_wh": stop.energy_wh,
                            "duration_s": stop.duration_s,
                            "duration_min": stop.duration_s / 60.0,
                            "soc_arrival": stop.soc_arrival,
                            "soc_departure": stop.soc_departure,
                            "power_w": net.chargers[stop.node].power_w,
                            "distance_m": distance,
                        },
                    )
                )
            length = float(net.length_m[k])
            u, v = net.edge_keys[k]
            edge_features.append(
                {
                    "type": "Feature",
                    "geometry": {
                        "type": "LineString",
                        "coordinates": [leg_coords[i], leg_coords[i + 1]],
                    },
                    "properties": {
                        "kind": "edge",
                        "seq": len(edge_features),
                        "leg": j,
                        "source": u,
                        "target": v,
                        "terrain": net.terrain_names[int(net.terrain_code[k])],
                        "length_m": length,
                        "energy_wh": float(energy_wh[k]),
                        "time_s": float(time_s[k]),
                        "soc_start": departure.get(i, socs[i]),
                        "soc_end": socs[i + 1],
                        "distance_start_m": distance,
                        "distance_end_m": distance + length,
                    },
                }
            )
            distance += length
        soc_low = min(soc_low, *socs)
        s_wh = sim["s_end"]
        if len(legs) > 1:
            if abs(s_wh - answer.legs[j].soc_arrival * C) > tolerance:
                raise ValueError(
                    f"legs[{j}].soc_arrival: the re-simulation arrives at {s_wh / C}, "
                    f"the answer at {answer.legs[j].soc_arrival}"
                )
            if j + 1 < len(legs):
                # what the standing time drew: the leg's energy beyond its drive
                dwell_wh = max(leg_energy_wh - sim["energy_wh"], 0.0)
                via_features.append(
                    _point(
                        net,
                        nodes[-1],
                        geodetic,
                        {
                            "kind": "via",
                            "seq": j,
                            "node": leg_path[-1],
                            "dwell_s": dwell_s,
                            "dwell_energy_wh": dwell_wh,
                            "soc_arrival": s_wh / C,
                            "soc_departure": (s_wh - dwell_wh) / C,
                            "distance_m": distance,
                        },
                    )
                )
                s_wh -= dwell_wh
                soc_low = min(soc_low, s_wh / C)
    ep = [f["properties"] for f in edge_features]
    route = {
        "type": "Feature",
        "geometry": {"type": "LineString", "coordinates": coords},
        "properties": {
            "kind": "route",
            "path": path,
            "length_m": distance,
            "energy_wh": answer.energy_wh,
            "drive_time_s": answer.drive_time_s,
            "charge_time_s": answer.charge_time_s,
            "total_time_s": answer.total_time_s,
            "soc_initial": battery.soc_initial,
            "soc_final": answer.soc_final,
            "soc_lowest": soc_low,
            "charging_stops": len(stop_features),
            "edge_energy_wh": [p["energy_wh"] for p in ep],
            "edge_time_s": [p["time_s"] for p in ep],
            "edge_soc_end": [p["soc_end"] for p in ep],
            "edge_length_m": [p["length_m"] for p in ep],
            "edge_terrain": [p["terrain"] for p in ep],
        },
    }
    features = [route, *edge_features, *stop_features, *via_features, *ends]
    return {"type": "FeatureCollection", "properties": props, "features": features}


def route_geojson(repository: Repository, req: RouteRequest, answer: Answer) -> dict:
    """The GeoJSON of the answer to a route request (:func:`feature_collection`), on the
    network, vehicle, battery and observations the request resolves to.

    Raises
    ------
    NotFound
        An unknown ``network_id`` or ``vehicle_id`` (removed since the answer was planned).
    """
    import numpy as np

    from planner.energy import edge_energy_wh, edge_time_s
    from planner.network import load_network

    vehicle = repository.vehicle(req.vehicle, req.vehicle_id)
    battery = req.battery if req.battery is not None else vehicle.battery
    observations = None
    if req.network_id is not None:
        net = repository.network(req.network_id, ("body", "network_id"))
        observations = repository.observation_store(req.network_id)
    else:
        net = load_network(req.network)
    energy = edge_energy_wh(net, vehicle, req.payload_kg)
    if observations is not None:
        energy = np.asarray(observations.apply(net, energy, req.payload_kg), dtype=float)
    time_s = edge_time_s(net, vehicle)
    return feature_collection(net, energy, time_s, battery, answer, req.origin, req.destination)


def route_geojson_text(repository: Repository, req: RouteRequest, answer: Answer) -> str:
    """:func:`route_geojson` as JSON text (``NaN`` or infinity would raise)."""
    import json

    return json.dumps(route_geojson(repository, req, answer), allow_nan=False)
