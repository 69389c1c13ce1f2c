"""Energy objective with curved chargers: least energy, then least time, exact over all walks.

* Corridors (``tests/planner/test_curved_exact.py``: flat, so a walk's energy is the sum of
  its edges' and does not depend on how the charge is split): the energy equals the least over
  the candidate walks of ``tests/planner/reference.py``, and the time equals an independent
  optimum of the charging on the answer's walk (a dynamic programme over a fine SoC grid,
  polished by SLSQP).
* Diamonds: every layer offers two branches of identical edges, so all walks draw exactly the
  same energy and differ only in their chargers; the answer's time equals the least over all
  of them of the same independent per-walk optimum. The label search's tie-break (charge
  splits on a grid, ``planner.search.CURVE_SPLITS``) is slower on some of these cases, so the
  test fails without the exact tie-break.
* Hills with regeneration: the energy equals the brute force of ``reference.py`` and the label
  search (exact in energy), and the time is never above the label search's.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import planner
import planner.profile_search as profile_search
from planner.models import Battery

from .reference import (
    TooManyWalks,
    brute_force,
    candidate_walks,
    random_query,
    recompute_answer,
    ref_network,
    walk_feasible,
)
from .test_curved_exact import curved_line_case, walk_grid, walk_polish


def walk_energy(walk, net):
    return sum(net.edges[(a, b)][0] for a, b in itertools.pairwise(walk))


def least_energy(q, net, bat):
    """Least energy [Wh] over the feasible candidate walks (inf if none)."""
    walks, _ = candidate_walks(net, q["origin"], q["destination"], k_max=4, max_walks=1500)
    best = math.inf
    for w in walks:
        w = list(w)
        if walk_feasible(w, net, bat):
            best = min(best, walk_energy(w, net))
    return best


def walk_least_time(walk, net, bat):
    """Least drive plus charging time [s] on one fixed walk (grid DP, then SLSQP)."""
    t, y = walk_grid(walk, net, bat, n_levels=200)
    return walk_polish(walk, net, bat, y) if y else t


def label_search_answer(q, monkeypatch):
    """The answer of the label search alone (the profile search made to overflow)."""
    with monkeypatch.context() as m:
        m.setattr(profile_search, "MAX_PROFILE_LABELS", -1)
        return planner.plan(q)


SEEDS = range(24)


def _case(seed):
    rng = np.random.default_rng(5000 + seed)
    while True:
        q, net = curved_line_case(rng)
        q["objective"] = "energy"
        bat = Battery(**q["battery"])
        try:
            return q, net, bat, least_energy(q, net, bat)
        except TooManyWalks:
            continue


@pytest.mark.parametrize("seed", SEEDS)
def test_energy_optimum_charges_its_walk_in_least_time(seed):
    q, net, bat, e_ref = _case(seed)
    ans = planner.plan(q)
    if e_ref == math.inf:
        assert not ans.feasible
        return
    assert ans.feasible, ans.reason
    d = ans.model_dump()
    rec = recompute_answer(d, net, bat, q["origin"], q["destination"])
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    assert_allclose(d["energy_wh"], e_ref, rtol=1e-9)
    t_ref = walk_least_time(list(ans.path), net, bat)
    # never slower than the independent optimum on this walk, never faster beyond its grid
    # and polishing tolerance
    assert d["total_time_s"] <= t_ref * (1 + 1e-9) + 1e-6, (d["total_time_s"], t_ref)
    assert d["total_time_s"] >= t_ref * (1 - 1e-4)
    if ans.charging_stops:
        assert "exact" in ans.reason and "least time" in ans.reason, ans.reason
        assert "grid" not in ans.reason


def test_the_cases_split_charge_between_curved_stops():
    """The cases above are not trivial: several need two or more charging stops."""
    multi = 0
    for seed in SEEDS:
        q, _net, _bat, e_ref = _case(seed)
        if e_ref < math.inf:
            multi += len(planner.plan(q).charging_stops) >= 2
    assert multi >= 6


# --------------------------------------------------------------------------------------------
# Diamonds: many walks of exactly equal energy
# --------------------------------------------------------------------------------------------


def diamond_case(rng, layers=4):
    """``m0 -> (a1 | b1) -> m1 -> ... -> m_layers``: the two branches of a layer have identical
    edges (equal energy and drive time), and curved chargers of their own."""
    nodes = [{"id": "m0", "x_m": 0.0, "y_m": 0.0}]
    edges, chargers = [], []

    def curve(p):
        k1 = float(rng.uniform(0.2, 0.6))
        k2 = float(rng.uniform(k1 + 0.05, 0.95))
        p1 = p * float(rng.uniform(0.6, 1.0))
        p2 = min(p1, p * float(rng.uniform(0.2, 0.5)))
        return [[0.0, p], [k1, p1], [k2, p2], [1.0, min(p2, p * 0.1)]]

    for k in range(1, layers + 1):
        # laid out within the edge lengths (1400 m and more): no edge is shorter than the
        # straight line between its ends
        x = 2000.0 * k
        for side, y in (("a", 500.0), ("b", -500.0)):
            nodes.append({"id": f"{side}{k}", "x_m": x - 1000.0, "y_m": y})
        nodes.append({"id": f"m{k}", "x_m": x, "y_m": 0.0})
        length_in, length_out = float(rng.uniform(1400, 2200)), float(rng.uniform(1400, 2200))
        v_in, v_out = float(rng.uniform(8, 14)), float(rng.uniform(8, 14))
        sides = [side for side in "ab" if rng.random() < 0.85] or [str(rng.choice(["a", "b"]))]
        for side in "ab":
            edges.append({"source": f"m{k - 1}", "target": f"{side}{k}", "length_m": length_in,
                          "terrain": "road", "speed_mps": v_in})  # fmt: skip
            edges.append({"source": f"{side}{k}", "target": f"m{k}", "length_m": length_out,
                          "terrain": "road", "speed_mps": v_out})  # fmt: skip
            if side in sides:
                p = float(rng.uniform(10e3, 80e3))
                chargers.append({"node": f"{side}{k}", "power_w": p, "curve": curve(p)})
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
        "origin": "m0",
        "destination": f"m{layers}",
        "objective": "energy",
    }
    net = ref_network(q["network"], vehicle)
    leg = max(net.edges[(f"m{k - 1}", f"a{k}")][0] + net.edges[(f"a{k}", f"m{k}")][0]
              for k in range(1, layers + 1))  # fmt: skip
    usable = leg * float(rng.uniform(1.1, 1.8))
    soc_min, soc_max = 0.1, 0.9
    C = usable / (soc_max - soc_min)
    q["battery"] = {
        "capacity_wh": C,
        "soc_initial": soc_min + float(rng.uniform(0.6, 1.0)) * usable / C,
        "soc_min": soc_min,
        "soc_max": soc_max,
    }
    return q, net, Battery(**q["battery"])


def diamond_reference(q, net, bat):
    """Least energy over the feasible walks, then least time among those of that energy."""
    walks, _ = candidate_walks(net, q["origin"], q["destination"], k_max=4, max_walks=4000)
    feasible = [list(w) for w in walks if walk_feasible(list(w), net, bat)]
    if not feasible:
        return math.inf, math.inf, 0
    e_best = min(walk_energy(w, net) for w in feasible)
    ties = [w for w in feasible if walk_energy(w, net) <= e_best + 1e-9 * bat.capacity_wh]
    return e_best, min(walk_least_time(w, net, bat) for w in ties), len(ties)


DIAMOND_SEEDS = range(12)


@pytest.fixture(scope="module")
def diamonds():
    out = []
    for seed in DIAMOND_SEEDS:
        q, net, bat = diamond_case(np.random.default_rng(900 + seed))
        out.append((q, net, bat, *diamond_reference(q, net, bat)))
    return out


@pytest.mark.parametrize("i", DIAMOND_SEEDS)
def test_ties_between_walks_of_equal_energy_go_to_the_least_time(diamonds, i):
    q, net, bat, e_ref, t_ref, n_ties = diamonds[i]
    assert n_ties >= 2  # the layers' branches tie
    ans = planner.plan(q)
    assert ans.feasible, ans.reason
    d = ans.model_dump()
    rec = recompute_answer(d, net, bat, q["origin"], q["destination"])
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    assert_allclose(d["energy_wh"], e_ref, rtol=1e-9)
    assert_allclose(rec["total_time_s"], d["total_time_s"], rtol=1e-9)
    assert d["total_time_s"] <= t_ref * (1 + 1e-9) + 1e-6, (d["total_time_s"], t_ref)
    assert d["total_time_s"] >= t_ref * (1 - 1e-4), (d["total_time_s"], t_ref)
    assert "exact" in ans.reason and "grid" not in ans.reason, ans.reason


def test_the_grid_tie_break_is_slower_on_some_diamonds(diamonds, monkeypatch):
    """Without the exact search, the label search's grid tie-break loses time on some cases
    (so the test above can fail)."""
    slower = 0
    for q, _net, _bat, _e, t_ref, _n in diamonds:
        grid = label_search_answer(q, monkeypatch)
        assert grid.feasible
        slower += grid.total_time_s > t_ref * (1 + 1e-6) + 1e-3
    assert slower >= 1


# --------------------------------------------------------------------------------------------
# Hills: regeneration and cap losses
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(40))
def test_hills_energy_equals_brute_force_and_time_never_above_the_label_search(seed, monkeypatch):
    rng = np.random.default_rng(7100 + seed)
    q = random_query(rng, charger_counts=(1, 2, 3), p_curved=1.0, curve_any=True)
    q["objective"] = "energy"
    net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
    bat = Battery(**q["battery"])
    # the least energy does not depend on charging powers: the brute force's LP runs on the
    # same chargers at constant power
    flat = {
        **q["network"],
        "chargers": [
            {"node": c["node"], "power_w": c["power_w"]} for c in q["network"]["chargers"]
        ],
    }
    flat_net = ref_network(flat, q["vehicle"], q["payload_kg"])
    try:
        ref = brute_force(flat_net, bat, q["origin"], q["destination"], "energy", k_max=3)
    except TooManyWalks:
        pytest.skip("too many candidate walks for the brute force")
    ans = planner.plan(q)
    assert ans.feasible == ref.feasible, ans.reason
    if not ans.feasible:
        return
    d = ans.model_dump()
    rec = recompute_answer(d, net, bat, q["origin"], q["destination"])
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    assert_allclose(rec["energy_wh"], d["energy_wh"], rtol=1e-9, atol=1e-9 * bat.capacity_wh)
    if ref.complete:
        assert_allclose(d["energy_wh"], ref.best.energy_wh, rtol=1e-9, atol=1e-7)
    else:
        assert d["energy_wh"] <= ref.best.energy_wh + 1e-7 + 1e-9 * abs(ref.best.energy_wh)
    grid = label_search_answer(q, monkeypatch)
    assert_allclose(d["energy_wh"], grid.energy_wh, rtol=1e-9, atol=1e-9 * bat.capacity_wh)
    assert d["total_time_s"] <= grid.total_time_s * (1 + 1e-9) + 1e-6


@pytest.mark.parametrize("seed", range(40))
def test_hills_least_time_never_above_the_label_search(seed, monkeypatch):
    """Time objective on the same hills: the exact search is never slower than any feasible
    plan, the label search's included (regeneration refills a charged battery to the cap,
    and a faster charger after such a descent must still be used)."""
    rng = np.random.default_rng(7100 + seed)
    q = random_query(rng, charger_counts=(1, 2, 3), p_curved=1.0, curve_any=True)
    q["objective"] = "time"
    net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
    bat = Battery(**q["battery"])
    ans = planner.plan(q)
    grid = label_search_answer(q, monkeypatch)
    assert ans.feasible == grid.feasible, ans.reason
    if not ans.feasible:
        return
    rec = recompute_answer(ans.model_dump(), net, bat, q["origin"], q["destination"])
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    assert_allclose(rec["total_time_s"], ans.total_time_s, rtol=1e-9)
    assert ans.total_time_s <= grid.total_time_s * (1 + 1e-9) + 1e-6
