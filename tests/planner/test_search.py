"""The search against brute force over walks with a fixed-walk LP, hand-checked cases, reasons."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.optimize import linprog

from planner import NetworkFormatError, UnknownNode, UnknownTerrain, load_network, plan
from planner.energy import charge_time_s, edge_energy_wh, edge_time_s

VEHICLE = {
    "Km": 6.6e-4,
    "Kv": 0.8,
    "Kt": {"road": 436.0, "track": 872.0},
    "mass_kg": 2000.0,
    "drivetrain_efficiency": 0.9,
    "regen_efficiency": 0.6,
    "auxiliary_power_w": 400.0,
    "cruise_speed_mps": 10.0,
}


# ----------------------------------------------------------------------------- brute force
def fixed_walk_lp(edges, nodes, e, tau, chargers, battery, objective):
    """Optimal charging along a fixed walk (scipy HiGHS LP, independent of the planner).

    Variables: arrival SoC s_0..s_n, charge x_i at walk position i (chargers only).
    s_0 = s_start, s_{i+1} <= s_i + x_i - e_i, s_{i+1} <= cap, s_i + x_i <= cap, s_i >= smin.
    Objective: time (drive + sum x_i*3600/P_i) or energy (s_start + sum x - s_n).
    Returns (feasible, cost, charges) with cost the objective value.
    """
    C = battery["capacity_wh"]
    cap, smin, s0 = battery["soc_max"] * C, battery["soc_min"] * C, battery["soc_initial"] * C
    n = len(edges)
    pos = [i for i in range(n) if nodes[i] in chargers]
    if not pos:
        s = s0
        ok = s >= smin
        for k in edges:
            s = min(s - e[k], cap)
            ok = ok and s >= smin - 1e-9
        cost = sum(tau[k] for k in edges) if objective == "time" else s0 - s
        return ok, cost, {}
    nv = (n + 1) + len(pos)
    xi = {p: n + 1 + j for j, p in enumerate(pos)}
    A, b = [], []
    for i, k in enumerate(edges):
        row = np.zeros(nv)
        row[i + 1] = 1.0
        row[i] = -1.0
        if i in xi:
            row[xi[i]] = -1.0
        A.append(row)
        b.append(-e[k])
    for i in pos:
        row = np.zeros(nv)
        row[i] = 1.0
        row[xi[i]] = 1.0
        A.append(row)
        b.append(cap)
    bounds = [(s0, s0)] + [(smin, cap)] * n + [(0, None)] * len(pos)
    c = np.zeros(nv)
    if objective == "time":
        for p in pos:
            c[xi[p]] = 3600.0 / chargers[nodes[p]]
        const = sum(tau[k] for k in edges)
    else:
        for p in pos:
            c[xi[p]] = 1.0
        c[n] = -1.0
        const = s0
    if s0 < smin:
        return False, math.inf, {}
    res = linprog(c, A_ub=np.array(A), b_ub=np.array(b), bounds=bounds, method="highs")
    if res.status == 2:
        return False, math.inf, {}
    assert res.status == 0, res.message
    return True, res.fun + const, {p: res.x[xi[p]] for p in pos}


def brute_force(net, e, tau, chargers, battery, o, d, objective, max_len):
    best = (math.inf, None)
    out = {}
    for i, (u, v) in enumerate(net.edge_keys):
        out.setdefault(u, []).append((i, v))

    def rec(node, edges, nodes):
        nonlocal best
        if node == d and edges:
            ok, cost, _ = fixed_walk_lp(edges, nodes, e, tau, chargers, battery, objective)
            if ok and cost < best[0]:
                best = (cost, list(edges))
        if len(edges) >= max_len:
            return
        for k, w in out.get(node, []):
            edges.append(k)
            nodes.append(w)
            rec(w, edges, nodes)
            edges.pop()
            nodes.pop()

    rec(o, [], [o])
    return best


def random_case(seed, tight=False):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 7))
    xy = rng.uniform(0, 3000, size=(n, 2))
    elev = rng.uniform(0, 150, size=n)
    nodes = [
        {
            "id": f"n{i}",
            "x_m": float(xy[i, 0]),
            "y_m": float(xy[i, 1]),
            "elevation_m": float(elev[i]),
        }
        for i in range(n)
    ]
    edges = []
    pairs = set()
    for i in range(n - 1):  # a chain keeps most pairs connected
        pairs.add((i, i + 1))
        if rng.random() < 0.8:
            pairs.add((i + 1, i))
    for _ in range(int(rng.integers(1, n + 1))):
        a, b = rng.choice(n, 2, replace=False)
        pairs.add((int(a), int(b)))
    for a, b in sorted(pairs):
        edges.append(
            {
                "source": f"n{a}",
                "target": f"n{b}",
                "terrain": str(rng.choice(["road", "track"])),
                "speed_mps": float(rng.uniform(4, 15)),
            }
        )
    chargers = []
    n_ch = int(rng.integers(1, 4)) if tight else int(rng.integers(0, 3))
    for i in rng.choice(n, n_ch, replace=False):
        chargers.append({"node": f"n{i}", "power_w": float(rng.choice([3e3, 11e3, 50e3]))})
    net = load_network({"nodes": nodes, "edges": edges, "chargers": chargers})
    e = edge_energy_wh(net, VEHICLE, 0.0)
    span = float(np.abs(e).max())
    cap_wh = float(rng.uniform(1.1, 2.0) * span) if tight else float(rng.uniform(1.5, 4.0) * span)
    soc_lo, soc_hi = (0.1, 0.5) if tight else (0.3, 0.9)
    battery = {
        "capacity_wh": cap_wh,
        "soc_initial": float(rng.uniform(soc_lo, soc_hi)),
        "soc_min": float(rng.uniform(0.0, 0.25)),
        "soc_max": float(rng.uniform(0.8, 1.0)),
    }
    battery["soc_initial"] = min(
        max(battery["soc_initial"], battery["soc_min"]), battery["soc_max"]
    )
    o, d = (f"n{int(i)}" for i in rng.choice(n, 2, replace=False))
    return net, battery, o, d


def replay(net, answer, battery, objective):
    """Recompute an answer's numbers from its path and stops alone."""
    e = edge_energy_wh(net, VEHICLE)
    tau = edge_time_s(net, VEHICLE)
    C = battery["capacity_wh"]
    cap, smin = battery["soc_max"] * C, battery["soc_min"] * C
    s = battery["soc_initial"] * C
    assert s >= smin - 1e-9
    stops = {st.node: st for st in answer.charging_stops}
    used = set()
    drive = charge = charged = 0.0
    path = answer.path
    for a, b in zip(path, path[1:], strict=False):
        if a in stops and a not in used:
            st = stops[a]
            if abs(st.soc_arrival * C - s) < 1e-6 * C:
                used.add(a)
                y = st.soc_departure * C
                assert y <= cap + 1e-9
                ch = net.chargers[a]
                dt = charge_time_s(ch.power_w, ch.curve, C, s / C, min(y, cap) / C)
                assert_allclose(dt, st.duration_s, rtol=1e-9, atol=1e-9)
                charge += dt
                charged += y - s
                s = y
        k = net.edge_index[(a, b)]
        s = min(s - e[k], cap)
        drive += tau[k]
        assert s >= smin - 1e-9, "reserve violated"
    assert used == set(stops)
    assert_allclose(answer.drive_time_s, drive, rtol=1e-9)
    assert_allclose(answer.charge_time_s, charge, rtol=1e-9, atol=1e-9)
    assert_allclose(
        answer.energy_wh, battery["soc_initial"] * C + charged - s, rtol=1e-9, atol=1e-6
    )
    assert_allclose(answer.soc_final, s / C, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("objective", ["time", "energy"])
@pytest.mark.parametrize("tight", [False, True])
@pytest.mark.parametrize("seed", range(20))
def test_random_networks_match_brute_force(seed, tight, objective):
    net, battery, o, d = random_case(seed, tight)
    e = edge_energy_wh(net, VEHICLE)
    tau = edge_time_s(net, VEHICLE)
    chargers = {c.node: c.power_w for c in net.chargers.values()}
    max_len = 7
    brute_cost, brute_walk = brute_force(net, e, tau, chargers, battery, o, d, objective, max_len)
    ans = plan(
        {
            "vehicle": VEHICLE,
            "battery": battery,
            "origin": o,
            "destination": d,
            "objective": objective,
        },
        network=net,
    )
    if not ans.feasible:
        assert brute_cost == math.inf, (ans.reason, brute_cost, brute_walk)
        assert ans.reason
        return
    replay(net, ans, battery, objective)
    cost = ans.total_time_s if objective == "time" else ans.energy_wh
    # the planner's own walk, re-optimised by the LP: the planner's charging is optimal for it
    walk_edges = [net.edge_index[(a, b)] for a, b in zip(ans.path, ans.path[1:], strict=False)]
    ok, lp_cost, _ = fixed_walk_lp(
        walk_edges, [net.node_index and n for n in ans.path], e, tau, chargers, battery, objective
    )
    assert ok
    assert cost <= lp_cost + 1e-6 * max(1.0, abs(lp_cost))
    # never worse than any walk brute force finds, and equal when its walk is short enough
    assert cost <= brute_cost + 1e-6 * max(1.0, abs(brute_cost))
    if len(ans.path) - 1 <= max_len:
        assert_allclose(cost, brute_cost, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("seed", range(40))
def test_extra_start_energy_is_the_least_that_would_do(seed):
    net, battery, o, d = random_case(1000 + seed, tight=True)
    q = {"vehicle": VEHICLE, "battery": battery, "origin": o, "destination": d}
    ans = plan(q, network=net)
    if ans.feasible or ans.unreachable:
        return
    extra = ans.extra_start_energy_wh
    if extra is None:  # some leg between chargers exceeds the usable window
        assert "even starting at soc_max" in ans.reason
        return
    assert extra > 0
    assert "not enough energy" in ans.reason and f"{extra:.1f}" in ans.reason
    C = battery["capacity_wh"]
    # the advice is a start the battery can hold (it had advised starts above soc_max)
    assert battery["soc_initial"] + extra / C <= battery["soc_max"] + 1e-9
    # a start above soc_max is refused by the battery model: tried within the window only
    more = dict(battery, soc_initial=battery["soc_initial"] + (extra + 1e-6 * C) / C)
    if more["soc_initial"] <= battery["soc_max"]:
        assert plan(dict(q, battery=more), network=net).feasible
    less = dict(battery, soc_initial=battery["soc_initial"] + (extra - 1e-4 * C) / C)
    if less["soc_initial"] <= battery["soc_max"]:
        assert not plan(dict(q, battery=less), network=net).feasible


# ----------------------------------------------------------------------------- hand-checked
def line_net(elev, chargers=(), back=False, extra_edges=()):
    nodes = [
        {"id": f"v{i}", "x_m": 1000.0 * i, "y_m": 0.0, "elevation_m": z} for i, z in enumerate(elev)
    ]
    edges = [
        {"source": f"v{i}", "target": f"v{i + 1}", "terrain": "road", "speed_mps": 10.0}
        for i in range(len(elev) - 1)
    ]
    if back:
        edges += [
            {"source": f"v{i + 1}", "target": f"v{i}", "terrain": "road", "speed_mps": 10.0}
            for i in range(len(elev) - 1)
        ]
    edges += list(extra_edges)
    return load_network({"nodes": nodes, "edges": edges, "chargers": list(chargers)})


def query(o, d, battery, objective="time"):
    return {
        "vehicle": VEHICLE,
        "battery": battery,
        "origin": o,
        "destination": d,
        "objective": objective,
    }


def test_charge_just_enough_at_one_stop():
    net = line_net([0, 0, 0], chargers=[{"node": "v1", "power_w": 10000.0}])
    e = edge_energy_wh(net, VEHICLE)
    C = float(e[0] + e[1])
    bat = {"capacity_wh": C, "soc_initial": 0.9, "soc_min": 0.1, "soc_max": 0.95}
    s1 = 0.9 * C - e[0]
    need = 0.1 * C + e[1] - s1  # exactly enough to arrive at the reserve
    assert need > 0
    ans = plan(query("v0", "v2", bat), network=net)
    assert ans.feasible and ans.path == ["v0", "v1", "v2"]
    (stop,) = ans.charging_stops
    assert stop.node == "v1"
    assert_allclose(stop.energy_wh, need, rtol=1e-6)
    assert_allclose(stop.duration_s, need * 3600 / 10000.0, rtol=1e-6)
    assert_allclose(ans.soc_final, 0.1, rtol=1e-6)
    assert ans.soc_final >= 0.1
    assert_allclose(ans.total_time_s, 200.0 + need * 0.36, rtol=1e-6)
    # energy drawn is the edges' energy: nothing lost at the cap
    assert_allclose(ans.energy_wh, e[0] + e[1], rtol=1e-9)


def test_fill_the_fast_charger_then_top_up_at_the_slow_one():
    # fast at v1, slow at v2; the trip v1 -> v4 needs more than one full window
    net = line_net(
        [0] * 5, chargers=[{"node": "v1", "power_w": 50000.0}, {"node": "v2", "power_w": 3000.0}]
    )
    e = edge_energy_wh(net, VEHICLE)
    C = 2.2 * float(e[0])
    bat = {"capacity_wh": C, "soc_initial": 1.0, "soc_min": 0.0, "soc_max": 1.0}
    ans = plan(query("v0", "v4", bat), network=net)
    assert ans.feasible
    fast, slow = ans.charging_stops
    assert_allclose(fast.soc_departure, 1.0, rtol=1e-9)  # fast one filled
    # slow one gives exactly the rest: arrive at v4 empty
    assert_allclose(ans.soc_final, 0.0, atol=1e-6)
    lp = fixed_walk_lp(
        [0, 1, 2, 3],
        ["v0", "v1", "v2", "v3", "v4"],
        e,
        edge_time_s(net, VEHICLE),
        {"v1": 50000.0, "v2": 3000.0},
        bat,
        "time",
    )
    assert_allclose(ans.total_time_s, lp[1], rtol=1e-9)


def test_regeneration_above_the_cap_is_lost():
    net = line_net([200.0, 0.0])
    e = edge_energy_wh(net, VEHICLE)
    assert e[0] < 0
    C = 1000.0
    start = 0.95 + 0.5 * e[0] / C  # headroom of half the regenerated energy
    bat = {"capacity_wh": C, "soc_initial": start, "soc_min": 0.1, "soc_max": 0.95}
    ans = plan(query("v0", "v1", bat, "energy"), network=net)
    assert_allclose(ans.soc_final, 0.95)
    assert_allclose(ans.energy_wh, start * C - 0.95 * C)  # only the headroom counts
    assert ans.energy_wh > e[0]


def test_reserve_holds_at_arrival():
    net = line_net([0, 0])
    e = edge_energy_wh(net, VEHICLE)
    C = 1000.0
    ok = (0.2 * C + e[0]) / C + 1e-12
    bat = {"capacity_wh": C, "soc_initial": ok, "soc_min": 0.2, "soc_max": 1.0}
    ans = plan(query("v0", "v1", bat), network=net)
    assert ans.feasible and ans.soc_final >= 0.2
    short = dict(bat, soc_initial=ok - 0.01)
    ans = plan(query("v0", "v1", short), network=net)
    assert not ans.feasible and ans.unreachable is False
    assert_allclose(ans.extra_start_energy_wh, 0.01 * C, rtol=1e-6)


def test_detour_to_a_charger_and_back():
    # o=v0 -> d=v1 is long; a charger on a spur v0 <-> c
    nodes_extra = [
        {"source": "v0", "target": "c", "terrain": "road", "speed_mps": 10.0},
        {"source": "c", "target": "v0", "terrain": "road", "speed_mps": 10.0},
    ]
    net = load_network(
        {
            "nodes": [
                {"id": "v0", "x_m": 0.0, "y_m": 0.0},
                {"id": "v1", "x_m": 6000.0, "y_m": 0.0},
                {"id": "c", "x_m": 0.0, "y_m": 300.0},
            ],
            "edges": [{"source": "v0", "target": "v1", "terrain": "road", "speed_mps": 10.0}]
            + nodes_extra,
            "chargers": [{"node": "c", "power_w": 20000.0}],
        }
    )
    e = edge_energy_wh(net, VEHICLE)
    k = net.edge_index[("v0", "v1")]
    C = 1.5 * float(e[k])
    bat = {"capacity_wh": C, "soc_initial": 0.6, "soc_min": 0.05, "soc_max": 1.0}
    ans = plan(query("v0", "v1", bat), network=net)
    assert ans.feasible
    assert ans.path == ["v0", "c", "v0", "v1"]
    assert [s.node for s in ans.charging_stops] == ["c"]
    assert_allclose(ans.soc_final, 0.05, rtol=1e-6)


def test_curved_charger_single_stop_is_exact():
    curve = [[0.0, 20000.0], [0.5, 20000.0], [1.0, 2000.0]]
    net = line_net([0, 0, 0], chargers=[{"node": "v1", "power_w": 20000.0, "curve": curve}])
    e = edge_energy_wh(net, VEHICLE)
    C = 1.2 * float(e[1]) + 50.0
    bat = {
        "capacity_wh": C,
        "soc_initial": min(1.0, (e[0] + 10.0) / C),
        "soc_min": 0.0,
        "soc_max": 1.0,
    }
    ans = plan(query("v0", "v2", bat), network=net)
    (stop,) = ans.charging_stops
    arrive = bat["soc_initial"] * C - e[0]
    assert_allclose(stop.soc_arrival * C, arrive, rtol=1e-9)
    assert_allclose(stop.soc_departure * C, e[1], rtol=1e-6)
    assert_allclose(
        stop.duration_s, charge_time_s(20000.0, curve, C, arrive / C, e[1] / C), rtol=1e-6
    )
    assert stop.duration_s > (e[1] - arrive) * 3600 / 20000.0  # the curve's taper counts


def test_time_and_energy_objectives_differ_on_a_hill():
    # fast road over a hill versus a slow flat track around it
    net = load_network(
        {
            "nodes": [
                {"id": "a", "x_m": 0.0, "y_m": 0.0},
                {"id": "top", "x_m": 1000.0, "y_m": 0.0, "elevation_m": 60.0},
                {"id": "b", "x_m": 2000.0, "y_m": 0.0},
                {"id": "side", "x_m": 1000.0, "y_m": 800.0},
            ],
            "edges": [
                {"source": "a", "target": "top", "terrain": "road", "speed_mps": 20.0},
                {"source": "top", "target": "b", "terrain": "road", "speed_mps": 20.0},
                {"source": "a", "target": "side", "terrain": "road", "speed_mps": 8.0},
                {"source": "side", "target": "b", "terrain": "road", "speed_mps": 8.0},
            ],
        }
    )
    bat = {"capacity_wh": 10000.0, "soc_initial": 0.9, "soc_min": 0.1, "soc_max": 1.0}
    t = plan(query("a", "b", bat, "time"), network=net)
    en = plan(query("a", "b", bat, "energy"), network=net)
    assert t.path == ["a", "top", "b"] and en.path == ["a", "side", "b"]
    assert t.total_time_s < en.total_time_s and en.energy_wh < t.energy_wh


def test_errors_and_unreachable():
    net = line_net([0, 0, 0])
    bat = {"capacity_wh": 1000.0, "soc_initial": 0.9}
    with pytest.raises(UnknownNode) as info:
        plan(query("v0", "nope", bat), network=net)
    assert info.value.field == "destination"
    with pytest.raises(NetworkFormatError) as info:
        plan(dict(query("v0", "v2", bat), objective="fastest"), network=net)
    assert info.value.field == "objective"
    with pytest.raises(NetworkFormatError, match="battery"):
        plan({"vehicle": VEHICLE, "origin": "v0", "destination": "v2"}, network=net)
    with pytest.raises(UnknownTerrain):
        plan(dict(query("v0", "v2", bat), vehicle=dict(VEHICLE, Kt={"x": 1.0})), network=net)
    ans = plan(query("v2", "v0", bat), network=net)
    assert not ans.feasible and ans.unreachable and "unreachable" in ans.reason
    # network inline, vehicle carrying its battery
    inline = {
        "network": {
            "nodes": [{"id": "p", "x_m": 0, "y_m": 0}, {"id": "q", "x_m": 100, "y_m": 0}],
            "edges": [{"source": "p", "target": "q", "terrain": "road"}],
        },
        "vehicle": dict(VEHICLE, battery=bat),
        "origin": "p",
        "destination": "q",
    }
    ans = plan(inline)
    assert ans.feasible and ans.path == ["p", "q"]
    assert set(ans.model_dump()) >= {
        "feasible",
        "path",
        "charging_stops",
        "energy_wh",
        "drive_time_s",
        "charge_time_s",
        "total_time_s",
        "soc_final",
        "reason",
    }


@pytest.mark.parametrize("engine", ["compiled", "python"])
@pytest.mark.parametrize("objective", ["time", "energy"])
def test_infeasible_queries_are_answers_not_exceptions(objective, engine):
    net = line_net([0, 0, 0], chargers=[{"node": "v1", "power_w": 10000.0}])
    e = edge_energy_wh(net, VEHICLE)
    window = float(e[0] + e[1])  # the whole trip, between reserve and cap

    def ask(o, d, **battery):
        return plan(query(o, d, battery, objective), network=net, engine=engine)

    unreachable = ask("v2", "v0", capacity_wh=10 * window, soc_initial=0.9)
    assert not unreachable.feasible and unreachable.unreachable
    assert unreachable.extra_start_energy_wh is None
    # short of energy on the first leg, before the charger: the extra start energy would do
    short = ask("v0", "v2", capacity_wh=10 * window, soc_initial=0.5 * e[0] / (10 * window))
    assert not short.feasible and short.unreachable is False
    assert_allclose(short.extra_start_energy_wh, 0.5 * e[0], rtol=1e-6)
    assert short.reason.startswith("not enough energy")
    below = ask("v0", "v2", capacity_wh=10 * window, soc_initial=0.05, soc_min=0.1)
    assert not below.feasible and below.unreachable is False
    assert "below its reserve" in below.reason and below.extra_start_energy_wh > 0
    # a leg longer than the usable window: no start SoC would do
    too_long = ask("v0", "v2", capacity_wh=0.5 * float(e[0]), soc_initial=1.0)
    assert not too_long.feasible and too_long.unreachable is False
    assert too_long.extra_start_energy_wh is None and "soc_max" in too_long.reason


def with_curves(net, seed):
    """The same network with every charger given a tapering curve."""
    rng = np.random.default_rng(seed)
    data = {
        "nodes": [
            {
                "id": v,
                "x_m": net.graph.nodes[v]["x_m"],
                "y_m": net.graph.nodes[v]["y_m"],
                "elevation_m": net.graph.nodes[v]["elevation_m"],
            }
            for v in net.node_ids
        ],
        "edges": [
            {
                "source": a,
                "target": b,
                **{k: net.graph.edges[a, b][k] for k in ("length_m", "terrain", "speed_mps")},
            }
            for a, b in net.edge_keys
        ],
        "chargers": [
            {
                "node": c.node,
                "power_w": c.power_w,
                "curve": [
                    [0.0, c.power_w],
                    [float(rng.uniform(0.3, 0.7)), c.power_w],
                    [1.0, c.power_w * float(rng.uniform(0.1, 0.5))],
                ],
            }
            for c in net.chargers.values()
        ],
    }
    return load_network(data)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    tight=st.booleans(),
    curved=st.booleans(),
    objective=st.sampled_from(["time", "energy"]),
)
def test_compiled_search_equals_python_reference(seed, tight, curved, objective):
    net, battery, o, d = random_case(seed, tight)
    if curved:
        net = with_curves(net, seed)
    q = {
        "vehicle": VEHICLE,
        "battery": battery,
        "origin": o,
        "destination": d,
        "objective": objective,
    }
    a = plan(q, network=net, engine="python")
    b = plan(q, network=net)
    assert a.feasible == b.feasible
    if a.feasible:
        replay(net, b, battery, objective)
        assert_allclose(b.total_time_s, a.total_time_s, rtol=1e-9)
        assert_allclose(b.energy_wh, a.energy_wh, rtol=1e-9, atol=1e-6)
    else:
        assert a.reason == b.reason


class DoubleEdge:
    """Observation store stand-in: doubles one edge's energy."""

    def __init__(self, edge):
        self.edge = edge
        self.calls = 0

    def apply(self, network, energy_wh, payload_kg):
        self.calls += 1
        out = np.array(energy_wh, dtype=float)
        out[network.edge_index[self.edge]] *= 2.0
        return out


def test_observations_adjust_edge_energies():
    net = load_network(
        {
            "nodes": [
                {"id": "a", "x_m": 0.0, "y_m": 0.0},
                {"id": "b", "x_m": 1000.0, "y_m": 0.0},
                {"id": "c", "x_m": 500.0, "y_m": 400.0},
            ],
            "edges": [
                {"source": "a", "target": "b", "terrain": "road", "speed_mps": 10.0},
                {"source": "a", "target": "c", "terrain": "road", "speed_mps": 10.0},
                {"source": "c", "target": "b", "terrain": "road", "speed_mps": 10.0},
            ],
        }
    )
    bat = {"capacity_wh": 5000.0, "soc_initial": 0.9}
    base = plan(query("a", "b", bat, "energy"), network=net)
    assert base.path == ["a", "b"]
    obs = DoubleEdge(("a", "b"))
    ans = plan(query("a", "b", bat, "energy"), network=net, observations=obs)
    assert obs.calls == 1 and ans.path == ["a", "c", "b"]
    e = edge_energy_wh(net, VEHICLE)
    assert_allclose(ans.energy_wh, e[1] + e[2])
    assert plan(query("a", "b", bat, "energy"), network=net).path == ["a", "b"]  # cache intact


@pytest.mark.parametrize("objective", ["time", "energy"])
def test_slower_charger_after_a_faster_one_without_slack(objective):
    # starts at soc_max at a fast origin charger: no slack there, the slower charger at v1
    # must still be usable
    net = line_net(
        [0, 0, 0], chargers=[{"node": "v0", "power_w": 50000.0}, {"node": "v1", "power_w": 10000.0}]
    )
    e = edge_energy_wh(net, VEHICLE)
    C = float(e[0] + e[1]) * 0.8
    bat = {"capacity_wh": C, "soc_initial": 0.9, "soc_min": 0.05, "soc_max": 0.9}
    ans = plan(query("v0", "v2", bat, objective), network=net)
    assert ans.feasible, ans.reason
    (stop,) = ans.charging_stops
    assert stop.node == "v1"
    lp = fixed_walk_lp(
        [0, 1],
        ["v0", "v1", "v2"],
        e,
        edge_time_s(net, VEHICLE),
        {"v0": 50000.0, "v1": 10000.0},
        bat,
        objective,
    )
    # the fixed-walk LP of the same walk
    if lp[0]:
        cost = ans.total_time_s if objective == "time" else ans.energy_wh
        assert_allclose(cost, lp[1], rtol=1e-9)
    assert_allclose(ans.soc_final, 0.05, rtol=1e-6)
    assert plan(query("v0", "v2", bat, objective), network=net, engine="python") == ans


# two curved chargers a vehicle can shuttle between; short of energy overall
PING_PONG = json.loads(
    '{"network": {"nodes": [{"id": "n0", "x_m": 2353.5986108127713, "y_m": 1184.4736622222497, '
    '"elevation_m": 78.35891743841762}, {"id": "n1", "x_m": 1761.875775534235, "y_m": 1460.8131'
    '771065616, "elevation_m": 51.782594040869775}, {"id": "n2", "x_m": 961.6241081826471, "y_m'
    '": 861.0411979629238, "elevation_m": 86.14336200775325}, {"id": "n3", "x_m": 404.971481815'
    '58583, "y_m": 514.672301111748, "elevation_m": 12.955724632180718}, {"id": "n4", "x_m": 10'
    '52.00118822756, "y_m": 1224.74319884396, "elevation_m": 9.898720577595302}], "edges": [{"s'
    'ource": "n0", "target": "n1", "length_m": 696.1973352011508, "terrain": "road", "speed_mps'
    '": 6.206701978695023}, {"source": "n1", "target": "n0", "length_m": 696.1973352011508, "te'
    'rrain": "road", "speed_mps": 6.206701978695023}, {"source": "n0", "target": "n2", "length_'
    'm": 1750.8668874779107, "terrain": "track"}, {"source": "n2", "target": "n0", "length_m": '
    '1750.8668874779107, "terrain": "track"}, {"source": "n2", "target": "n3", "length_m": 777.'
    '8982435302124, "terrain": "track", "speed_mps": 12.164440296485171}, {"source": "n3", "tar'
    'get": "n2", "length_m": 777.8982435302124, "terrain": "track", "speed_mps": 12.16444029648'
    '5171}, {"source": "n3", "target": "n4", "length_m": 1237.156707618686, "terrain": "track",'
    ' "speed_mps": 17.31191261609243}, {"source": "n4", "target": "n3", "length_m": 1237.156707'
    '618686, "terrain": "track", "speed_mps": 17.31191261609243}], "chargers": [{"node": "n3", '
    '"power_w": 34486.416845702086, "curve": [[0.0, 34486.416845702086], [0.5666955996854627, 3'
    "4486.416845702086], [0.7166955996854627, 17243.208422851043], [1.0, 6897.283369140418]]}, "
    '{"node": "n4", "power_w": 24576.931504996723, "curve": [[0.0, 24576.931504996723], [0.7262'
    "208269126429, 24576.931504996723], [0.8762208269126429, 12288.465752498361], [1.0, 4915.38"
    '6300999345]]}]}, "vehicle": {"Km": 0.00010113605112086513, "Kv": 0.7757909185312573, "Kt":'
    ' {"road": 893.0988171869537, "track": 1548.03794979072}, "mass_kg": 5953.992114579692, "dr'
    'ivetrain_efficiency": 0.8109949913971783, "regen_efficiency": 0.0, "auxiliary_power_w": 68'
    '5.3646309689628, "cruise_speed_mps": 10.043282898633212}, "origin": "n3", "destination": "'
    'n1", "objective": "time", "payload_kg": 2541.048950162745, "battery": {"capacity_wh": 3353'
    '.5255214017957, "soc_initial": 0.6155490240828463, "soc_min": 0.09045769597245479, "soc_ma'
    'x": 0.9269215825240558}}'
)


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_search_with_revisited_curved_chargers_terminates(engine):
    ans = plan(PING_PONG, engine=engine)
    assert not ans.feasible and ans.unreachable is False
    # even a full window would not do: no extra start energy to advise (a start above
    # soc_max is no state of the battery)
    assert ans.extra_start_energy_wh is None
    assert "even starting at soc_max" in ans.reason and "would need a start of" in ans.reason


# ----------------------------------------------------------------------------- package hygiene
class ScaleEnergies:
    """Observations that scale every edge energy (the arrays ``plan`` then builds itself)."""

    def apply(self, network, energy_wh, payload_kg):
        return np.asarray(energy_wh) * 1.05


def test_warm_up_compiles_the_signature_the_search_uses():
    from planner import _kernels_search

    _kernels_search.warm_up()
    compiled = set(_kernels_search.label_search.signatures)
    assert compiled
    net = line_net([0, 0, 0], chargers=[{"node": "v1", "power_w": 10000.0}])
    e = edge_energy_wh(net, VEHICLE)
    bat = {"capacity_wh": float(e[0] + e[1]), "soc_initial": 0.9, "soc_min": 0.1, "soc_max": 0.95}
    for objective in ("time", "energy"):
        for observations in (None, ScaleEnergies()):
            ans = plan(query("v0", "v2", bat, objective), network=net, observations=observations)
            assert ans.charging_stops  # found by the label search, not by a no-charge fast path
    assert set(_kernels_search.label_search.signatures) == compiled


def _planner_imports():
    """Per planner module, the planner modules it imports (function-level imports included),
    and the private names it imports from other planner modules."""
    import ast
    from pathlib import Path

    import planner

    package = Path(planner.__file__).parent
    modules = {p.stem for p in package.glob("*.py")}
    graph, private = {}, []
    for path in sorted(package.glob("*.py")):
        name = "planner" if path.stem == "__init__" else f"planner.{path.stem}"
        graph[name] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:  # every planner module sits directly in the package
                    base = "planner" + (f".{node.module}" if node.module else "")
                else:
                    base = node.module or ""
                if not base.startswith("planner"):
                    continue
                for alias in node.names:
                    if base == "planner" and alias.name in modules:
                        graph[name].add(f"planner.{alias.name}")  # from . import module
                        continue
                    graph[name].add(base)
                    if alias.name.startswith("_"):
                        private.append((path.name, alias.name))
            elif isinstance(node, ast.Import):
                graph[name] |= {a.name for a in node.names if a.name.startswith("planner")}
    return graph, private


def test_planner_imports_are_acyclic():
    graph, _ = _planner_imports()
    state = {}  # 1 on the DFS stack, 2 done

    def visit(module, stack):
        state[module] = 1
        for dep in sorted(graph.get(module, ())):
            assert state.get(dep) != 1, "import cycle: " + " -> ".join([*stack, module, dep])
            if dep not in state:
                visit(dep, [*stack, module])
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [])


def test_no_private_name_imported_from_another_planner_module():
    _, private = _planner_imports()
    # planner/observations.py may still import the old name, kept as an alias in
    # planner/network.py until that module imports local_projection
    assert set(private) <= {("observations.py", "_local_projection")}
