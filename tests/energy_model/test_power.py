"""Extended vehicle model: exact reduction to Eq. 3.2, planner rule, regeneration, grade."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from energy_model.extended import (
    VehicleModel,
    battery_power,
    drive_force,
    electrical_power,
    grade_from_elevation,
    to_planner_vehicle,
    unbiased_battery_power,
)
from energy_model.tractive import GRAVITY_MPS2, TractiveModel

CAR = VehicleModel(
    Km=5.4e-4,
    Kv=0.40,
    Kt=210.0,
    mass_kg=1919.0,
    drivetrain_efficiency=0.95,
    regen_efficiency=0.9,
    auxiliary_power_w=590.0,
)
ROBOT = VehicleModel(Km=0.35, Kv=2.0, Kt=60.0, mass_kg=50.0, drivetrain_efficiency=0.7)


@pytest.mark.parametrize("vehicle", [CAR, ROBOT], ids=["car", "robot"])
@pytest.mark.parametrize("speed", [0.0, 0.4, 1.0, 5.0, 13.9, 33.0])
def test_reduces_exactly_to_eq_3_2(vehicle, speed):
    flat = VehicleModel(
        Km=vehicle.Km,
        Kv=vehicle.Kv,
        Kt=vehicle.Kt,
        mass_kg=vehicle.mass_kg,
        drivetrain_efficiency=vehicle.drivetrain_efficiency,
        regen_efficiency=vehicle.regen_efficiency,
        auxiliary_power_w=0.0,
    )
    ref = TractiveModel(vehicle.Km, vehicle.Kv, vehicle.Kt).power(speed)
    assert ref > 0
    # Exactly (bit for bit): same formula, no grade or inertia contributions.
    assert battery_power(flat, speed) == ref
    assert battery_power(flat, speed, 0.0, 0.0) == ref
    assert electrical_power(vehicle, speed) == ref
    assert flat.tractive().power(speed) == ref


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
        + CAR.Kt * np.cos(th)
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
    assert_allclose(battery_power(CAR, 0.0), CAR.auxiliary_power_w + CAR.Km * CAR.Kt**2)


def test_rotating_mass_factor_scales_inertia_only():
    heavy = VehicleModel(**{**CAR.to_dict(), "rotating_mass_factor": 1.05})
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
    planner_vehicle = to_planner_vehicle(CAR, terrain="road")
    assert planner_vehicle["Kt"] == {"road": CAR.Kt}
    for payload in (0.0, 400.0):
        got = edge_energy_wh(net, planner_vehicle, payload_kg=payload)
        for i, (s, t) in enumerate(net.edge_keys):
            e = {("a", "b"): (800.0, 30.0, 12.0), ("b", "c"): (600.0, -60.0, 8.0),
                 ("c", "a"): (1000.0, 30.0, CAR.cruise_speed_mps)}[(s, t)]  # fmt: skip
            length, dz, v = e
            theta = np.arcsin(dz / length)
            p = battery_power(CAR, v, 0.0, theta, payload_kg=payload)
            assert_allclose(got[i], p * length / v / 3600.0, rtol=1e-12)


def test_vehicle_dict_round_trip_and_planner_form():
    again = VehicleModel.from_dict(CAR.to_dict())
    assert again == CAR
    pv = to_planner_vehicle(CAR, terrain="gravel")
    back = VehicleModel.from_dict(pv, terrain="gravel")
    assert back.Kt == CAR.Kt and back.auxiliary_power_w == CAR.auxiliary_power_w
    with pytest.raises(ValueError, match="terrain 'road'"):
        VehicleModel.from_dict(pv, terrain="road")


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
        VehicleModel(**{**CAR.to_dict(), field: value})


def test_bad_inputs():
    with pytest.raises(ValueError, match="speed"):
        battery_power(CAR, [1.0, np.nan])
    with pytest.raises(ValueError, match="slope_rad"):
        battery_power(CAR, 1.0, 0.0, 2.0)
    with pytest.raises(ValueError, match="broadcast"):
        battery_power(CAR, [1.0, 2.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="unknown field"):
        VehicleModel.from_dict({**CAR.to_dict(), "colour": 1})
    with pytest.raises(ValueError, match="missing"):
        VehicleModel.from_dict({"Km": 1.0})


def test_unbiased_power_against_monte_carlo():
    """E[P_unbiased(v + e)] = P(v) for Gaussian speed and acceleration errors."""
    rng = np.random.default_rng(3)
    flat = VehicleModel(**{**CAR.to_dict(), "auxiliary_power_w": 0.0})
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
    base = VehicleModel(**{**CAR.to_dict(), "auxiliary_power_w": 0.0})
    with_aux = VehicleModel(**{**CAR.to_dict(), "auxiliary_power_w": aux})
    p0 = battery_power(base, v, a, th)
    assert battery_power(with_aux, v, a, th) == pytest.approx(p0 + aux, abs=1e-6)
    pe = electrical_power(base, v, a, th)
    # With regen_efficiency <= 1 the battery never gets back more than the electrical power.
    assert p0 >= pe - 1e-9
