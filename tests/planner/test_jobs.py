"""Multi-stop jobs (``via``, ``dwell_s``): one search over the whole job against brute force.

The brute force concatenates, leg by leg, the candidate walks of ``tests/planner/reference.py``
(simple pieces between charging events, up to ``k_max`` events per leg) and finishes every
concatenated walk with the exact fixed-walk LP: charging is chosen over the whole job, not leg
by leg. Auxiliary power is 0 in these cases, so a dwell only adds its time.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from pydantic import ValidationError

import planner
from planner.errors import NetworkFormatError, UnknownNode
from planner.models import Battery

from .reference import (
    TooManyWalks,
    candidate_walks,
    evaluate_walk,
    random_query,
    recompute_answer,
    ref_network,
    unit_vehicle,
    walk_feasible,
)


def job_brute_force(net, battery, stops, objective, k_max=2, max_walks=20_000):
    """Best job walk through ``stops`` (origin, via..., destination) over concatenated legs."""
    legs = []
    for a, b in itertools.pairwise(stops):
        if a == b:
            legs.append([(a,)])
            continue
        walks, _ = candidate_walks(net, a, b, k_max=k_max, max_walks=max_walks)
        if not walks:
            return None
        legs.append(sorted(walks))
    if math.prod(len(w) for w in legs) > max_walks:
        raise TooManyWalks("job too large")
    best = None
    for combo in itertools.product(*legs):
        w = list(combo[0])
        for p in combo[1:]:
            w += list(p[1:])
        if len(w) < 2 or not walk_feasible(w, net, battery):
            continue
        r = evaluate_walk(w, net, battery, objective)
        if not r.feasible:
            continue
        cost = r.total_time_s if objective == "time" else r.energy_wh
        if best is None or cost < best[0] - 1e-12 * abs(cost):
            best = (cost, r)
    return best


def job_case(seed):
    rng = np.random.default_rng(seed)
    for _ in range(200):
        q = random_query(rng, charger_counts=(1, 2, 2, 3), p_curved=0.0)
        q["vehicle"]["auxiliary_power_w"] = 0.0
        nodes = [n["id"] for n in q["network"]["nodes"]]
        if len(nodes) < 4:
            continue
        via = [str(v) for v in rng.choice(nodes, size=int(rng.integers(1, 3)), replace=True)]
        q["via"] = via
        q["dwell_s"] = [float(rng.uniform(0, 300)) for _ in via]
        net = ref_network(q["network"], q["vehicle"], q["payload_kg"])
        bat = Battery(**q["battery"])
        stops = [q["origin"], *via, q["destination"]]
        try:
            ref = job_brute_force(net, bat, stops, q["objective"])
        except TooManyWalks:
            continue
        return q, net, bat, stops, ref
    raise RuntimeError("no small job case")


def is_subsequence(sub, seq):
    it = iter(seq)
    return all(any(x == y for y in it) for x in sub)


@pytest.mark.parametrize("seed", range(40))
def test_job_equals_brute_force(seed):
    q, net, bat, stops, ref = job_case(1000 + seed)
    ans = planner.plan(q)
    if ref is None:
        assert not ans.feasible, f"brute force finds no job walk, the planner does: {ans}"
        assert ans.reason
        return
    assert ans.feasible, f"brute force finds {ref[0]} but the planner says {ans.reason}"
    d = ans.model_dump()
    # the path visits the stops in order; the legs join up to the path
    distinct = [s for i, s in enumerate(stops) if i == 0 or s != stops[i - 1]]
    assert is_subsequence(distinct, d["path"])
    assert len(d["legs"]) == len(stops) - 1
    assert [leg["origin"] for leg in d["legs"]] == stops[:-1]
    assert [leg["destination"] for leg in d["legs"]] == stops[1:]
    joined = [d["legs"][0]["path"][0]]
    for leg in d["legs"]:
        joined += leg["path"][1:]
    assert joined == d["path"]
    # an independent replay of the path and stops: never below the reserve
    rec = recompute_answer(d, net, bat, q["origin"], q["destination"])
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    dwell = sum(q["dwell_s"])
    assert_allclose(d["dwell_time_s"], dwell, rtol=1e-12)
    assert_allclose(d["total_time_s"], rec["total_time_s"] + dwell, rtol=1e-9, atol=1e-6)
    assert_allclose(d["energy_wh"], rec["energy_wh"], rtol=1e-9, atol=1e-6)
    assert_allclose(
        sum(leg["energy_wh"] for leg in d["legs"]), d["energy_wh"], rtol=1e-9, atol=1e-6
    )
    # the optimum of the whole job
    if q["objective"] == "time":
        assert_allclose(d["total_time_s"], ref[0] + dwell, rtol=1e-6)
    else:
        assert_allclose(d["energy_wh"], ref[0], rtol=1e-6, atol=1e-6 * bat.capacity_wh)


def line_job():
    net = {
        "nodes": [{"id": c, "x_m": 1000.0 * i, "y_m": 0.0} for i, c in enumerate("abcd")],
        "edges": [
            {"source": u, "target": v, "terrain": "t"}
            for u, v in ["ab", "ba", "bc", "cb", "cd", "dc"]
        ],
        "chargers": [{"node": "b", "power_w": 50_000.0}],
    }
    vehicle = unit_vehicle(auxiliary_power_w=1000.0)
    battery = {"capacity_wh": 5000.0, "soc_initial": 0.5, "soc_min": 0.1, "soc_max": 1.0}
    return {
        "network": net,
        "vehicle": vehicle,
        "battery": battery,
        "origin": "a",
        "destination": "a",
        "via": ["d", "c"],
        "dwell_s": [60.0, 30.0],
    }


def test_haul_cycle_by_hand():
    """a -> d -> c -> a on a line, a charger at b: each 1 km edge draws 36 kW * 100 s plus
    1 kW auxiliaries = 1027.8 Wh; the dwells draw 1 kW * 60 s and 1 kW * 30 s."""
    ans = planner.plan(line_job()).model_dump()
    edge = (36_000.0 + 1000.0) * 100.0 / 3600.0
    assert ans["feasible"] and ans["path"] == list("abcdcba")
    assert [(leg["origin"], leg["destination"]) for leg in ans["legs"]] == [
        ("a", "d"),
        ("d", "c"),
        ("c", "a"),
    ]
    dwell_wh = [1000.0 * 60.0 / 3600.0, 1000.0 * 30.0 / 3600.0, 0.0]
    assert_allclose(
        [leg["energy_wh"] for leg in ans["legs"]],
        [3 * edge + dwell_wh[0], edge + dwell_wh[1], 2 * edge],
        rtol=1e-12,
    )
    assert_allclose(ans["energy_wh"], 6 * edge + sum(dwell_wh), rtol=1e-12)
    assert_allclose(ans["drive_time_s"], 600.0, rtol=1e-12)
    assert_allclose(ans["dwell_time_s"], 90.0, rtol=1e-12)
    # all charging at the one 50 kW charger, just enough to end at the reserve
    charged = sum(s["energy_wh"] for s in ans["charging_stops"])
    assert_allclose(ans["soc_final"], 0.1, atol=1e-8)
    assert_allclose(charged, 6 * edge + sum(dwell_wh) - 0.4 * 5000.0, rtol=1e-8)
    assert_allclose(ans["charge_time_s"], charged * 3600.0 / 50_000.0, rtol=1e-8)
    assert_allclose(
        ans["total_time_s"], ans["drive_time_s"] + ans["charge_time_s"] + 90.0, rtol=1e-12
    )


def test_job_without_via_equals_the_plain_query():
    q = line_job()
    q["destination"] = "d"
    plain = {k: v for k, v in q.items() if k not in ("via", "dwell_s")}
    a = planner.plan(plain).model_dump()
    q["via"], q["dwell_s"] = ["c"], [0.0]
    b = planner.plan(q).model_dump()
    assert a["path"] == b["path"] and a["legs"] == []
    assert_allclose(b["total_time_s"], a["total_time_s"], rtol=1e-12)
    assert_allclose(b["energy_wh"], a["energy_wh"], rtol=1e-12)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"via": ["d", "zz"]}, "via[1]"),
        ({"dwell_s": [1.0]}, "dwell_s"),
        ({"dwell_s": [1.0, -2.0]}, "dwell_s[1]"),
        ({"via": [""], "dwell_s": None}, "via"),
    ],
)
def test_bad_via_is_named(change, field):
    q = {**line_job(), **change}
    with pytest.raises((NetworkFormatError, UnknownNode)) as err:
        planner.plan(q)
    assert field in str(err.value)


def test_infeasible_job_is_an_answer():
    q = line_job()
    q["network"]["chargers"] = []
    q["battery"] = {"capacity_wh": 20_000.0, "soc_initial": 0.3, "soc_min": 0.1, "soc_max": 1.0}
    ans = planner.plan(q)
    assert not ans.feasible and ans.unreachable is False
    assert "job a -> d -> c -> a" in ans.reason and "#" not in ans.reason
    edge = (36_000.0 + 1000.0) * 100.0 / 3600.0
    need = 6 * edge + 1000.0 * 90.0 / 3600.0
    assert_allclose(ans.extra_start_energy_wh, need - 0.2 * 20_000.0, rtol=1e-9)


def test_a_job_starting_above_soc_max_is_refused():
    """A start above soc_max is not a state the plan can represent (the state of charge is
    capped at soc_max after every edge, so the charge dropped at the cap would be reported as
    energy drawn): the query is refused, naming battery.soc_initial, with or without via."""
    q = line_job()
    q["destination"] = "d"
    q["battery"] = {"capacity_wh": 5000.0, "soc_initial": 0.95, "soc_min": 0.1, "soc_max": 0.8}
    q["via"], q["dwell_s"] = ["a"], [360.0]
    for query in (q, {k: v for k, v in q.items() if k not in ("via", "dwell_s")}):
        with pytest.raises(NetworkFormatError) as err:
            planner.plan(query)
        assert err.value.field == "battery.soc_initial"
        assert "soc_initial 0.95 is above soc_max 0.8" in str(err.value)
        assert "give soc_max >= soc_initial" in str(err.value)
    with pytest.raises(ValidationError) as err:
        Battery(**q["battery"])
    assert [e["loc"] for e in err.value.errors()] == [("soc_initial",)]


def test_standing_at_the_origin_at_soc_max_keeps_the_charge():
    """Starting at soc_max, a dwell at the origin draws the auxiliaries only (standing never
    meets the charging cap): the same answer as the start SoC less that energy."""
    q = line_job()
    q["destination"] = "d"
    q["battery"] = {"capacity_wh": 5000.0, "soc_initial": 0.8, "soc_min": 0.1, "soc_max": 0.8}
    q["via"], q["dwell_s"] = ["a"], [360.0]
    job = planner.plan(q).model_dump()
    lost = 1000.0 * 360.0 / 3600.0
    plain = {k: v for k, v in q.items() if k not in ("via", "dwell_s")}
    plain["battery"] = {**q["battery"], "soc_initial": 0.8 - lost / 5000.0}
    ref = planner.plan(plain).model_dump()
    assert job["path"] == ref["path"]
    assert_allclose(job["energy_wh"], ref["energy_wh"] + lost, rtol=1e-12)
    assert_allclose(job["total_time_s"], ref["total_time_s"] + 360.0, rtol=1e-12)
    assert_allclose(job["legs"][0]["energy_wh"], lost, rtol=1e-12)
    assert_allclose(job["soc_final"], ref["soc_final"], rtol=1e-12)


def test_job_through_the_scenario_file_and_the_command_line(tmp_path, capsys):
    """The same job from a scenario file and from ``evplan route`` as from ``planner.plan``."""
    import json

    from api.cli import main
    from scenarios import compute_scenario, load_scenario

    q = line_job()
    direct = planner.plan(q).model_dump()
    (tmp_path / "net.json").write_text(json.dumps(q["network"]))
    veh = q["vehicle"]
    bat = q["battery"]
    text = "\n".join(
        [
            'name = "haul cycle"',
            "[vehicle]",
            *(f"{k} = {v!r}" for k, v in veh.items() if k != "Kt"),
            "Kt = { t = 3600.0 }",
            "[battery]",
            *(f"{k} = {v!r}" for k, v in bat.items()),
            "[network]",
            'file = "net.json"',
            "[[queries]]",
            'name = "cycle"',
            'origin = "a"',
            'destination = "a"',
            'via = ["d", "c"]',
            "dwell_s = [60.0, 30.0]",
        ]
    )
    path = tmp_path / "job.toml"
    path.write_text(text + "\n")
    seen = []

    def capture(query, network=None):
        ans = planner.plan(query, network=network)
        seen.append(ans.model_dump())
        return ans

    compute_scenario(load_scenario(path), progress=False, plan_fn=capture)
    assert len(seen) == 1
    assert seen[0]["legs"] == direct["legs"] and seen[0]["path"] == direct["path"]
    qfile = tmp_path / "q.json"
    qfile.write_text(json.dumps({**q, "network": "net.json"}))
    assert main(["route", str(qfile), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["legs"] == direct["legs"]
    assert_allclose(out["total_time_s"], direct["total_time_s"], rtol=1e-12)
    assert main(["route", str(qfile)]) == 0
    text_out = capsys.readouterr().out
    assert "a -> d -> c -> a" in text_out and "Leg d -> c" in text_out


def _haul_cycle_case(seed):
    """Out and back on a flat corridor with curved chargers (n0 -> n3 -> n0), its network and
    battery, and the concatenated leg walks of the brute force."""
    from .test_curved_exact import curved_line_case

    rng = np.random.default_rng(100 + seed)
    q, _ = curved_line_case(rng, n_nodes=4)
    present = {(e["source"], e["target"]) for e in q["network"]["edges"]}
    for e in list(q["network"]["edges"]):
        if (e["target"], e["source"]) not in present:
            q["network"]["edges"].append({**e, "source": e["target"], "target": e["source"]})
            present.add((e["target"], e["source"]))
    q.update(destination="n0", via=["n3"], dwell_s=[0.0])
    net = ref_network(q["network"], q["vehicle"])
    bat = Battery(**q["battery"])
    legs = [
        sorted(candidate_walks(net, a, b, k_max=2, max_walks=5000)[0])
        for a, b in (("n0", "n3"), ("n3", "n0"))
    ]
    walks = [[*w1, *w2[1:]] for w1, w2 in itertools.product(*legs)]
    return q, net, bat, walks


@pytest.mark.parametrize("seed", [0, 1, 3, 5])
def test_haul_cycle_with_curved_chargers_equals_brute_force(seed):
    """Out and back on a flat corridor with curved chargers (n0 -> n3 -> n0): the whole cycle's
    charging is optimised at once, equal to the brute force over concatenated leg walks with
    the independent fixed-walk optimum of tests/planner/test_curved_exact.py."""
    from .test_curved_exact import walk_grid, walk_polish

    q, net, bat, walks = _haul_cycle_case(seed)
    best = math.inf
    for w in walks:
        if walk_feasible(w, net, bat):
            t, y = walk_grid(w, net, bat)
            if t < math.inf:
                best = min(best, walk_polish(w, net, bat, y) if y else t)
    ans = planner.plan(q)
    if best == math.inf:
        assert not ans.feasible
        return
    assert ans.feasible and "exact" in ans.reason
    assert ans.path[0] == "n0" and "n3" in ans.path and ans.path[-1] == "n0"
    rec = recompute_answer(ans.model_dump(), net, bat, "n0", "n0")
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    assert ans.total_time_s <= best * (1 + 1e-9) + 1e-6
    assert ans.total_time_s >= best * (1 - 1e-4)


@pytest.mark.parametrize("seed", [0, 1, 3, 4, 5, 6, 9])  # 1 infeasible, the others 1-4 stops
def test_haul_cycle_least_energy_with_curved_chargers_equals_brute_force(seed):
    """The energy objective on the same haul cycles: the least energy over the concatenated
    leg walks (flat: a walk's energy is the sum of its edges'), then the least time over the
    walks of that energy, each charged by the independent fixed-walk optimum."""
    from .test_energy_curved_split import walk_energy, walk_least_time

    q, net, bat, walks = _haul_cycle_case(seed)
    q["objective"] = "energy"
    feasible = [w for w in walks if walk_feasible(w, net, bat)]
    ans = planner.plan(q)
    if not feasible:
        assert not ans.feasible
        return
    e_best = min(walk_energy(w, net) for w in feasible)
    tied = [w for w in feasible if walk_energy(w, net) <= e_best * (1 + 1e-9)]
    t_best = min(walk_least_time(w, net, bat) for w in tied)
    assert ans.feasible and "exact" in ans.reason, ans.reason
    assert ans.path[0] == "n0" and "n3" in ans.path and ans.path[-1] == "n0"
    rec = recompute_answer(ans.model_dump(), net, bat, "n0", "n0")
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    assert_allclose(ans.energy_wh, e_best, rtol=1e-9)
    assert ans.total_time_s <= t_best * (1 + 1e-9) + 1e-6, (ans.total_time_s, t_best)
    assert ans.total_time_s >= t_best * (1 - 1e-4)


def test_job_over_http():
    """POST /v1/routes with via and dwell_s answers the legs of planner.plan; a dwell_s of the
    wrong length is a 422 naming it."""
    from fastapi.testclient import TestClient

    from api.app import create_app

    q = line_job()
    direct = planner.plan(q).model_dump()
    with TestClient(create_app(None)) as client:
        r = client.post("/v1/routes", json=q)
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["path"] == direct["path"]
        assert [leg["destination"] for leg in body["legs"]] == ["d", "c", "a"]
        assert_allclose(body["total_time_s"], direct["total_time_s"], rtol=1e-12)
        assert_allclose(body["dwell_time_s"], 90.0, rtol=1e-12)
        bad = client.post("/v1/routes", json={**q, "dwell_s": [1.0]})
        assert bad.status_code == 422
        assert "dwell_s" in bad.text
        unknown = client.post("/v1/routes", json={**q, "via": ["d", "zz"]})
        assert unknown.status_code == 422
        assert "via[1]" in unknown.text
