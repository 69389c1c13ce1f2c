"""The state of charge along a planned route, replayed by the planner's own walk simulation.

:func:`replay_answer` turns a :class:`planner.Answer` back into the walk the planner chose
(edge indices and the departure SoC of each charging stop) and re-simulates it with
:func:`planner.simulate_walk`, the exact simulation every answer of :func:`planner.plan` comes
from (see ``planner/search.py``): the same per-edge energies of
:func:`planner.energy.edge_energy_wh` and times of :func:`planner.energy.edge_time_s`, the same
rule ``s' = min(s - energy_wh, soc_max*C)`` along an edge and the same charging curves. The
replayed SoC at the destination is the answer's ``soc_final`` and the replayed energy its
``energy_wh``, to rounding.

An answer names its charging stops by node; a walk may pass a charger node more than once, so
the stop is placed at the visit whose arrival SoC is the stop's ``soc_arrival``.
"""

from __future__ import annotations

from energy_model.vehicle import parse_battery, parse_vehicle
from planner.energy import edge_energy_wh, edge_time_s
from planner.network import load_network
from planner.search import charger_table, simulate_walk

__all__ = ["walk_edges", "replay_answer", "soc_profile"]

ARRIVAL_TOLERANCE = 1e-9
"""Largest difference of the replayed and the answer's arrival SoC at a stop [-]."""


def walk_edges(network, path) -> list[int]:
    """Edge indices of a walk given by its node ids.

    Raises
    ------
    ValueError
        Two consecutive nodes of ``path`` are not joined by an edge.
    """
    edges = []
    for i, (a, b) in enumerate(zip(path, path[1:], strict=False)):
        k = network.edge_index.get((str(a), str(b)))
        if k is None:
            raise ValueError(f"path[{i}]: no edge {a!r} -> {b!r} in the network")
        edges.append(k)
    return edges


def _stop_positions(network, energy_wh, time_s, chargers, battery, edges, path, stops):
    """Walk position of every charging stop: ``{position: departure SoC [Wh]}``."""
    C = battery.capacity_wh
    tolerance = ARRIVAL_TOLERANCE * C

    def arrival_wh(p: int, placed: dict) -> float:
        return simulate_walk(network, energy_wh, time_s, chargers, battery, edges[:p], placed)[
            "s_end"
        ]

    def place(k: int, start: int, placed: dict) -> dict | None:
        if k == len(stops):
            return placed
        stop = stops[k]
        for p in range(start, len(edges)):
            if str(path[p]) != str(stop.node):
                continue
            if abs(arrival_wh(p, placed) - stop.soc_arrival * C) > tolerance:
                continue
            found = place(k + 1, p + 1, {**placed, p: stop.soc_departure * C})
            if found is not None:
                return found
        return None

    found = place(0, 0, {})
    if found is None:
        raise ValueError(
            "charging_stops: the stops do not match the path (no visit of each stop's node "
            "arrives at its soc_arrival)"
        )
    return found


def replay_answer(network, vehicle, battery, payload_kg: float, answer) -> dict:
    """Re-simulate a feasible answer with :func:`planner.simulate_walk`.

    Parameters
    ----------
    network : planner.Network
        The network the answer was planned on (or anything :func:`planner.load_network`
        takes).
    vehicle : energy_model.vehicle.Vehicle or dict
        The vehicle of the query.
    battery : energy_model.vehicle.Battery or dict
        The battery of the query.
    payload_kg : float
        Payload of the query [kg].
    answer : planner.Answer
        A feasible answer of :func:`planner.plan` on that query.

    Returns
    -------
    dict
        What :func:`planner.simulate_walk` returns (``soc_wh`` per node [Wh], ``stops``,
        ``energy_wh`` [Wh], ``drive_time_s``, ``charge_time_s`` [s], ``s_end`` [Wh], ...),
        plus ``edges`` (edge indices of the walk) and ``soc_final`` (``s_end`` over the
        capacity [-]).

    Raises
    ------
    ValueError
        The answer is infeasible, or its path or stops do not belong to the network.
    """
    if not answer.feasible or not answer.path:
        raise ValueError("answer: an infeasible answer has no route to replay")
    net = load_network(network)
    vehicle = parse_vehicle(vehicle)
    battery = parse_battery(battery)
    path = list(answer.path)
    edges = walk_edges(net, path)
    energy = edge_energy_wh(net, vehicle, payload_kg)
    time_s = edge_time_s(net, vehicle)
    chargers = charger_table(net, battery.capacity_wh)
    stops = list(answer.charging_stops or [])
    positions = _stop_positions(net, energy, time_s, chargers, battery, edges, path, stops)
    sim = simulate_walk(net, energy, time_s, chargers, battery, edges, positions)
    sim["edges"] = edges
    sim["soc_final"] = sim["s_end"] / battery.capacity_wh
    return sim


def soc_profile(network, vehicle, battery, payload_kg: float, answer) -> dict:
    """State of charge against distance along a feasible answer's route.

    Parameters
    ----------
    network, vehicle, battery, payload_kg, answer
        As :func:`replay_answer`.

    Returns
    -------
    dict
        ``distance_km`` [km] and ``soc`` [-] (lists, one entry per node of the walk; a
        charging stop adds a second point at the same distance, after charging), and
        ``soc_final`` [-] and ``energy_wh`` [Wh] of the replay.
    """
    sim = replay_answer(network, vehicle, battery, payload_kg, answer)
    net = load_network(network)
    C = parse_battery(battery).capacity_wh
    departures = {pos: y for (pos, _node, _a, y, _dt) in sim["stops"]}
    dist = 0.0
    xs, ys = [0.0], [sim["soc_wh"][0] / C]
    for i, k in enumerate(sim["edges"]):
        if i in departures:
            xs.append(dist / 1000.0)
            ys.append(departures[i] / C)
        dist += float(net.length_m[k])
        xs.append(dist / 1000.0)
        ys.append(sim["soc_wh"][i + 1] / C)
    return {
        "distance_km": xs,
        "soc": ys,
        "soc_final": sim["soc_final"],
        "energy_wh": sim["energy_wh"],
    }
