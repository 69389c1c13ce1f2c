"""Scenario files: schema errors name key and line; bundled scenarios run and make sense."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from numpy.testing import assert_allclose

from scenarios import (
    ScenarioError,
    check_scenario,
    compute_scenario,
    load_scenario,
    locate_key,
    run_scenario,
    soc_profile,
)

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios" / "examples"

# A small hill: A (0 m) - B (80 m) - C (160 m), 1 km links at 8 %, a charger at A.
NETWORK = {
    "nodes": [
        {"id": "A", "x_m": 0.0, "y_m": 0.0, "elevation_m": 0.0},
        {"id": "B", "x_m": 1000.0, "y_m": 0.0, "elevation_m": 80.0},
        {"id": "C", "x_m": 2000.0, "y_m": 0.0, "elevation_m": 160.0},
    ],
    "edges": [
        {"source": s, "target": t, "length_m": 1000.0, "terrain": "track", "speed_mps": 5.0}
        for s, t in (("A", "B"), ("B", "A"), ("B", "C"), ("C", "B"))
    ],
    "chargers": [{"node": "A", "power_w": 20000.0}],
}

SCENARIO = """\
name = "test hill"

[vehicle]
mass_kg = 2000.0
drivetrain_efficiency = 0.9
Km = 1e-4
Kv = 0.5
regen_efficiency = 0.6
auxiliary_power_w = 300.0

[vehicle.Kt]
track = 900.0

[battery]
capacity_wh = 10000.0
soc_initial = 0.9
soc_min = 0.1
soc_max = 0.95

[network]
file = "net.json"

[[queries]]
name = "up"
origin = "A"
destination = "C"
objective = "energy"

[[queries]]
name = "down"
origin = "C"
destination = "A"
objective = "energy"

[sweep]
soc_initial = [0.3, 0.9]

[sweep.payload_kg]
values = [0.0, 500.0, 1000.0]
queries = ["up"]
"""


def _write(tmp_path: Path, text: str, network=NETWORK) -> Path:
    (tmp_path / "net.json").write_text(json.dumps(network))
    p = tmp_path / "scenario.toml"
    p.write_text(text)
    return p


def _line_of(text: str, needle: str) -> int:
    for i, line in enumerate(text.splitlines(), start=1):
        if needle in line:
            return i
    raise AssertionError(f"{needle!r} not in text")


# ---------------------------------------------------------------------------- locator


def test_locate_key_tables_arrays_and_inline():
    text = """\
a = 1
[t]
x = 2  # comment [not a table]
s = "q = [1, 2]"
inl = { k = 3, sub = { deep = 4 } }
arr = [
  1,
  { e = 5 },
]
[t.u]
y = 6
[[q]]
n = "first"
[[q]]
n = "second"
[q.sub]
z = 7
"dotted.key".w = 8
"""
    assert locate_key(text, ("a",)) == 1
    assert locate_key(text, "t.x") == 3
    assert locate_key(text, "t.s") == 4
    assert locate_key(text, ("t", "inl", "sub", "deep")) == 5
    assert locate_key(text, ("t", "arr", 1, "e")) == 8
    assert locate_key(text, ("t", "arr", 0)) == 7
    assert locate_key(text, "t.u.y") == 11
    assert locate_key(text, ("q", 0, "n")) == 13
    assert locate_key(text, ("q", 1, "n")) == 15
    assert locate_key(text, ("q", 1, "sub", "z")) == 17
    assert locate_key(text, ("q", 1, "sub", "dotted.key", "w")) == 18
    # unknown deeper keys fall back to the longest known prefix
    assert locate_key(text, ("q", 1, "nope")) == 14
    assert locate_key(text, ("missing",)) is None


# ---------------------------------------------------------------------------- malformed files

MALFORMED = [
    pytest.param(
        ('origin = "A"\ndestination = "C"', 'origin = "A"\ndestination = = "C"'),
        "destination = =",
        None,
        "TOML syntax error",
        id="syntax-error",
    ),
    pytest.param(
        ("mass_kg = 2000.0", "mass_kg = 2000.0\nmass = 3.0"),
        "mass = 3.0",
        "vehicle.mass",
        "unknown key",
        id="unknown-key",
    ),
    pytest.param(
        ("capacity_wh = 10000.0", 'capacity_wh = "big"'),
        'capacity_wh = "big"',
        "battery.capacity_wh",
        "valid number",
        id="wrong-type",
    ),
    pytest.param(
        ("values = [0.0, 500.0, 1000.0]", "values = [0.0, -500.0, 1000.0]"),
        "values = [0.0, -500.0",
        "sweep.payload_kg",
        "values must be non-negative numbers",
        id="negative-payload",
    ),
    pytest.param(
        ('file = "net.json"', 'file = "nowhere.json"'),
        'file = "nowhere.json"',
        "network.file",
        "file not found: nowhere.json",
        id="missing-network-file",
    ),
    pytest.param(
        ('origin = "C"', 'origin = "Z"'),
        'origin = "Z"',
        "queries[1].origin",
        "unknown node 'Z'",
        id="unknown-node-second-query",
    ),
    pytest.param(
        ("soc_initial = [0.3, 0.9]", "soc_initial = [0.3, 1.5]"),
        "soc_initial = [0.3, 1.5]",
        "sweep.soc_initial",
        "values must lie in [0, 1]",
        id="soc-out-of-range",
    ),
    pytest.param(
        ('queries = ["up"]', 'queries = ["up", "sideways"]'),
        'queries = ["up", "sideways"]',
        "sweep.payload_kg.queries[1]",
        "unknown query 'sideways'",
        id="unknown-query-in-sweep",
    ),
    pytest.param(
        (
            'objective = "energy"\n\n[[queries]]\nname = "down"',
            'objective = "cheapest"\n\n[[queries]]\nname = "down"',
        ),
        'objective = "cheapest"',
        "queries[0].objective",
        "'time' or 'energy'",
        id="bad-objective",
    ),
    pytest.param(
        ("track = 900.0", "gravel = 900.0"),
        "[vehicle.Kt]",
        "vehicle.Kt",
        "no Kt for terrain(s) 'track'",
        id="terrain-missing-in-vehicle",
    ),
    pytest.param(
        ("[sweep]\n", "[sweep]\nKt = { mud = [1.0, 2.0] }\n"),
        "Kt = { mud",
        "sweep.Kt.mud",
        "terrain 'mud' has no Kt",
        id="sweep-unknown-terrain",
    ),
    pytest.param(
        ("[sweep]\n", "[sweep]\nwind_mps = [1.0]\n"),
        "wind_mps",
        "sweep.wind_mps",
        "unknown key (allowed: Kt, Kt_scale, capacity_wh",
        id="unknown-sweep-axis",
    ),
]


@pytest.mark.parametrize(("edit", "line_needle", "key", "message"), MALFORMED)
def test_malformed_scenario_names_key_and_line(tmp_path, edit, line_needle, key, message):
    old, new = edit
    assert SCENARIO.count(old) == 1
    text = SCENARIO.replace(old, new)
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    line = _line_of(text, line_needle)
    msg = str(err)
    assert msg.startswith(f"scenario.toml:{line}: "), msg
    assert err.line == line
    if key is not None:
        assert f": {key}: " in msg, msg
        assert err.key == key
    assert message in msg, msg
    assert "\n" not in msg


def test_vehicle_table_is_the_vehicle_fields():
    """``[vehicle]`` is ``file`` plus the Vehicle's own fields; ``[battery]`` the Battery's."""
    from energy_model.vehicle import Battery, Vehicle
    from scenarios.schema import BatterySection, VehicleSection

    assert set(VehicleSection.model_fields) == {"file", *Vehicle.model_fields}
    assert set(BatterySection.model_fields) == set(Battery.model_fields)


@pytest.mark.parametrize(
    ("edit", "line_needle", "key", "message"),
    [
        pytest.param(
            ("mass_kg = 2000.0", "mass_kg = 2e7"),
            "mass_kg = 2e7",
            "vehicle.mass_kg",
            "less than or equal to 1000000",
            id="mass-above-vehicle-bound",
        ),
        pytest.param(
            ("soc_max = 0.95", "soc_max = 0.05"),
            "[battery]",
            "battery",
            "soc_min must not exceed soc_max",
            id="battery-window",
        ),
        pytest.param(
            (
                "soc_initial = [0.3, 0.9]\n",
                "soc_initial = [0.3, 0.9]\ncruise_speed_mps = [5.0, 150.0]\n",
            ),
            "cruise_speed_mps = [5.0, 150.0]",
            "sweep.cruise_speed_mps",
            "value 150: vehicle.cruise_speed_mps: Input should be less than or equal to 100",
            id="sweep-value-above-vehicle-bound",
        ),
    ],
)
def test_vehicle_bounds_are_the_vehicle_s(tmp_path, edit, line_needle, key, message):
    old, new = edit
    assert SCENARIO.count(old) == 1
    text = SCENARIO.replace(old, new)
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, text))
    msg = str(info.value)
    assert msg.startswith(f"scenario.toml:{_line_of(text, line_needle)}: {key}: "), msg
    assert message in msg, msg


def test_negative_kt_is_rejected_as_the_vehicle_rejects_it(tmp_path):
    text = SCENARIO.replace("track = 900.0", "track = -900.0")
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, text))
    err = info.value
    assert err.key in ("vehicle.Kt", "vehicle.Kt.track")
    assert err.line in (_line_of(text, "[vehicle.Kt]"), _line_of(text, "track = -900.0"))
    assert "-900" in str(err)


def test_check_scenario_summary(tmp_path):
    summary = check_scenario(_write(tmp_path, SCENARIO))
    assert summary == {
        "scenario": "test hill",
        "queries": ["up", "down"],
        "axes": {"payload_kg": [0.0, 500.0, 1000.0], "soc_initial": [0.3, 0.9]},
        "combinations": 8,
    }


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(tmp_path / "absent.toml")


def test_vehicle_file_with_overrides(tmp_path):
    vehicle = {
        "mass_kg": 2000.0,
        "drivetrain_efficiency": 0.9,
        "Km": 1e-4,
        "Kv": 0.5,
        "Kt": {"track": 900.0, "mud": 2000.0},
        "battery": {"capacity_wh": 5000.0, "soc_initial": 0.5},
    }
    (tmp_path / "v.json").write_text(json.dumps(vehicle))
    start = SCENARIO.index("[vehicle]")
    end = SCENARIO.index("[battery]")
    text = (
        SCENARIO[:start]
        + '[vehicle]\nfile = "v.json"\nauxiliary_power_w = 123.0\nKt = { track = 950.0 }\n\n'
        + SCENARIO[end:]
    )
    s = load_scenario(_write(tmp_path, text))
    assert s.vehicle.auxiliary_power_w == 123.0
    assert s.vehicle.Kt == {"track": 950.0, "mud": 2000.0}
    assert s.battery.capacity_wh == 10000.0  # [battery] overrides the vehicle's


def test_combinations_are_the_product_per_query(tmp_path):
    s = load_scenario(_write(tmp_path, SCENARIO))
    # "up": 2 soc x 3 payloads; "down": 2 soc (payload sweep applies to "up" only)
    assert s.combinations == 6 + 2


# ---------------------------------------------------------------------------- running


@pytest.fixture(scope="module")
def hill_result(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hill")
    path = _write(tmp, SCENARIO)
    return run_scenario(path, out_dir=tmp / "out", progress=False)


def test_small_scenario_table_and_files(hill_result):
    res = hill_result
    assert len(res.rows) == 8
    assert {"csv", "json", "soc_along_route"} <= set(res.files)
    assert any(k.startswith("sweep_payload_kg") for k in res.files)
    for p in res.files.values():
        assert p.exists() and p.stat().st_size > 0
    with res.files["csv"].open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8
    data = json.loads(res.files["json"].read_text())
    assert data["axes"] == {"payload_kg": [0.0, 500.0, 1000.0], "soc_initial": [0.3, 0.9]}
    assert len(data["rows"]) == 8
    assert all(not k.startswith("_") for k in data["rows"][0])


def test_small_scenario_rows_equal_direct_plans(hill_result):
    """Each row is planner.plan on the same query, computed independently here."""
    from planner import load_network, plan

    net = load_network(NETWORK)
    s = hill_result.scenario
    for row in hill_result.rows:
        battery = s.battery.model_copy(update={"soc_initial": row["soc_initial"]})
        q = {
            "vehicle": s.vehicle,
            "battery": battery,
            "origin": row["origin"],
            "destination": row["destination"],
            "objective": row["objective"],
            "payload_kg": row["payload_kg"],
        }
        ans = plan(q, network=net)
        assert ans.feasible == row["feasible"]
        if ans.feasible:
            assert row["energy_wh"] == pytest.approx(ans.energy_wh)
            assert row["total_time_s"] == pytest.approx(ans.total_time_s)
            assert row["path"] == ans.path
            assert row["distance_m"] == pytest.approx(2000.0)


def test_small_scenario_physics(hill_result):
    rows = hill_result.rows
    up = {r["payload_kg"]: r for r in rows if r["query"] == "up" and r["soc_initial"] == 0.9}
    down = [r for r in rows if r["query"] == "down"]
    # uphill energy grows with payload; the potential energy alone is m g dz / eta
    energies = [up[p]["energy_wh"] for p in sorted(up)]
    assert all(b > a for a, b in zip(energies, energies[1:], strict=False))
    dz, g, eta = 160.0, 9.80665, 0.9
    slope = (energies[-1] - energies[0]) / 1000.0  # Wh per kg of payload
    potential = g * dz / eta / 3600.0  # Wh/kg
    assert slope > potential  # plus the rolling term that scales with mass
    # downhill: regeneration makes it a net gain (8 % grade force exceeds rolling)
    for r in down:
        assert r["feasible"]
        assert r["energy_wh"] < energies[0]
    assert min(r["energy_wh"] for r in down) < 0


def test_soc_profile_replays_the_answer(hill_result):
    from planner import load_network, plan

    net = load_network(NETWORK)
    s = hill_result.scenario
    battery = s.battery.model_copy(update={"soc_initial": 0.3})
    q = {
        "vehicle": s.vehicle,
        "battery": battery,
        "origin": "A",
        "destination": "C",
        "objective": "energy",
        "payload_kg": 1000.0,
    }
    ans = plan(q, network=net)
    assert ans.feasible and [c.node for c in ans.charging_stops] == ["A"]
    prof = soc_profile(net, s.vehicle, battery, 1000.0, ans)
    assert_allclose(prof["soc_final"], ans.soc_final, rtol=1e-12)
    assert_allclose(prof["energy_wh"], ans.energy_wh, rtol=1e-12)
    assert min(prof["soc"]) >= battery.soc_min - 1e-9
    assert prof["distance_km"][-1] == pytest.approx(2.0)
    # the first edge's SoC drop against the tractive model written out by hand (Eq. 3.2 with
    # grade and payload): A -> B, 1 km at 8 %, 5 m/s, 3 t
    v, m, m0, L, dz = 5.0, 3000.0, 2000.0, 1000.0, 80.0
    sin = dz / L
    kt = 900.0 * (m / m0) * math.sqrt(1 - sin**2) + m * 9.80665 * sin / 0.9
    f = 0.5 * v**2 + kt
    p_w = 1e-4 * f**2 + f * v + 300.0
    e_wh = p_w * (L / v) / 3600.0
    # points: start, after charging at A, after A -> B
    soc = prof["soc"]
    assert (soc[1] - soc[2]) * battery.capacity_wh == pytest.approx(e_wh, rel=1e-9)


def _assert_replay_equals_answers(result):
    """The replayed SoC at the destination and energy of every feasible row are the planner's."""
    n = 0
    for r in result.rows:
        if not r["feasible"] or len(r["path"]) < 2:
            continue
        network = result.networks[r["_network_key"]]
        prof = soc_profile(network, r["_vehicle"], r["_battery"], r["payload_kg"], r["_answer"])
        assert_allclose(prof["soc"][-1], r["soc_final"], rtol=1e-12, atol=1e-12)
        assert_allclose(prof["soc_final"], r["soc_final"], rtol=1e-12, atol=1e-12)
        assert_allclose(prof["energy_wh"], r["energy_wh"], rtol=1e-12, atol=1e-9)
        assert_allclose(prof["distance_km"][-1] * 1000.0, r["distance_m"], rtol=1e-12)
        assert len(prof["soc"]) == len(r["path"]) + r["n_charging_stops"]
        n += 1
    return n


def test_replayed_soc_equals_the_planner_answer(hill_result):
    assert _assert_replay_equals_answers(hill_result) == 8


def test_replay_places_a_stop_at_the_matching_visit():
    """A walk through the charger twice, charging on the second visit: the stop goes there,
    also when both visits arrive within 2 % SoC of each other."""
    from energy_model.vehicle import Battery, Vehicle
    from planner import Answer, ChargingStop, charger_table, load_network, simulate_walk
    from planner.energy import edge_energy_wh, edge_time_s
    from scenarios.replay import walk_edges

    net = load_network(NETWORK)
    vehicle = Vehicle(
        Km=1e-4,
        Kv=0.5,
        Kt={"track": 900.0},
        mass_kg=2000.0,
        drivetrain_efficiency=0.9,
        regen_efficiency=0.6,
    )
    battery = Battery(capacity_wh=100000.0, soc_initial=0.5, soc_min=0.1, soc_max=0.95)
    path = ["A", "B", "A", "B", "C"]
    edges = walk_edges(net, path)
    e, tau = edge_energy_wh(net, vehicle), edge_time_s(net, vehicle)
    chargers = charger_table(net, battery.capacity_wh)
    C = battery.capacity_wh
    sim = simulate_walk(net, e, tau, chargers, battery, edges, {2: 0.9 * C})
    ((pos, _node, arrival, departure, duration),) = sim["stops"]
    assert pos == 2 and abs(arrival / C - battery.soc_initial) < 0.02
    answer = Answer(
        feasible=True,
        path=path,
        charging_stops=[
            ChargingStop(
                node="A",
                energy_wh=departure - arrival,
                duration_s=duration,
                soc_arrival=arrival / C,
                soc_departure=departure / C,
            )
        ],
        energy_wh=sim["energy_wh"],
        soc_final=sim["s_end"] / C,
    )
    prof = soc_profile(net, vehicle, battery, 0.0, answer)
    assert_allclose(prof["soc_final"], answer.soc_final, rtol=1e-12)
    assert_allclose(prof["energy_wh"], answer.energy_wh, rtol=1e-12)
    # start, A -> B, B -> A, charge at A, A -> B, B -> C
    assert_allclose(prof["distance_km"], [0.0, 1.0, 2.0, 2.0, 3.0, 4.0])
    assert_allclose(prof["soc"][3], 0.9)
    assert prof["soc"][1] < battery.soc_initial


# ---------------------------------------------------------------------------- bundled scenarios


@pytest.fixture(scope="module")
def mine(tmp_path_factory):
    return run_scenario(SCENARIOS / "mine_haul.toml", tmp_path_factory.mktemp("mine"), False)


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    return run_scenario(SCENARIOS / "farm.toml", tmp_path_factory.mktemp("farm"), False)


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    return run_scenario(SCENARIOS / "benchmark_grid.toml", tmp_path_factory.mktemp("grid"), False)


def _files_ok(result, n_rows):
    assert len(result.rows) == n_rows
    assert result.files["csv"].exists() and result.files["json"].exists()
    pngs = [p for p in result.files.values() if p.suffix == ".png"]
    assert len(pngs) >= 2
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for r in result.rows:
        for k in ("energy_wh", "total_time_s", "soc_final"):
            if r["feasible"]:
                assert math.isfinite(r[k])


def test_mine_scenario(mine):
    _files_ok(mine, 33)
    rows = mine.rows
    for q in ("haul_ore", "haul_waste"):
        full = sorted(
            (r for r in rows if r["query"] == q and r["soc_initial"] == 0.9),
            key=lambda r: r["payload_kg"],
        )
        assert all(r["feasible"] for r in full)
        e = [r["energy_wh"] for r in full]
        assert all(b > a for a, b in zip(e, e[1:], strict=False)), e  # loaded uphill costs more
        # 60 t up 150-190 m: at least the potential energy over the drivetrain efficiency
        m = 45000.0 + 60000.0
        assert e[-1] > m * 9.80665 * 150.0 / 0.88 / 3600.0
    ret = [r for r in rows if r["query"] == "return_empty"]
    assert all(r["feasible"] for r in ret)
    haul_empty = next(
        r
        for r in rows
        if r["query"] == "haul_ore" and r["payload_kg"] == 0.0 and r["soc_initial"] == 0.9
    )
    # downhill empty regenerates: far cheaper than the same truck empty uphill
    assert all(r["energy_wh"] < 0.5 * haul_empty["energy_wh"] for r in ret)
    # at 25 % SoC (reserve 20 %) the loaded haul must charge at the pit, at 90 % never
    low = [
        r
        for r in rows
        if r["query"] == "haul_ore" and r["soc_initial"] == 0.25 and r["payload_kg"] == 60000.0
    ]
    assert low[0]["feasible"] and low[0]["charging_nodes"] == ["pit"]
    assert all(r["n_charging_stops"] == 0 for r in rows if r["soc_initial"] == 0.9)


def test_farm_scenario(farm):
    _files_ok(farm, 6 * 4 * 2 + 6)
    rows = farm.rows
    # feasibility is monotone in the initial SoC for every query and payload
    for q in ("feed_run", "home_to_far", "home_empty"):
        for p in {r["payload_kg"] for r in rows if r["query"] == q}:
            rs = sorted(
                (r for r in rows if r["query"] == q and r["payload_kg"] == p),
                key=lambda r: r["soc_initial"],
            )
            feas = [r["feasible"] for r in rs]
            assert feas == sorted(feas), (q, p, feas)
    # from the far paddock at the reserve the tractor cannot move; a bit above it, it
    # detours to the shed charger
    far = {(r["soc_initial"], r["payload_kg"]): r for r in rows if r["query"] == "home_to_far"}
    assert not far[(0.1, 0.0)]["feasible"]
    assert far[(0.5, 1500.0)]["feasible"] and far[(0.5, 1500.0)]["n_charging_stops"] == 0
    detours = [r for r in far.values() if r["feasible"] and r["n_charging_stops"]]
    assert detours and all(r["charging_nodes"] == ["shed"] for r in detours)
    feed = sorted(
        (r for r in rows if r["query"] == "feed_run" and r["soc_initial"] == 0.5),
        key=lambda r: r["payload_kg"],
    )
    e = [r["energy_wh"] for r in feed]
    assert all(b > a for a, b in zip(e, e[1:], strict=False)), e


@pytest.mark.parametrize("name", ["mine", "farm", "grid"])
def test_bundled_replays_equal_the_planner_answers(request, name):
    result = request.getfixturevalue(name)
    assert _assert_replay_equals_answers(result) > 0
    assert any(r["n_charging_stops"] for r in result.rows if r["feasible"])


def test_grid_scenario(grid):
    _files_ok(grid, 5 * 3 * 10)
    rows = grid.rows
    # feasibility is monotone in battery capacity for each query and charger power
    for q in {r["query"] for r in rows}:
        for k in (0.5, 1.0, 2.0):
            rs = sorted(
                (r for r in rows if r["query"] == q and r["charger_power_scale"] == k),
                key=lambda r: r["capacity_wh"],
            )
            feas = [r["feasible"] for r in rs]
            assert feas == sorted(feas), (q, k, feas)
            # more capacity never makes a time-optimal trip slower
            t = [r["total_time_s"] for r in rs if r["feasible"]]
            assert all(b <= a * (1 + 1e-9) for a, b in zip(t, t[1:], strict=False)), (q, k, t)
    small = [r for r in rows if r["capacity_wh"] == 1000.0]
    big = [r for r in rows if r["capacity_wh"] == 10000.0]
    assert sum(r["feasible"] for r in small) < sum(r["feasible"] for r in big)
    # faster chargers never make a trip slower
    for q in {r["query"] for r in rows}:
        for c in (1000.0, 2000.0, 3000.0, 5000.0, 10000.0):
            t = {
                r["charger_power_scale"]: r
                for r in rows
                if r["query"] == q and r["capacity_wh"] == c
            }
            if t[0.5]["feasible"]:
                assert t[2.0]["total_time_s"] <= t[0.5]["total_time_s"] * (1 + 1e-9)


def test_scenario_network_rebuilt_only_per_network_value(tmp_path):
    s = load_scenario(SCENARIOS / "benchmark_grid.toml")
    s.queries = s.queries[:2]
    res = compute_scenario(s, progress=False)
    assert len(res.networks) == 3  # one per charger power scale, none per capacity


class _Tty:
    def __init__(self, tty: bool):
        self.tty = tty
        self.text = ""

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


@pytest.mark.parametrize(
    ("tty", "progress", "shown"), [(True, True, True), (False, True, False), (True, False, False)]
)
def test_progress_bar_on_terminals_only(tmp_path, monkeypatch, tty, progress, shown):
    s = load_scenario(_write(tmp_path, SCENARIO))
    err = _Tty(tty)
    monkeypatch.setattr("sys.stderr", err)
    res = compute_scenario(s, progress=progress)
    assert len(res.rows) == 8
    assert ("/8 " in err.text) is shown


def test_vehicle_and_network_axes(tmp_path):
    """Kt, speed and charger axes change what they should, and only the network axes rebuild."""
    text = SCENARIO.replace(
        "[sweep]\nsoc_initial = [0.3, 0.9]\n",
        "[sweep]\nsoc_initial = [0.3]\nKt_scale = [1.0, 2.0]\nspeed_scale = [1.0, 2.0]\n"
        "charger_power_w = [10000.0, 40000.0]\nKt = { track = [900.0, 1800.0] }\n",
    )
    s = load_scenario(_write(tmp_path, text))
    res = compute_scenario(s, progress=False)
    assert len(res.networks) == 4  # speed x charger power
    rows = [r for r in res.rows if r["query"] == "up" and r["payload_kg"] == 1000.0]
    assert len(rows) == 16

    def pick(**kw):
        (r,) = [r for r in rows if all(r[k] == v for k, v in kw.items())]
        return r

    base = dict(Kt_scale=1.0, speed_scale=1.0, charger_power_w=10000.0)
    ref = pick(**base, **{"Kt.track": 900.0})
    assert ref["feasible"] and ref["charging_nodes"] == ["A"]
    # Kt.track = 1800 N and Kt_scale = 2 on Kt.track = 900 N are the same vehicle
    a = pick(**dict(base, Kt_scale=2.0), **{"Kt.track": 900.0})
    b = pick(**base, **{"Kt.track": 1800.0})
    assert a["energy_wh"] == pytest.approx(b["energy_wh"])
    assert a["energy_wh"] > ref["energy_wh"]
    # every edge has a speed: doubling them halves the drive time
    fast = pick(**dict(base, speed_scale=2.0), **{"Kt.track": 900.0})
    assert fast["drive_time_s"] == pytest.approx(ref["drive_time_s"] / 2)
    # a charger four times as strong charges the same energy in a quarter of the time
    strong = pick(**dict(base, charger_power_w=40000.0), **{"Kt.track": 900.0})
    assert strong["charged_wh"] == pytest.approx(ref["charged_wh"])
    assert strong["charge_time_s"] == pytest.approx(ref["charge_time_s"] / 4)
