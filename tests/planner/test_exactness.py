"""Exactness of the planner: brute force over walks and the SoC-expanded flow LP.

200 seeded random small networks (up to 8 nodes, hills with regeneration, constant and curved
chargers, tight batteries, unreachable and not-enough-energy cases). The reference computes
edge energies itself from the formula of planner/energy.py (tests/planner/reference.py) and
finishes each candidate walk with the fixed-walk LP (scipy/HiGHS in this inner loop; the
library's cvxpy/Clarabel LP is checked against it in test_convex.py) or, for a curved charger,
with the exact lazy rule and a numerical integral of the charging time.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

import planner
from planner.convex import flow_lp
from planner.errors import NetworkFormatError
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
    """The seeded set covers unreachable and short-of-energy cases, charging stops, curved
    chargers, regeneration and networks of up to 8 nodes."""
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
                if math.isinf(need) or need > bat.soc_max * bat.capacity_wh * (1 + 1e-9):
                    # no start within the window would do (none above soc_max is a state)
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
                    elif (
                        obj == "energy"
                        and math.isclose(mine, ref.best.energy_wh, rel_tol=1e-6, abs_tol=1e-6 * C)
                        and rec["total_time_s"] > ref.best.total_time_s * (1 + REL) + 1e-6
                    ):
                        problem = (
                            f"energy tie broken badly: time {rec['total_time_s']} against "
                            f"{ref.best.total_time_s} for the same energy"
                        )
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


@pytest.fixture(scope="module")
def flows(cases):
    return [_flow(q, net, bat, q["objective"]) for q, net, bat, _ in cases]


def test_flow_lp_agrees_with_brute_force(cases, flows):
    """Conservative (never below the exact optimum), and within the stated gap with slack."""
    n_bounded = 0
    problems = []
    for (q, net, bat, ref), fl in zip(cases, flows, strict=True):
        obj = q["objective"]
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


def test_planner_never_worse_than_the_flow_lp(cases, flows):
    """The flow LP's route is truly feasible (conservative rounding): an exact planner finds a
    route whenever the flow LP does, at no greater cost; and the flow LP is within its stated
    gap of the planner when the planner's route has slack."""
    import planner

    problems = []
    for (q, net, bat, _ref), fl in zip(cases, flows, strict=True):
        obj = q["objective"]
        ans = planner.plan(q).model_dump()
        if fl.feasible and not ans["feasible"]:
            problems.append(("planner infeasible where the flow LP finds a route", q))
            continue
        if not ans["feasible"]:
            continue
        mine = _cost(obj, ans)
        tol = 1e-6 * max(1.0, abs(mine)) + 1e-6 * bat.capacity_wh
        if fl.feasible and mine > fl.cost + tol:
            problems.append((f"planner {mine} above the flow LP's {fl.cost}", q))
        if fl.feasible:
            rec = recompute_answer(ans, net, bat, q["origin"], q["destination"])
            K, S = len(ans["path"]) - 1, len(ans["charging_stops"])
            if (rec["min_soc"] - bat.soc_min) * bat.capacity_wh >= K * fl.level_step_wh:
                gap = fl.gap_bound(K, S, _min_power(net.chargers), obj)
                if fl.cost > mine + gap + tol:
                    problems.append((f"flow {fl.cost} above planner {mine} + gap {gap}", q))
    assert not problems, "\n".join(f"{p}: {json.dumps(q)}" for p, q in problems[:5])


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
    """Any answer's path, stops and SoCs replay exactly under the planner's semantics (the
    module docstring of planner/search.py), above the reserve."""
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


def _stress_cases(n, seed):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = random_query(rng, charger_counts=(2, 3, 3), usable_range=(0.3, 1.0))
        net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
        bat = Battery(**q["battery"])
        try:
            ref = brute_force(net, bat, q["origin"], q["destination"], q["objective"])
        except TooManyWalks:  # pragma: no cover
            continue
        out.append((q, net, bat, ref))
    return out


def test_planner_equals_brute_force_with_many_chargers_and_small_batteries():
    """Two or three chargers, usable window 0.3-1x the least route energy: charging stops,
    some routes with two, and many not-enough-energy answers (extra start energy checked)."""
    cases = _stress_cases(300, SEED + 1)
    stops = [len(r.best.stops()) for *_, r in cases if r.feasible]
    assert sum(k >= 1 for k in stops) >= 15 and sum(k >= 2 for k in stops) >= 3
    assert sum(not r.feasible and not r.unreachable for *_, r in cases) >= 100
    bad, _, _ = _planner_disagreements(cases)
    assert not bad, _describe(bad)


# The smallest disagreement the stress set once found: the battery started above soc_max at
# an origin charger. Such a start is refused now (the model caps the charge at soc_max, so it
# is not a state a plan can represent); the case stays, started at soc_max.
START_ABOVE_CAP = {
    "network": {
        "nodes": [
            {
                "id": "n0",
                "x_m": 1909.5399186061138,
                "y_m": 195.0823254154016,
                "elevation_m": 16.616103563614427,
            },
            {
                "id": "n1",
                "x_m": 1869.6523285051433,
                "y_m": 1444.1488173422013,
                "elevation_m": 15.112616253949671,
            },
            {
                "id": "n2",
                "x_m": 2056.5210100375293,
                "y_m": 1451.0064524233785,
                "elevation_m": 107.61889114080545,
            },
            {
                "id": "n3",
                "x_m": 1116.2172255627934,
                "y_m": 1666.287642802276,
                "elevation_m": 34.6496696033956,
            },
        ],
        "edges": [
            {
                "source": "n0",
                "target": "n1",
                "length_m": 1333.9925782626665,
                "terrain": "track",
                "speed_mps": 15.26787893832785,
            },
            {
                "source": "n1",
                "target": "n0",
                "length_m": 1333.9925782626665,
                "terrain": "track",
                "speed_mps": 15.26787893832785,
            },
            {
                "source": "n1",
                "target": "n2",
                "length_m": 740.0501990948462,
                "terrain": "track",
                "speed_mps": 14.371167524123292,
            },
            {
                "source": "n1",
                "target": "n3",
                "length_m": 813.3075340038106,
                "terrain": "road",
                "speed_mps": 14.896400466935052,
            },
            {
                "source": "n3",
                "target": "n1",
                "length_m": 813.3075340038106,
                "terrain": "road",
                "speed_mps": 14.896400466935052,
            },
        ],
        "chargers": [
            {"node": "n1", "power_w": 48684.77312142202},
            {"node": "n3", "power_w": 12732.002688065617},
            {"node": "n0", "power_w": 56827.03572814908},
        ],
    },
    "vehicle": {
        "Km": 0.0001855506887238975,
        "Kv": 0.39386760642178653,
        "Kt": {"road": 712.7260132617156, "track": 1235.391756320307},
        "mass_kg": 4751.506755078104,
        "drivetrain_efficiency": 0.9080456609357793,
        "regen_efficiency": 0.0,
        "auxiliary_power_w": 101.37886557922408,
        "cruise_speed_mps": 12.513097045147061,
    },
    "origin": "n0",
    "destination": "n3",
    "objective": "time",
    "payload_kg": 949.5041382661394,
    "battery": {
        "capacity_wh": 1209.7375391347605,
        "soc_initial": 0.9806531442980797,
        "soc_min": 0.09979701783389644,
        "soc_max": 0.9114347822688498,
    },
}


def test_start_above_soc_max_at_an_origin_charger_is_refused():
    q = START_ABOVE_CAP
    with pytest.raises(ValidationError) as err:
        Battery(**q["battery"])
    assert [e["loc"] for e in err.value.errors()] == [("soc_initial",)]
    assert "above soc_max" in err.value.errors()[0]["msg"]
    with pytest.raises(NetworkFormatError, match="battery.soc_initial: .* above soc_max"):
        planner.plan(q)


def test_start_at_soc_max_at_an_origin_charger():
    q = {**START_ABOVE_CAP, "battery": dict(START_ABOVE_CAP["battery"])}
    q["battery"]["soc_initial"] = q["battery"]["soc_max"]
    net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
    bat = Battery(**q["battery"])
    ref = brute_force(net, bat, q["origin"], q["destination"], q["objective"])
    assert ref.feasible and ref.best.walk == ["n0", "n1", "n3"]
    bad, _, _ = _planner_disagreements([(q, net, bat, ref)])
    assert not bad, _describe(bad)
