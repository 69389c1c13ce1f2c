"""Convex programs: fixed-walk charging LP, SoC-expanded flow LP, eco-speed."""

from __future__ import annotations

import itertools
import math

import networkx as nx
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq, minimize_scalar

from planner.convex import (
    charge_schedule,
    curve_charge_time_s,
    eco_speed,
    edge_energy_per_m_wh,
    flow_lp,
)
from planner.models import Battery

from .reference import brute_force, evaluate_walk, random_query, ref_network

BAT = dict(capacity_wh=500.0, soc_initial=0.3, soc_min=0.1, soc_max=0.9)


# ------------------------------------------------------------------ (a) fixed-walk LP


def test_charge_at_the_faster_charger():
    # A(10 kW) -100 Wh-> B(20 kW) -300 Wh-> C; s0 = 150, reserve 50, cap 450
    walk = ["A", "B", "C"]
    for objective in ("time", "energy"):
        r = charge_schedule(walk, [100.0, 300.0], [60.0, 90.0], {"A": 10e3, "B": 20e3},
                            objective=objective, **BAT)  # fmt: skip
        assert r.feasible
        np.testing.assert_allclose(r.charge_wh, [0.0, 300.0, 0.0], atol=1e-5)
        np.testing.assert_allclose(r.charge_time_s, 3600 * 300 / 20e3, rtol=1e-6)
        np.testing.assert_allclose(r.total_time_s, 150 + 54.0, rtol=1e-6)
        np.testing.assert_allclose(r.energy_wh, 400.0, rtol=1e-7)
        np.testing.assert_allclose(r.soc_arrival_wh, [150.0, 50.0, 50.0], atol=1e-5)


def test_charge_before_a_downhill_and_cap_loss_in_energy_objective():
    # A(charger) +150 -> B -250 (downhill) -> C +350 -> D. s0 = 200, cap 450, reserve 50.
    walk = ["A", "B", "C", "D"]
    e = [150.0, -250.0, 350.0]
    t = [10.0, 10.0, 10.0]
    bat = dict(BAT, soc_initial=0.4)
    r = charge_schedule(walk, e, t, {"A": 10e3}, objective="time", **bat)
    # no charge: B 50, C 300, D -50 < 50: need 100 Wh more at C; charge at A is 100 Wh;
    # then B 150, C min(400, 450) = 400, D 50: no cap loss
    np.testing.assert_allclose(r.charge_wh[0], 100.0, atol=1e-5)
    np.testing.assert_allclose(r.soc_arrival_wh, [200, 150, 400, 50], atol=1e-5)
    np.testing.assert_allclose(r.energy_wh, 250.0, atol=1e-5)
    np.testing.assert_allclose(r.lp_value, 36.0, rtol=1e-6)


def _exact_cost(walk, e, power, q, bat, objective):
    """Exact cost of requested charges ``q`` (arrays broadcast together, one per node)."""
    C = bat["capacity_wh"]
    s0, smin, cap = bat["soc_initial"] * C, bat["soc_min"] * C, bat["soc_max"] * C
    s = np.full(np.broadcast(*q).shape, s0)
    charged = np.zeros_like(s)
    ctime = np.zeros_like(s)
    ok = np.ones(s.shape, dtype=bool)
    for i in range(len(walk)):
        d = np.where(q[i] > 0, np.minimum(s + q[i], np.maximum(cap, s)), s)
        if walk[i] in power:
            charged += d - s
            ctime += 3600 * (d - s) / power[walk[i]]
        s = d
        if i < len(e):
            s = np.minimum(s - e[i], cap)
            ok &= s >= smin - 1e-9
    return np.where(ok, ctime if objective == "time" else s0 - s + charged, np.inf)


@pytest.mark.parametrize("objective", ["time", "energy"])
def test_relaxation_is_exact_against_grid_search(objective):
    """The LP's value equals its exact replay and is no worse than any gridded exact schedule.

    Walks A(charger) -> B -> C(charger) -> D -> E with downhills (regeneration) and caps that
    bind; the grid search evaluates the exact, non-convex dynamics.
    """
    n_lp = 0
    for seed in range(16):
        rng = np.random.default_rng(seed)
        walk = ["A", "B", "C", "D", "E"]
        e = rng.uniform(-250, 200, size=4)
        e[-1] = rng.uniform(150, 350)
        t = rng.uniform(10, 100, size=4)
        power = {"A": float(rng.uniform(5e3, 40e3)), "C": float(rng.uniform(5e3, 40e3))}
        bat = dict(capacity_wh=500.0, soc_initial=float(rng.uniform(0.1, 0.6)), soc_min=0.1,
                   soc_max=float(rng.uniform(0.7, 1.0)))  # fmt: skip
        r = charge_schedule(walk, e, t, power, objective=objective, **bat)
        qa, qc = np.meshgrid(np.linspace(0, 500, 501), np.linspace(0, 500, 501))
        best = float(_exact_cost(walk, e, power, [qa, 0, qc, 0, 0], bat, objective).min())
        if not r.feasible:
            assert best == math.inf
            continue
        exact = r.charge_time_s if objective == "time" else r.energy_wh
        if r.lp_value is not None:
            n_lp += 1
            # the exact replay of the LP solution is as good as the relaxed optimum
            np.testing.assert_allclose(exact, r.lp_value, rtol=1e-6, atol=1e-5)
        # no exact schedule on the grid beats it, and the grid (1 Wh steps) comes close to it
        assert exact <= best + 1e-6 * max(1, abs(best))
        step = 1.0
        slack = 2 * step * 3600 / min(power.values()) if objective == "time" else 2 * step
        assert best <= exact + slack
    assert n_lp >= 8


def test_charge_schedule_matches_reference_lp_and_lazy():
    """cvxpy/Clarabel LP == scipy/HiGHS LP == lazy rule (one charger) on random walks."""
    rng = np.random.default_rng(5)
    n_cmp = n_lazy = 0
    while n_cmp < 40:
        q = random_query(rng)
        net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
        if not net.chargers or any(not isinstance(c, float) for c in net.chargers.values()):
            continue
        bat = Battery(**q["battery"])
        ref = brute_force(net, bat, q["origin"], q["destination"], q["objective"])
        if not ref.feasible or not ref.best.stops():
            continue
        w = ref.best.walk
        e = [net.edges[p][0] for p in itertools.pairwise(w)]
        t = [net.edges[p][1] for p in itertools.pairwise(w)]
        mine = charge_schedule(w, e, t, net.chargers, objective=q["objective"],
                               **bat.model_dump())  # fmt: skip
        lp = evaluate_walk(w, net, bat, q["objective"], method="lp")
        assert mine.feasible and lp.feasible
        np.testing.assert_allclose(mine.total_time_s, lp.total_time_s, rtol=1e-6, atol=1e-4)
        np.testing.assert_allclose(mine.energy_wh, lp.energy_wh, rtol=1e-6, atol=1e-4)
        assert np.all(mine.soc_arrival_wh >= bat.soc_min * bat.capacity_wh - 1e-6)
        n_cmp += 1
        if len({w[i] for i in range(len(w) - 1) if w[i] in net.chargers}) == 1:
            lazy = evaluate_walk(w, net, bat, q["objective"], method="lazy")
            np.testing.assert_allclose(lazy.total_time_s, lp.total_time_s, rtol=1e-6)
            np.testing.assert_allclose(lazy.energy_wh, lp.energy_wh, rtol=1e-6, atol=1e-6)
            n_lazy += 1
    assert n_lazy >= 10


def test_infeasible_walk_is_an_answer():
    r = charge_schedule(["A", "B"], [600.0], [10.0], {"A": 10e3}, **BAT)
    assert not r.feasible and r.reason
    r = charge_schedule(["A", "B"], [600.0], [10.0], {}, **BAT)
    assert not r.feasible and "no charger" in r.reason
    r = charge_schedule(["A", "B"], [10.0], [10.0], {}, **dict(BAT, soc_initial=0.05))
    assert not r.feasible and "below the reserve" in r.reason


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(energy_wh=[1.0, 2.0]), "shape"),
        (dict(energy_wh=[np.nan]), "finite"),
        (dict(time_s=[-1.0]), "non-negative"),
        (dict(objective="fast"), "objective"),
        (dict(charger_power_w={"A": -5.0}), "charger_power_w"),
        (dict(capacity_wh=0.0), "capacity_wh"),
        (dict(soc_min=0.95), "soc_min"),
        (dict(soc_initial=1.5), "soc_initial"),
    ],
)
def test_charge_schedule_rejects_bad_input(kwargs, match):
    args = dict(walk=["A", "B"], energy_wh=[1.0], time_s=[1.0], charger_power_w={"A": 1e3})
    args.update(BAT)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        charge_schedule(**args)


# ------------------------------------------------------------------ curves


@pytest.mark.parametrize(
    "curve, a, b",
    [
        ([[0.0, 50e3], [0.8, 50e3], [1.0, 10e3]], 0.1, 0.95),
        ([[0.0, 50e3], [0.8, 50e3], [1.0, 10e3]], 0.85, 0.9),
        ([[0.2, 20e3], [0.5, 20e3], [0.7, 5e3]], 0.0, 1.0),
    ],
)
def test_curve_charge_time_closed_form_equals_quadrature(curve, a, b):
    from scipy.integrate import quad

    C = 80e3
    xs, ps = [p[0] for p in curve], [p[1] for p in curve]
    val, _ = quad(lambda s: 1 / np.interp(s, xs, ps), a, b, points=xs, limit=200)
    np.testing.assert_allclose(curve_charge_time_s(curve, C, a, b), 3600 * C * val, rtol=1e-9)


# ------------------------------------------------------------------ (b) flow LP


def _line_network():
    nodes = ["A", "B", "C"]
    edges = [("A", "B", 100.0, 60.0), ("B", "C", 300.0, 90.0), ("A", "C", 900.0, 100.0)]
    return nodes, edges


def test_flow_lp_small_network():
    nodes, edges = _line_network()
    fl = flow_lp(nodes, edges, {"A": 10e3, "B": 20e3}, origin="A", destination="C",
                 objective="time", n_levels=40, **BAT)  # fmt: skip
    assert fl.feasible and fl.path == ["A", "B", "C"]
    # exact optimum 150 + 54 s; the grid step is 10 Wh: 300 Wh on a level exactly
    np.testing.assert_allclose(fl.cost, 204.0, rtol=1e-6)
    # a unit flow: one unit leaves the source (split only between tied optimal paths)
    tails, heads, costs, src, sink = fl.arcs
    np.testing.assert_allclose(fl.flow[tails == src].sum(), 1.0, atol=1e-6)
    np.testing.assert_allclose(fl.flow[heads == sink].sum(), 1.0, atol=1e-6)
    fe = flow_lp(nodes, edges, {"A": 10e3, "B": 20e3}, origin="A", destination="C",
                 objective="energy", n_levels=40, **BAT)  # fmt: skip
    np.testing.assert_allclose(fe.cost, 400.0, rtol=1e-6)


def test_flow_lp_infeasible_and_unreachable():
    nodes, edges = _line_network()
    fl = flow_lp(nodes, edges, {}, origin="A", destination="C", n_levels=20, **BAT)
    assert not fl.feasible and fl.cost is None
    fl = flow_lp(nodes, edges, {"A": 10e3}, origin="C", destination="A", n_levels=20, **BAT)
    assert not fl.feasible


@pytest.mark.parametrize("seed", range(8))
def test_flow_lp_equals_shortest_path_in_expanded_graph(seed):
    """LP optimum == Bellman-Ford on the same expanded arcs (total unimodularity)."""
    rng = np.random.default_rng(seed + 100)
    q = random_query(rng)
    while not q["network"]["chargers"]:
        q = random_query(rng)
    net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
    edges = [(u, v, e, t) for (u, v), (e, t) in net.edges.items()]
    for objective in ("time", "energy"):
        fl = flow_lp(net.nodes, edges, net.chargers, origin=q["origin"],
                     destination=q["destination"], objective=objective, n_levels=30,
                     **q["battery"])  # fmt: skip
        tails, heads, costs, src, sink = fl.arcs
        g = nx.DiGraph()
        g.add_nodes_from([src, sink])
        for a, b, c in zip(tails, heads, costs, strict=True):
            if g.has_edge(a, b):
                c = min(c, g.edges[a, b]["w"])
            g.add_edge(int(a), int(b), w=float(c))
        try:
            sp = nx.bellman_ford_path_length(g, src, sink, weight="w")
        except nx.NetworkXNoPath:
            sp = None
        if sp is None:
            assert not fl.feasible
        else:
            assert fl.feasible
            np.testing.assert_allclose(fl.cost, sp, rtol=1e-6, atol=1e-6)


# ------------------------------------------------------------------ (c) eco-speed


VEH = dict(Km=2e-4, Kv=0.8, regen_efficiency=0.6, auxiliary_power_w=400.0)


def _scipy_eco(L, kt, vmin, vmax, T, veh):
    """Lagrangian dual by bisection on the multiplier, each edge a bounded scalar problem."""

    def speeds(lam):
        out = []
        for li, k, lo, hi in zip(L, kt, vmin, vmax, strict=True):
            f = lambda v, k=k: float(edge_energy_per_m_wh(v, k, **veh)) + lam / v  # noqa: E731
            res = minimize_scalar(f, bounds=(lo, hi), method="bounded",
                                  options=dict(xatol=1e-10))  # fmt: skip
            cands = [res.x, lo, hi]
            out.append(min(cands, key=f))
            del li
        return np.array(out)

    def slack(lam):
        return float(np.sum(L / speeds(lam))) - T

    if slack(0.0) <= 0:
        v = speeds(0.0)
    else:
        hi = 1e-3
        while slack(hi) > 0:
            hi *= 4
        v = speeds(brentq(slack, 0.0, hi, xtol=1e-14, rtol=1e-12))
    return v, float(np.sum(L * edge_energy_per_m_wh(v, kt, **veh)))


@pytest.mark.parametrize("seed", range(6))
def test_eco_speed_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    K = int(rng.integers(1, 6))
    L = rng.uniform(200, 2000, K)
    kt = rng.uniform(-1500, 800, K)  # downhills with regeneration and climbs
    vmin, vmax = np.full(K, 3.0), rng.uniform(12, 25, K)
    base = rng.uniform(6, 12, K)
    T = float(np.sum(L / base)) * rng.uniform(0.7, 1.3)
    r = eco_speed(L, kt, speed_min_mps=vmin, speed_max_mps=vmax, deadline_s=T,
                  baseline_speed_mps=base, **VEH)  # fmt: skip
    v_ref, e_ref = _scipy_eco(L, kt, vmin, vmax, T, VEH)
    assert r.feasible
    np.testing.assert_allclose(r.energy_wh, e_ref, rtol=1e-5, atol=1e-6)
    assert r.time_s <= T * (1 + 1e-12)
    base_e = np.sum(L * edge_energy_per_m_wh(base, kt, **VEH))
    np.testing.assert_allclose(r.baseline_energy_wh, base_e, rtol=1e-12)
    np.testing.assert_allclose(r.energy_saved_wh, r.baseline_energy_wh - r.energy_wh)
    if np.sum(L / base) <= T:  # the baseline meets the deadline: eco-speed can only save
        assert r.energy_saved_wh >= -1e-6


def test_eco_speed_energy_per_metre_is_convex_in_speed():
    rng = np.random.default_rng(3)
    v = np.linspace(1.0, 30.0, 2001)
    for _ in range(50):
        veh = dict(Km=rng.uniform(0, 1e-3), Kv=rng.uniform(0, 2), regen_efficiency=rng.uniform(),
                   auxiliary_power_w=rng.uniform(0, 2000))  # fmt: skip
        e = edge_energy_per_m_wh(v, rng.uniform(-3000, 1500), **veh)
        second = e[2:] - 2 * e[1:-1] + e[:-2]
        assert np.all(second >= -1e-12 * np.abs(e).max())


def test_eco_speed_infeasible_deadline_is_an_answer():
    r = eco_speed([1000.0, 1000.0], [300.0, 300.0], speed_min_mps=2.0, speed_max_mps=10.0,
                  deadline_s=150.0, baseline_speed_mps=8.0, **VEH)  # fmt: skip
    assert not r.feasible and "least drive time 200" in r.reason
    assert r.speed_mps is None and r.energy_saved_wh is None
    np.testing.assert_allclose(r.baseline_time_s, 250.0)


def test_eco_speed_loose_deadline_reaches_unconstrained_minimum():
    veh = dict(VEH, regen_efficiency=0.0)
    r = eco_speed([1000.0], [400.0], speed_min_mps=1.0, speed_max_mps=30.0, deadline_s=1e6,
                  baseline_speed_mps=15.0, **veh)  # fmt: skip
    f = lambda v: float(edge_energy_per_m_wh(v, 400.0, **veh))  # noqa: E731
    res = minimize_scalar(f, bounds=(1.0, 30.0), method="bounded", options=dict(xatol=1e-10))
    np.testing.assert_allclose(r.speed_mps[0], res.x, rtol=1e-3)
    assert r.energy_saved_wh > 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(length_m=[-1.0]), "length_m"),
        (dict(speed_min_mps=0.0), "speed bounds"),
        (dict(speed_max_mps=1.0, speed_min_mps=2.0), "speed bounds"),
        (dict(deadline_s=0.0), "deadline_s"),
        (dict(regen_efficiency=1.5), "regen_efficiency"),
        (dict(baseline_speed_mps=np.nan), "baseline_speed_mps"),
    ],
)
def test_eco_speed_rejects_bad_input(kwargs, match):
    args = dict(length_m=[100.0], kt_n=[300.0], speed_min_mps=1.0, speed_max_mps=20.0,
                deadline_s=100.0, baseline_speed_mps=10.0, **VEH)  # fmt: skip
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        eco_speed(**args)


@pytest.mark.parametrize("seed", range(4))
def test_eco_speed_route_uses_the_semantics_edge_energy(seed):
    """Baseline and optimal energies recomputed edge by edge with the reference formula."""
    from planner.convex import eco_speed_route
    from planner.models import Vehicle
    from planner.network import load_network

    from .reference import edge_energy_wh as ref_edge_energy

    rng = np.random.default_rng(seed + 40)
    q = random_query(rng)
    net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
    pairs = [(u, v) for (u, v) in net.edges]
    while len(q["network"]["nodes"]) < 3 or not pairs:
        q = random_query(rng)
        net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
        pairs = [(u, v) for (u, v) in net.edges]
    # a route: the longest simple path from the first edge's source
    src = pairs[0][0]
    path = max(
        (p for t in net.nodes if t != src for p in nx.all_simple_paths(net.graph, src, t)),
        key=len,
    )
    base_t = sum(net.edges[p][1] for p in itertools.pairwise(path))
    loaded = load_network(q["network"])
    r = eco_speed_route(
        loaded, q["vehicle"], path, deadline_s=1.1 * base_t, payload_kg=q["payload_kg"],
        speed_min_mps=2.0, speed_max_mps=25.0,
    )  # fmt: skip
    assert r.feasible
    base_e = sum(net.edges[p][0] for p in itertools.pairwise(path))
    np.testing.assert_allclose(r.baseline_energy_wh, base_e, rtol=1e-9)
    veh = Vehicle(**q["vehicle"])
    spec = {(e["source"], e["target"]): e for e in q["network"]["edges"]}
    z = {n["id"]: n["elevation_m"] for n in q["network"]["nodes"]}
    again = sum(
        ref_edge_energy(
            spec[(a, b)]["length_m"],
            z[b] - z[a],
            veh.Kt[spec[(a, b)]["terrain"]],
            v,
            veh,
            q["payload_kg"],
        )  # fmt: skip
        for (a, b), v in zip(itertools.pairwise(path), r.speed_mps, strict=True)
    )
    np.testing.assert_allclose(r.energy_wh, again, rtol=1e-9)
    assert r.time_s <= 1.1 * base_t * (1 + 1e-12)
    assert r.energy_saved_wh >= -1e-6  # the baseline speeds are feasible: no loss


@settings(max_examples=60, deadline=None)
@given(
    e=st.lists(st.floats(-300, 400), min_size=1, max_size=6),
    chargers=st.sets(st.integers(0, 5), max_size=3),
    soc0=st.floats(0.1, 1.0),
    soc_max=st.floats(0.6, 1.0),
    objective=st.sampled_from(["time", "energy"]),
)
# cases this property once found: arrivals 2e-8 to 1e-5 Wh under the 60 Wh reserve
@example(
    e=[40.93337961387152, 285.0926802104956],
    chargers={0, 1, 5},
    soc0=0.31173540553237533,
    soc_max=0.9440909822270861,
    objective="time",
)
@example(
    e=[39.58902298274825, 196.09158300266864],
    chargers={0, 1},
    soc0=0.3391372618629248,
    soc_max=0.6024707315137112,
    objective="energy",
)
@example(
    e=[-56.63958497729524, 107.10680773348179, 269.18618290845666],
    chargers={0, 2, 5},
    soc0=0.5127266762605134,
    soc_max=0.7241361345714225,
    objective="time",
)
def test_charge_schedule_profile_obeys_the_exact_dynamics(e, chargers, soc0, soc_max, objective):
    """Any answer's SoC profile is the exact replay, above the reserve, within the cap."""
    K = len(e)
    walk = [f"n{i}" for i in range(K + 1)]
    power = {f"n{i}": 10e3 + 5e3 * i for i in chargers if i < K}
    bat = dict(capacity_wh=600.0, soc_initial=soc0, soc_min=0.1, soc_max=soc_max)
    r = charge_schedule(walk, e, np.full(K, 10.0), power, objective=objective, **bat)
    C, cap, smin = 600.0, soc_max * 600.0, 60.0
    if not r.feasible:
        # infeasible only if even filling up at every charger fails
        s, ok = soc0 * C, True
        for i in range(K):
            if walk[i] in power:
                s = max(s, cap)
            s = min(s - e[i], cap)
            ok &= s >= smin - 1e-9
        assert not ok
        return
    s = soc0 * C
    for i in range(K + 1):
        np.testing.assert_allclose(r.soc_arrival_wh[i], s, atol=1e-6)
        assert s >= smin - (1e-9 + 1e-12 * C)  # the reserve, up to round-off
        if r.charge_wh[i] > 0:
            assert walk[i] in power
            s = s + r.charge_wh[i]
            assert s <= max(cap, soc0 * C) + 1e-6
        np.testing.assert_allclose(r.soc_departure_wh[i], s, atol=1e-6)
        if i < K:
            s = min(s - e[i], cap)
    np.testing.assert_allclose(r.energy_wh, soc0 * C - s + r.charge_wh.sum(), atol=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(origin="Z"), "origin"),
        (dict(destination="Z"), "destination"),
        (dict(n_levels=0), "n_levels"),
        (dict(objective="fast"), "objective"),
    ],
)
def test_flow_lp_rejects_bad_input(kwargs, match):
    nodes, edges = _line_network()
    args = dict(origin="A", destination="C", n_levels=10, **BAT)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        flow_lp(nodes, edges, {"A": 1e3}, **args)
