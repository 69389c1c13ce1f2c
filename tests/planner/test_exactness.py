"""Exactness of the planner: brute force over walks and the SoC-expanded flow LP.

200 seeded random small networks (up to 8 nodes, hills with regeneration, constant and curved
chargers, tight batteries, unreachable and not-enough-energy cases). The reference computes
edge energies itself from the Semantics formula (tests/planner/reference.py) and finishes each
candidate walk with the fixed-walk LP (scipy/HiGHS in this inner loop; the library's
cvxpy/Clarabel LP is checked against it in test_convex.py) or, for a curved charger, with the
exact lazy rule and a numerical integral of the charging time.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.convex import flow_lp
from planner.models import Battery

from .reference import (
    TooManyWalks,
    brute_force,
    evaluate_walk,
    least_start_wh,
    random_query,
    recompute_answer,
    ref_network,
)

N_NETWORKS = 200
SEED = 20261214
REL = 1e-3  # 0.1 %
N_LEVELS = 60


def _cases():
    rng = np.random.default_rng(SEED)
    out = []
    while len(out) < N_NETWORKS:
        q = random_query(rng)
        net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
        bat = Battery(**q["battery"])
        try:
            ref = brute_force(net, bat, q["origin"], q["destination"], q["objective"])
        except TooManyWalks:  # pragma: no cover - the generator keeps networks small
            continue
        out.append((q, net, bat, ref))
    return out


@pytest.fixture(scope="module")
def cases():
    return _cases()


def _cost(objective, d):
    return d["total_time_s"] if objective == "time" else d["energy_wh"]


def _close(a, b, scale):
    return abs(a - b) <= REL * max(abs(b), 1e-9) + 1e-6 * scale


def test_case_mix(cases):
    """The seeded set covers the situations the issue asks for."""
    feas = [r for _, _, _, r in cases if r.feasible]
    stops = [r for r in feas if r.best.stops()]
    curved = [
        r
        for q, _, _, r in cases
        if r.feasible and r.best.stops() and any(c.get("curve") for c in q["network"]["chargers"])
    ]
    regen = [q for q, *_ in cases if q["vehicle"]["regen_efficiency"] > 0]
    assert len(cases) == N_NETWORKS
    assert sum(r.unreachable for *_, r in cases) >= 5
    assert sum((not r.feasible) and not r.unreachable for *_, r in cases) >= 20
    assert len(stops) >= 25
    assert len(curved) >= 5
    assert len(regen) >= 50
    assert max(len(q["network"]["nodes"]) for q, *_ in cases) == 8


def _planner_disagreements(cases):
    import planner

    bad = []
    beaten = 0
    n_extra = [0]
    for q, net, bat, ref in cases:
        ans = planner.plan(q).model_dump()
        obj = q["objective"]
        problem = None
        if ans["feasible"] != ref.feasible:
            problem = "feasibility differs"
        elif not ref.feasible:
            said_unreachable = ans.get("unreachable")
            if said_unreachable is None:
                said_unreachable = str(ans.get("reason", "")).startswith("unreachable")
            if bool(said_unreachable) != ref.unreachable:
                problem = "unreachable / not-enough-energy confused"
            elif not ans.get("reason"):
                problem = "infeasible without a reason"
            elif not ref.unreachable:
                # the least extra start energy that would do, recomputed independently
                need = least_start_wh(net, bat, q["origin"], q["destination"])
                extra = ans.get("extra_start_energy_wh")
                s0 = bat.soc_initial * bat.capacity_wh
                if math.isinf(need):
                    if extra is not None:
                        problem = f"extra_start_energy_wh {extra} but no start SoC would do"
                elif extra is None or not math.isclose(
                    extra, need - s0, rel_tol=1e-6, abs_tol=1e-6 * bat.capacity_wh
                ):
                    problem = f"extra_start_energy_wh {extra}, recomputed {need - s0}"
                if problem is None:
                    n_extra[0] += 1
        else:
            try:
                rec = recompute_answer(ans, net, bat, q["origin"], q["destination"])
            except AssertionError as exc:
                problem = f"answer does not replay: {exc}"
                rec = None
            if rec is not None:
                C = bat.capacity_wh
                for key, scale in (
                    ("energy_wh", C),
                    ("drive_time_s", 1.0),
                    ("charge_time_s", 1.0),
                    ("total_time_s", 1.0),
                ):
                    if not math.isclose(ans[key], rec[key], rel_tol=1e-6, abs_tol=1e-6 * scale):
                        problem = f"stated {key} {ans[key]} but recomputed {rec[key]}"
                if not math.isclose(ans["soc_final"], rec["soc_final"], abs_tol=1e-6):
                    problem = f"stated soc_final {ans['soc_final']}, recomputed {rec['soc_final']}"
                if problem is None:
                    mine = _cost(obj, rec)
                    theirs = ref.cost(obj)
                    if mine < theirs - REL * abs(theirs) - 1e-6 and not ref.complete:
                        # the candidate set was bounded (two chargers): the planner's walk,
                        # finished optimally by the reference, becomes a candidate
                        own = evaluate_walk(ans["path"], net, bat, obj, method="lp")
                        beaten += 1
                        if own.feasible:
                            own_cost = own.total_time_s if obj == "time" else own.energy_wh
                            theirs = min(theirs, own_cost)
                    if not _close(mine, theirs, C if obj == "energy" else 1.0):
                        problem = f"{obj} {mine} differs from brute force {theirs}"
        if problem:
            bad.append((problem, q, ans, ref))
    return bad, beaten, n_extra[0]


def _describe(bad):
    lines = []
    for problem, q, ans, ref in bad[:5]:
        best = ref.best
        refd = (
            dict(
                walk=best.walk,
                energy_wh=best.energy_wh,
                total_time_s=best.total_time_s,
                charge_wh=[float(x) for x in best.charge_wh],
            )
            if best
            else dict(feasible=False, unreachable=ref.unreachable)
        )
        lines.append(
            f"{problem}\n  query: {json.dumps(q)}\n  planner: {json.dumps(ans)}\n"
            f"  brute force: {json.dumps(refd)}"
        )
    return f"{len(bad)} disagreements; first ones:\n" + "\n".join(lines)


def test_planner_equals_brute_force(cases):
    bad, _, n_extra = _planner_disagreements(cases)
    assert not bad, _describe(bad)
    assert n_extra >= 20  # not-enough-energy answers whose extra start energy was checked


def _flow(q, net, bat, objective):
    edges = [(u, v, e, t) for (u, v), (e, t) in net.edges.items()]
    return flow_lp(
        net.nodes,
        edges,
        net.chargers,
        capacity_wh=bat.capacity_wh,
        soc_initial=bat.soc_initial,
        soc_min=bat.soc_min,
        soc_max=bat.soc_max,
        origin=q["origin"],
        destination=q["destination"],
        objective=objective,
        n_levels=N_LEVELS,
    )


def _min_power(chargers):
    ps = []
    for spec in chargers.values():
        ps += [spec] if isinstance(spec, float) else [p for _, p in spec]
    return min(ps) if ps else None


def test_flow_lp_agrees_with_brute_force(cases):
    """Conservative (never below the exact optimum), and within the stated gap with slack."""
    n_bounded = 0
    problems = []
    for q, net, bat, ref in cases:
        obj = q["objective"]
        fl = _flow(q, net, bat, obj)
        if not ref.feasible:
            if fl.feasible:
                problems.append(("flow feasible where brute force is not", q, fl))
            continue
        if not fl.feasible:
            # only allowed when the exact optimum is tight against the reserve
            slack = np.min(ref.best.arrival_wh) - bat.soc_min * bat.capacity_wh
            if slack >= len(ref.best.walk) * fl.level_step_wh:
                problems.append(("flow infeasible although the optimum has slack", q, fl))
            continue
        opt = ref.cost(obj)
        tol = 1e-6 * max(1.0, abs(opt)) + 1e-6 * bat.capacity_wh
        if ref.complete and fl.cost < opt - tol:
            problems.append((f"flow {fl.cost} below the exact optimum {opt}", q, fl))
        K = len(ref.best.walk) - 1
        S = len(ref.best.stops())
        slack = np.min(ref.best.arrival_wh) - bat.soc_min * bat.capacity_wh
        if slack >= K * fl.level_step_wh:
            n_bounded += 1
            gap = fl.gap_bound(K, S, _min_power(net.chargers), obj)
            if fl.cost > opt + gap + tol:
                problems.append((f"flow {fl.cost} above optimum {opt} + gap {gap}", q, fl))
        if S == 0 and obj == "time" and not math.isclose(fl.cost, opt, rel_tol=1e-6):
            # without charging the time objective has no discretisation error at all
            if slack >= K * fl.level_step_wh:
                problems.append((f"no-charge time {fl.cost} != {opt}", q, fl))
    assert not problems, "\n".join(f"{p}: {json.dumps(q)}" for p, q, _ in problems[:5])
    assert n_bounded >= 60, n_bounded


def test_flow_lp_converges_with_finer_grid(cases):
    """The flow optimum decreases towards the exact optimum as the grid is refined."""
    picked = [c for c in cases if c[3].feasible and c[3].best.stops()][:6]
    assert picked
    for q, net, bat, ref in picked:
        obj = q["objective"]
        costs = []
        for n in (15, 60, 240):
            edges = [(u, v, e, t) for (u, v), (e, t) in net.edges.items()]
            fl = flow_lp(
                net.nodes, edges, net.chargers, capacity_wh=bat.capacity_wh,
                soc_initial=bat.soc_initial, soc_min=bat.soc_min, soc_max=bat.soc_max,
                origin=q["origin"], destination=q["destination"], objective=obj, n_levels=n,
            )  # fmt: skip
            costs.append(fl.cost if fl.feasible else math.inf)
        opt = ref.cost(obj)
        assert costs[-1] >= opt - 1e-6 * max(1, abs(opt))
        assert costs[-1] - opt <= (costs[0] - opt) + 1e-6 * max(1, abs(opt))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_answer_replays_independently(seed):
    """Any answer's path, stops and SoCs replay exactly under the Semantics, above the reserve."""
    import planner

    q = random_query(np.random.default_rng(seed))
    net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
    bat = Battery(**q["battery"])
    ans = planner.plan(q).model_dump()
    if not ans["feasible"]:
        assert ans["reason"]
        return
    rec = recompute_answer(ans, net, bat, q["origin"], q["destination"])
    assert rec["min_soc"] >= bat.soc_min - 1e-6
    np.testing.assert_allclose(ans["energy_wh"], rec["energy_wh"], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ans["total_time_s"], rec["total_time_s"], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ans["soc_final"], rec["soc_final"], atol=1e-6)
    for stop in ans["charging_stops"]:
        assert bat.soc_min - 1e-6 <= stop["soc_arrival"] <= stop["soc_departure"]
        assert stop["soc_departure"] <= max(bat.soc_max, stop["soc_arrival"]) + 1e-6
