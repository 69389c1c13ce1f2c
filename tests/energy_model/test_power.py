"""Battery power of the vehicle (energy_model.power): exact reduction to Eq. 3.2, the planner's
edge rule, regeneration, per-sample terrain, grade."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from energy_model.grade import grade_from_elevation
from energy_model.power import (
    battery_from_electrical,
    battery_power,
    drive_force,
    electrical_power,
    terrain_force,
    unbiased_battery_power,
)
from energy_model.tractive import GRAVITY_MPS2, TractiveModel
from energy_model.vehicle import UnknownTerrainError, Vehicle, VehicleError, parse_vehicle

CAR = Vehicle(
    Km=5.4e-4,
    Kv=0.40,
    Kt={"road": 210.0},
    mass_kg=1919.0,
    drivetrain_efficiency=0.95,
    regen_efficiency=0.9,
    auxiliary_power_w=590.0,
    cruise_speed_mps=10.0,
)
ROBOT = Vehicle(
    Km=0.35, Kv=2.0, Kt={"road": 60.0}, mass_kg=50.0, drivetrain_efficiency=0.7,
    regen_efficiency=1.0,
)  # fmt: skip


@pytest.mark.parametrize("vehicle", [CAR, ROBOT], ids=["car", "robot"])
@pytest.mark.parametrize("speed", [0.0, 0.4, 1.0, 5.0, 13.9, 33.0])
def test_reduces_exactly_to_eq_3_2(vehicle, speed):
    flat = Vehicle(
        Km=vehicle.Km,
        Kv=vehicle.Kv,
        Kt=vehicle.Kt,
        mass_kg=vehicle.mass_kg,
        drivetrain_efficiency=vehicle.drivetrain_efficiency,
        regen_efficiency=vehicle.regen_efficiency,
        auxiliary_power_w=0.0,
    )
    ref = TractiveModel(vehicle.Km, vehicle.Kv, vehicle.kt()).power(speed)
    assert ref > 0
    # Exactly (bit for bit): same formula, no grade or inertia contributions.
    assert battery_power(flat, speed) == ref
    assert battery_power(flat, speed, 0.0, 0.0) == ref
    assert electrical_power(vehicle, speed) == ref
    assert battery_power(flat, speed, terrain="road") == ref
    assert battery_power(flat.model_dump(), speed) == ref  # the JSON fields, same physics
    assert flat.tractive().power(speed) == ref
    assert flat.tractive("road").power(speed) == ref


def test_scalar_equals_vector():
    v = np.array([0.0, 3.0, 12.0, 25.0])
    a = np.array([0.5, -2.0, 0.0, 1.0])
    th = np.array([0.0, 0.03, -0.05, 0.01])
    vec = battery_power(CAR, v, a, th)
    for i in range(v.size):
        assert battery_power(CAR, v[i], a[i], th[i]) == pytest.approx(vec[i], rel=1e-15)
    assert isinstance(battery_power(CAR, 3.0), float)


def test_force_terms_by_hand():
    v, a, th = 10.0, 1.2, 0.04
    m = CAR.mass_kg
    f = (
        CAR.Kv * v * v
        + CAR.kt() * np.cos(th)
        + (m * GRAVITY_MPS2 * np.sin(th) + m * a) / CAR.drivetrain_efficiency
    )
    assert_allclose(drive_force(CAR, v, a, th), f, rtol=1e-15)
    p = CAR.Km * f * f + f * v
    assert_allclose(battery_power(CAR, v, a, th), p + CAR.auxiliary_power_w, rtol=1e-15)


def test_regeneration_and_auxiliary():
    # Hard braking: the electrical power is negative; the battery gets regen_efficiency of it.
    v, a = 15.0, -3.0
    p = electrical_power(CAR, v, a)
    assert p < 0
    assert_allclose(
        battery_power(CAR, v, a), CAR.regen_efficiency * p + CAR.auxiliary_power_w, rtol=1e-14
    )
    # Standing still: the auxiliary load plus the copper loss of the rolling force.
    assert_allclose(battery_power(CAR, 0.0), CAR.auxiliary_power_w + CAR.Km * CAR.kt() ** 2)


def test_rotating_mass_factor_scales_inertia_only():
    heavy = Vehicle(**{**CAR.model_dump(), "rotating_mass_factor": 1.05})
    assert drive_force(heavy, 10.0, 0.0, 0.05) == drive_force(CAR, 10.0, 0.0, 0.05)
    extra = drive_force(heavy, 10.0, 1.0) - drive_force(CAR, 10.0, 1.0)
    assert_allclose(extra, 0.05 * CAR.mass_kg / CAR.drivetrain_efficiency, rtol=1e-12)


def test_same_as_planner_edge_rule():
    """Constant speed on a slope: the planner's per-edge energy equals this model's."""
    from planner.energy import edge_energy_wh
    from planner.network import load_network

    net = load_network(
        {
            "nodes": [
                {"id": "a", "x_m": 0.0, "y_m": 0.0, "elevation_m": 100.0},
                {"id": "b", "x_m": 800.0, "y_m": 0.0, "elevation_m": 130.0},
                {"id": "c", "x_m": 800.0, "y_m": 600.0, "elevation_m": 70.0},
            ],
            "edges": [
                {"source": "a", "target": "b", "length_m": 800.0, "terrain": "road",
                 "speed_mps": 12.0},
                {"source": "b", "target": "c", "length_m": 600.0, "terrain": "road",
                 "speed_mps": 8.0},
                {"source": "c", "target": "a", "length_m": 1000.0, "terrain": "road"},
            ],
        }
    )  # fmt: skip
    assert CAR.Kt == {"road": 210.0}
    for payload in (0.0, 400.0):
        got = edge_energy_wh(net, CAR, payload_kg=payload)
        # The vehicle's JSON fields give the same figures as the vehicle itself.
        assert_allclose(edge_energy_wh(net, CAR.model_dump(), payload_kg=payload), got, rtol=0)
        for i, (s, t) in enumerate(net.edge_keys):
            e = {("a", "b"): (800.0, 30.0, 12.0), ("b", "c"): (600.0, -60.0, 8.0),
                 ("c", "a"): (1000.0, 30.0, CAR.cruise_speed_mps)}[(s, t)]  # fmt: skip
            length, dz, v = e
            theta = np.arcsin(dz / length)
            p = battery_power(CAR, v, 0.0, theta, payload_kg=payload, terrain="road")
            assert_allclose(got[i], p * length / v / 3600.0, rtol=1e-12)


def test_vehicle_dict_round_trip_and_terrain_labels():
    """The vehicle's JSON fields give the vehicle back; Kt is looked up by terrain label."""
    again = parse_vehicle(CAR.model_dump())
    assert again == CAR
    assert parse_vehicle(json.loads(CAR.model_dump_json())) == CAR
    gravel = Vehicle(**{**CAR.model_dump(), "Kt": {"gravel": CAR.kt()}})
    assert gravel.kt("gravel") == CAR.kt() and gravel.auxiliary_power_w == CAR.auxiliary_power_w
    assert battery_power(gravel, 7.0, terrain="gravel") == battery_power(CAR, 7.0, terrain="road")
    with pytest.raises(UnknownTerrainError, match="terrain 'road'") as info:
        battery_power(gravel, 7.0, terrain="road")
    assert info.value.terrain == "road" and info.value.known == ("gravel",)


def test_per_sample_terrain_equals_one_label_at_a_time():
    two = Vehicle(**{**CAR.model_dump(), "Kt": {"road": 210.0, "gravel": 480.0}})
    v = np.array([3.0, 12.0, 8.0, 0.0, 15.0])
    a = np.array([0.5, -2.0, 0.0, 0.3, -3.0])
    th = np.array([0.0, 0.03, -0.05, 0.01, -0.02])
    labels = np.array(["road", "gravel", "gravel", "road", "gravel"])
    assert_allclose(terrain_force(two, labels), [210.0, 480.0, 480.0, 210.0, 480.0], rtol=0)
    vec = battery_power(two, v, a, th, payload_kg=250.0, terrain=labels)
    for i in range(v.size):
        one = battery_power(two, v[i], a[i], th[i], payload_kg=250.0, terrain=str(labels[i]))
        assert one == pytest.approx(vec[i], rel=1e-15)
    # On a vehicle with several terrains, the label cannot be omitted.
    with pytest.raises(UnknownTerrainError, match="several Kt terrains"):
        battery_power(two, 5.0)
    with pytest.raises(UnknownTerrainError, match="'sand'"):
        battery_power(two, v, terrain=["road", "sand", "road", "road", "road"])


def test_payload_scales_rolling_and_grade_forces():
    v, th, payload = 9.0, 0.04, 500.0
    m = CAR.mass_kg + payload
    f = (
        CAR.Kv * v * v
        + CAR.kt() * (m / CAR.mass_kg) * np.cos(th)
        + m * GRAVITY_MPS2 * np.sin(th) / CAR.drivetrain_efficiency
    )
    assert_allclose(drive_force(CAR, v, 0.0, th, payload_kg=payload), f, rtol=1e-15)
    with pytest.raises(ValueError, match="payload_kg"):
        battery_power(CAR, v, payload_kg=-1.0)


def test_battery_from_electrical_split():
    p = np.array([-1000.0, 0.0, 2500.0])
    assert_allclose(
        battery_from_electrical(CAR, p), [-900.0 + 590.0, 590.0, 2500.0 + 590.0], rtol=1e-15
    )
    assert isinstance(battery_from_electrical(CAR, -1000.0), float)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("Km", -1.0, "Km"),
        ("Kv", float("nan"), "Kv"),
        ("mass_kg", 0.0, "mass_kg"),
        ("drivetrain_efficiency", 0.0, "drivetrain_efficiency"),
        ("regen_efficiency", 2.0, "regen_efficiency"),
        ("auxiliary_power_w", -5.0, "auxiliary_power_w"),
    ],
)
def test_bad_parameters_name_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        Vehicle(**{**CAR.model_dump(), field: value})
    with pytest.raises(VehicleError, match=f"vehicle.{match}: ") as info:
        parse_vehicle({**CAR.model_dump(), field: value})
    assert info.value.field == f"vehicle.{match}"


def test_bad_inputs():
    with pytest.raises(ValueError, match="speed"):
        battery_power(CAR, [1.0, np.nan])
    with pytest.raises(ValueError, match="slope_rad"):
        battery_power(CAR, 1.0, 0.0, 2.0)
    with pytest.raises(ValueError, match="broadcast"):
        battery_power(CAR, [1.0, 2.0], [0.0, 0.0, 0.0])
    with pytest.raises(VehicleError, match="vehicle.colour: Extra inputs are not permitted"):
        parse_vehicle({**CAR.model_dump(), "colour": 1})
    with pytest.raises(VehicleError, match="vehicle.Kv: Field required"):
        parse_vehicle({"Km": 1.0})
    with pytest.raises(VehicleError, match="vehicle.Kv"):
        battery_power({**CAR.model_dump(), "Kv": -1.0}, 5.0)


def test_unbiased_power_against_monte_carlo():
    """E[P_unbiased(v + e)] = P(v) for Gaussian speed and acceleration errors."""
    rng = np.random.default_rng(3)
    flat = Vehicle(**{**CAR.model_dump(), "auxiliary_power_w": 0.0})
    v, a, th, sv, sa = 14.0, 0.6, 0.02, 1.0, 0.4
    n = 400_000
    vh = v + sv * rng.standard_normal(n)
    ah = a + sa * rng.standard_normal(n)
    truth = battery_power(flat, v, a, th)
    naive = battery_power(flat, vh, ah, th)
    unb = unbiased_battery_power(flat, vh, sv, ah, th, sigma_a=sa)
    se = np.std(unb) / np.sqrt(n)
    assert abs(np.mean(unb) - truth) < 4 * se
    assert np.mean(naive) - truth > 10 * se  # the plain estimate is biased upwards
    # Zero noise: identical to the model.
    assert_allclose(unbiased_battery_power(flat, v, 0.0, a, th), truth, rtol=1e-12)


def test_grade_from_quantised_elevation():
    """A 3 % ramp sampled as integer metres updating every 3 samples is recovered."""
    s = np.arange(0.0, 3000.0, 8.0)
    z_true = 200.0 + 0.03 * s
    z = np.round(z_true)
    z = np.repeat(z[::3], 3)[: s.size]  # held between updates
    th = grade_from_elevation(s, z, window_m=100.0)
    inner = (s > 200) & (s < 2800)
    assert_allclose(np.sin(th[inner]).mean(), 0.03, atol=2e-3)
    assert np.abs(np.sin(th[inner]) - 0.03).max() < 0.012
    # Standing still (repeated distance) and a too-short path give no grade error.
    assert np.all(grade_from_elevation(np.zeros(5), np.arange(5.0)) == 0)
    with pytest.raises(ValueError, match="non-decreasing"):
        grade_from_elevation([0.0, 2.0, 1.0], [0.0, 0.0, 0.0])


def test_grade_integrates_to_elevation_change():
    rng = np.random.default_rng(0)
    s = np.cumsum(rng.uniform(0, 15, 600))
    z = 220 + 20 * np.sin(s / 900.0)
    th = grade_from_elevation(s, z, window_m=100.0)
    dz = np.sum(np.sin(th[1:]) * np.diff(s))
    assert_allclose(dz, z[-1] - z[0], atol=1.5)


@settings(max_examples=60, deadline=None)
@given(
    v=st.floats(0, 40),
    a=st.floats(-4, 4),
    th=st.floats(-0.2, 0.2),
    aux=st.floats(0, 3000),
)
def test_auxiliary_adds_and_regen_never_creates_energy(v, a, th, aux):
    base = Vehicle(**{**CAR.model_dump(), "auxiliary_power_w": 0.0})
    with_aux = Vehicle(**{**CAR.model_dump(), "auxiliary_power_w": aux})
    p0 = battery_power(base, v, a, th)
    assert battery_power(with_aux, v, a, th) == pytest.approx(p0 + aux, abs=1e-6)
    pe = electrical_power(base, v, a, th)
    # With regen_efficiency <= 1 the battery never gets back more than the electrical power.
    assert p0 >= pe - 1e-9
