"""The search against brute force over walks with a fixed-walk LP, hand-checked cases, reasons."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import linprog

from planner import load_network, plan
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
    more = dict(battery, soc_initial=battery["soc_initial"] + (extra + 1e-6 * C) / C)
    if more["soc_initial"] <= 1.0:
        assert plan(dict(q, battery=more), network=net).feasible
    less = dict(battery, soc_initial=battery["soc_initial"] + (extra - 1e-4 * C) / C)
    if less["soc_initial"] <= 1.0:
        assert not plan(dict(q, battery=less), network=net).feasible
