"""Exact least time with curved chargers (charging function propagation).

Three independent references:

* frvcpy (Froger et al. 2019, an exact fixed-route labelling with concave piecewise-linear
  charging functions) on the E-VRP-NL instance it ships, against its known optima, and its own
  solver on routes drawn here with a partial start charge;
* a brute force over walks (the candidate walks of ``tests/planner/reference.py``, up to five
  charging events) whose charging on each fixed walk is optimised independently: a dynamic
  programme over a fine SoC grid, then SLSQP from its best point, with a closed-form charging
  time written out here;
* hypothesis: the answer never takes less time than that reference optimum and never crosses
  the reserve in an independent replay.
"""

from __future__ import annotations

import importlib.util
import io
import itertools
import math
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.optimize import minimize

import planner
from planner.models import Battery

from .reference import (
    TooManyWalks,
    candidate_walks,
    recompute_answer,
    ref_network,
    walk_feasible,
)

ROOT = Path(__file__).resolve().parents[2]


def _fixed_route():
    spec = importlib.util.spec_from_file_location(
        "fixed_route", ROOT / "benchmarks" / "fixed_route.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


FR = _fixed_route()
DATA = FR.frvcpy_data()
needs_frvcpy = pytest.mark.skipif(DATA is None, reason="frvcpy is not installed")


@needs_frvcpy
def test_frvcpy_instance_known_optima():
    """All 133 routes: the planner's duration equals the known optimum (given to 1e-6 h)."""
    inst, routes = DATA
    q_init = float(inst["max_q"])
    got, want = [], []
    for name in sorted(routes):
        r = routes[name]
        ans = planner.plan(FR.route_query(inst, r["route"], q_init))
        assert ans.feasible and "exact" in ans.reason, (name, ans.reason)
        got.append(ans.total_time_s / 3600.0)
        want.append(r["obj"])
    assert len(got) == 133
    assert_allclose(got, want, atol=2e-6, rtol=0)


@needs_frvcpy
@pytest.mark.parametrize("seed", range(8))
def test_frvcpy_solver_on_drawn_routes_with_a_partial_start_charge(seed):
    """The customers of a shipped route in a drawn order, a drawn start charge: the planner's
    duration equals frvcpy's optimum; frvcpy rejects routes beyond the instance's t_max [h],
    which the planner does not know (its answer is then longer than t_max)."""
    from frvcpy import solver

    inst, routes = DATA
    rng = np.random.default_rng(seed)
    names = sorted(routes)
    base = routes[names[int(rng.integers(0, len(names)))]]["route"]
    inner = [int(c) for c in rng.permutation(base[1:-1])]
    route = [0, *inner, 0]
    q_init = float(rng.uniform(0.4, 0.95)) * float(inst["max_q"])
    with redirect_stdout(io.StringIO()):
        obj, _ = solver.Solver(inst, route, q_init).solve()
    ans = planner.plan(FR.route_query(inst, route, q_init))
    if obj is None or not math.isfinite(obj):
        assert not ans.feasible or ans.total_time_s / 3600.0 > float(inst["t_max"])
        return
    assert ans.feasible, ans.reason
    assert_allclose(ans.total_time_s / 3600.0, obj, rtol=1e-7)


# --------------------------------------------------------------------------------------------
# Brute force with several curved chargers
# --------------------------------------------------------------------------------------------


def phi(curve, C, s):
    """``int_0^s 3600 dE / P(E)`` [s] for a power curve ``[(soc, power_w), ...]``, written out:
    on ``P = p0 + b (E - e0)``, ``3600 ln(P(E1) / P(E0)) / b``; constant outside the curve."""
    es = [a * C for a, _ in curve]
    ps = [p for _, p in curve]
    total = 0.0
    if s <= es[0]:
        return 3600.0 * s / ps[0]
    total = 3600.0 * es[0] / ps[0]
    for k in range(len(es) - 1):
        e0, p0, e1, p1 = es[k], ps[k], es[k + 1], ps[k + 1]
        top = min(s, e1)
        if top <= e0:
            break
        b = (p1 - p0) / (e1 - e0)
        pt = p0 + b * (top - e0)
        total += 3600.0 * (top - e0) / p0 if abs(b) < 1e-15 else 3600.0 * math.log(pt / p0) / b
    if s > es[-1]:
        total += 3600.0 * (s - es[-1]) / ps[-1]
    return total


def walk_setup(walk, net, battery):
    C = battery.capacity_wh
    e = [net.edges[(a, b)][0] for a, b in itertools.pairwise(walk)]
    drive = sum(net.edges[(a, b)][1] for a, b in itertools.pairwise(walk))
    visits = [i for i in range(len(walk) - 1) if walk[i] in net.chargers]
    cum = np.concatenate([[0.0], np.cumsum(e)])
    curves = [net.chargers[walk[i]] for i in visits]
    smin = battery.soc_min * C
    ends = [*visits[1:], len(walk) - 1]
    # least departure SoC at each visit to reach the next visit (or the end) above the reserve
    need = [
        smin + max(cum[k] - cum[i] for k in range(i + 1, j + 1))
        for i, j in zip(visits, ends, strict=True)
    ]
    gaps = [cum[visits[0]]] + [cum[visits[j]] - cum[visits[j - 1]] for j in range(1, len(visits))]
    return C, drive, visits, cum, curves, need, gaps


def walk_grid(walk, net, battery, n_levels=100):
    """Charging on a fixed walk (flat network: no regeneration) by a dynamic programme over
    departure SoCs on a grid between the reserve and the cap: ``(time [s], departures)``."""
    C, drive, visits, cum, curves, need, gaps = walk_setup(walk, net, battery)
    s0, smin, cap = battery.soc_initial * C, battery.soc_min * C, battery.soc_max * C
    first = visits[0] if visits else len(walk) - 1
    if any(s0 - cum[k] < smin - 1e-9 for k in range(1, first + 1)):
        return math.inf, []
    if not visits:
        return drive, []
    levels = np.linspace(smin, cap, n_levels)
    a0 = s0 - gaps[0]
    ys = np.unique(np.concatenate([levels, [max(a0, need[0])]]))
    ys = ys[(ys >= a0 - 1e-9) & (ys >= need[0] - 1e-9) & (ys <= cap + 1e-9)]
    if ys.size == 0:
        return math.inf, []
    cost = np.array([phi(curves[0], C, y) - phi(curves[0], C, a0) for y in ys])
    hist = [[float(y)] for y in ys]
    for j in range(1, len(visits)):
        arr = ys - gaps[j]
        cand = np.unique(np.concatenate([levels, arr, [need[j]]]))
        cand = cand[(cand >= need[j] - 1e-9) & (cand <= cap + 1e-9)]
        pc = np.array([phi(curves[j], C, y) for y in cand])
        pa = np.array([phi(curves[j], C, a) for a in arr])
        tot = cost[:, None] + pc[None, :] - pa[:, None]
        tot[cand[None, :] < arr[:, None] - 1e-9] = np.inf
        arg = np.argmin(tot, axis=0)
        new_cost = tot[arg, np.arange(cand.size)]
        keep = np.isfinite(new_cost)
        if not keep.any():
            return math.inf, []
        hist = [[*hist[i], float(y)] for i, y, k in zip(arg, cand, keep, strict=True) if k]
        ys, cost = cand[keep], new_cost[keep]
    i = int(np.argmin(cost))
    return drive + float(cost[i]), hist[i]


def walk_polish(walk, net, battery, y0):
    """SLSQP on the departure SoCs of a fixed walk from ``y0``: the charging time [s]."""
    C, drive, visits, cum, curves, need, gaps = walk_setup(walk, net, battery)
    s0, smin, cap = battery.soc_initial * C, battery.soc_min * C, battery.soc_max * C
    m = len(visits)

    def total(y):
        t, s = 0.0, s0
        for j in range(m):
            a = s - gaps[j]
            yy = max(y[j], a)
            t += phi(curves[j], C, yy) - phi(curves[j], C, a)
            s = yy
        return t

    def departures(y):
        out, s = [], s0
        for j in range(m):
            s = max(y[j], s - gaps[j])
            out.append(s)
        return out

    cons = [{"type": "ineq", "fun": lambda y, j=j: departures(y)[j] - need[j]} for j in range(m)]
    res = minimize(total, np.array(y0), method="SLSQP", bounds=[(smin, cap)] * m,
                   constraints=cons, options={"ftol": 1e-14, "maxiter": 500})  # fmt: skip
    best = total(y0)
    if all(c["fun"](res.x) >= -1e-9 for c in cons):
        best = min(best, total(res.x))
    return drive + best


def curved_line_case(rng, n_nodes=None):
    """A flat corridor with curved chargers and shortcuts: several charging events needed."""
    n = int(n_nodes or rng.integers(5, 8))
    nodes = [{"id": f"n{i}", "x_m": 1500.0 * i, "y_m": 0.0} for i in range(n)]
    edges = []
    for i in range(n - 1):
        back = rng.random() < 0.3  # a way back to an earlier (maybe faster) charger
        for a, b in ((i, i + 1), (i + 1, i)) if back else ((i, i + 1),):
            edges.append(
                {
                    "source": f"n{a}",
                    "target": f"n{b}",
                    "length_m": 1500.0,
                    "terrain": "road",
                    "speed_mps": float(rng.uniform(8, 14)),
                }  # fmt: skip
            )
    for i in sorted({int(x) for x in rng.integers(0, n - 2, size=int(rng.integers(0, 3)))}):
        # a few longer, faster links
        j = min(n - 1, i + 2)
        edges.append(
            {
                "source": f"n{i}",
                "target": f"n{j}",
                "length_m": 3300.0,
                "terrain": "road",
                "speed_mps": float(rng.uniform(14, 20)),
            }  # fmt: skip
        )
    chargers = []
    for i in range(n - 1):
        if i == 0 or rng.random() < 0.8:
            p = float(rng.uniform(15e3, 80e3))
            k1 = float(rng.uniform(0.2, 0.6))
            k2 = float(rng.uniform(k1 + 0.05, 0.95))
            curve = [[0.0, p], [k1, p * rng.uniform(0.6, 1.0)], [k2, p * rng.uniform(0.2, 0.5)],
                     [1.0, p * 0.1]]  # fmt: skip
            curve = [[a, min(b, curve[i - 1][1]) if i else b] for i, (a, b) in enumerate(curve)]
            chargers.append({"node": f"n{i}", "power_w": p, "curve": curve})
    vehicle = {
        "Km": 0.0,
        "Kv": 0.5,
        "Kt": {"road": 400.0},
        "mass_kg": 3000.0,
        "drivetrain_efficiency": 0.9,
        "auxiliary_power_w": float(rng.uniform(0, 500)),
    }
    q = {
        "network": {"nodes": nodes, "edges": edges, "chargers": chargers},
        "vehicle": vehicle,
        "origin": "n0",
        "destination": f"n{n - 1}",
        "objective": "time",
    }
    net = ref_network(q["network"], vehicle)
    e_edge = max(v[0] for v in net.edges.values())
    usable = e_edge * float(rng.uniform(1.3, 2.2))
    soc_min, soc_max = 0.1, 0.9
    C = usable / (soc_max - soc_min)
    q["battery"] = {
        "capacity_wh": C,
        "soc_initial": soc_min + float(rng.uniform(0.5, 1.0)) * usable / C,
        "soc_min": soc_min,
        "soc_max": soc_max,
    }
    return q, net


def brute(q, net, k_max=4, max_walks=1500):
    """Least time over the candidate walks: the grid optimum of every walk, polished by SLSQP
    on the walks whose grid optimum is within 2 % of the best."""
    bat = Battery(**q["battery"])
    walks, _ = candidate_walks(net, q["origin"], q["destination"], k_max=k_max, max_walks=max_walks)
    grid = []
    for w in walks:
        w = list(w)
        if walk_feasible(w, net, bat):
            t, y = walk_grid(w, net, bat)
            if t < math.inf:
                grid.append((t, w, y))
    if not grid:
        return math.inf, bat
    top = min(t for t, _, _ in grid)
    best = top
    for t, w, y in grid:
        if t <= top * 1.02:
            best = min(best, walk_polish(w, net, bat, y) if y else t)
    return best, bat


def small_case(rng, n_nodes=None):
    """A corridor case whose candidate walks are few enough for the brute force."""
    while True:
        q, net = curved_line_case(rng, n_nodes)
        try:
            return q, net, *brute(q, net)
        except TooManyWalks:
            continue


@pytest.mark.parametrize("seed", range(10))
def test_curved_chargers_equal_brute_force(seed):
    q, net, ref, bat = small_case(np.random.default_rng(seed), n_nodes=int(5 + seed % 2))
    ans = planner.plan(q)
    if ref == math.inf:
        assert not ans.feasible
        return
    d = ans.model_dump()
    assert ans.feasible and "exact" in ans.reason
    rec = recompute_answer(d, net, bat, q["origin"], q["destination"])
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    assert_allclose(d["total_time_s"], rec["total_time_s"], rtol=1e-7)
    # never worse than the independent optimum (up to its polishing), never better than it
    # beyond the grid-and-polish tolerance
    assert d["total_time_s"] <= ref * (1 + 1e-9) + 1e-6
    assert d["total_time_s"] >= ref * (1 - 1e-4)


def test_more_than_three_charging_events():
    """A long corridor and a small battery: the optimum charges at four or more stops."""
    rng = np.random.default_rng(7)
    q, net = curved_line_case(rng, n_nodes=7)
    q["network"]["edges"] = [e for e in q["network"]["edges"] if e["length_m"] == 1500.0]
    for i, ch in enumerate(sorted({f"n{k}" for k in range(6)})):
        if all(c["node"] != ch for c in q["network"]["chargers"]):
            q["network"]["chargers"].append(
                {
                    "node": ch,
                    "power_w": 30e3 + 5e3 * i,
                    "curve": [[0.0, 30e3 + 5e3 * i], [0.5, 20e3], [1.0, 5e3]],
                }  # fmt: skip
            )
    net = ref_network(q["network"], q["vehicle"])
    e_edge = max(v[0] for v in net.edges.values())
    C = 1.4 * e_edge / 0.8
    q["battery"] = {"capacity_wh": C, "soc_initial": 0.1 + 1.2 * e_edge / C, "soc_min": 0.1,
                    "soc_max": 0.9}  # fmt: skip
    ref, bat = brute(q, net, k_max=5, max_walks=5000)
    ans = planner.plan(q)
    assert ans.feasible and len(ans.charging_stops) >= 4
    assert ans.total_time_s <= ref * (1 + 1e-9) + 1e-6
    assert ans.total_time_s >= ref * (1 - 1e-4)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_never_below_the_optimum_and_never_below_the_reserve(seed):
    q, net, ref, bat = small_case(np.random.default_rng(seed), n_nodes=5)
    ans = planner.plan(q)
    if ref == math.inf:
        assert not ans.feasible
        return
    assert ans.feasible
    rec = recompute_answer(ans.model_dump(), net, bat, q["origin"], q["destination"])
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    assert rec["total_time_s"] >= ref * (1 - 1e-4)
    assert rec["total_time_s"] <= ref * (1 + 1e-9) + 1e-6


def test_label_limit_falls_back_without_claiming_exactness(monkeypatch):
    """Should the function propagation meet its label limit, the grid method answers, feasible
    and never faster than the exact answer, and its reason does not say exact."""
    import planner.profile_search as ps

    q, net, ref, bat = small_case(np.random.default_rng(0), n_nodes=5)
    exact = planner.plan(q)
    monkeypatch.setattr(ps, "MAX_PROFILE_LABELS", 1)
    approx = planner.plan(q)
    assert exact.feasible and approx.feasible
    assert "exact" not in approx.reason and "grid" in approx.reason
    rec = recompute_answer(approx.model_dump(), net, bat, q["origin"], q["destination"])
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    assert approx.total_time_s >= exact.total_time_s * (1 - 1e-9)
