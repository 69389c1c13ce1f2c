"""Tractive model (Eq. 2.1-2.5, 3.2): physical construction, expansion, slope and payload."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

import energy_model
from energy_model.tractive import (
    GRAVITY_MPS2,
    TractiveModel,
    aerodynamic_coefficient,
    copper_loss_coefficient,
    traction_coefficient,
    tractive_power,
)

# A 50 kg skid-steer robot with two 24 V DC motors, and a 60 t haul truck.
ROBOT = dict(
    mass_kg=50.0,
    drag_coefficient=1.1,
    frontal_area_m2=0.25,
    rolling_coefficient=0.08,
    drivetrain_efficiency=0.8,
    armature_resistance_ohm=0.6,
    torque_constant_nm_per_a=0.05,
    wheel_radius_m=0.1,
    gear_ratio=30.0,
)
TRUCK = dict(
    mass_kg=60000.0,
    drag_coefficient=0.9,
    frontal_area_m2=12.0,
    rolling_coefficient=0.025,
    drivetrain_efficiency=0.9,
    armature_resistance_ohm=0.02,
    torque_constant_nm_per_a=4.0,
    wheel_radius_m=1.2,
    gear_ratio=25.0,
    air_density_kgpm3=1.1,
    slope_rad=0.05,
)


def _electrical_power(v, p):
    """Independent route to the power: forces, motor current and shaft speed (Eq. 2.1-2.5)."""
    rho = p.get("air_density_kgpm3", 1.225)
    theta = p.get("slope_rad", 0.0)
    n = p.get("motor_count", 1)
    m = p["mass_kg"]
    f_tr = (
        0.5 * rho * p["drag_coefficient"] * p["frontal_area_m2"] * v**2
        + p["rolling_coefficient"] * m * GRAVITY_MPS2 * math.cos(theta)
        + m * GRAVITY_MPS2 * math.sin(theta)
    )
    R, r_dr, eta = p["wheel_radius_m"], p["gear_ratio"], p["drivetrain_efficiency"]
    K, Ra = p["torque_constant_nm_per_a"], p["armature_resistance_ohm"]
    current = (f_tr / n) * R / (r_dr * eta) / K  # per motor: K*I = f_tr*R/(r_dr*eta_dr)
    w_m = v * r_dr / R  # motor shaft speed [rad/s]
    return n * (current**2 * Ra + K * current * w_m)


@pytest.mark.parametrize("params", [ROBOT, TRUCK, {**ROBOT, "motor_count": 2}])
def test_from_physical_equals_hand_formulas(params):
    model = TractiveModel.from_physical(**params)
    rho = params.get("air_density_kgpm3", 1.225)
    theta = params.get("slope_rad", 0.0)
    n = params.get("motor_count", 1)
    eta = params["drivetrain_efficiency"]
    m = params["mass_kg"]
    kv = rho * params["drag_coefficient"] * params["frontal_area_m2"] / (2 * eta)
    kt = (
        params["rolling_coefficient"] * m * 9.80665 * math.cos(theta)
        + m * 9.80665 * math.sin(theta)
    ) / eta
    km = (
        params["armature_resistance_ohm"]
        * (params["wheel_radius_m"] / (params["torque_constant_nm_per_a"] * params["gear_ratio"]))
        ** 2
        / n
    )
    assert_allclose([model.Km, model.Kv, model.Kt], [km, kv, kt], rtol=1e-14)


@pytest.mark.parametrize("params", [ROBOT, TRUCK, {**ROBOT, "motor_count": 2}])
def test_eq_3_2_equals_the_electrical_model(params):
    """P(v) of Eq. 3.2 equals I^2*Ra + K*I*w_m computed from the forces."""
    model = TractiveModel.from_physical(**params)
    v = np.linspace(0.0, 25.0, 101)
    assert_allclose(model.power(v), _electrical_power(v, params), rtol=1e-12)


@pytest.mark.parametrize(
    "km, kv, kt", [(0.03, 0.5, 40.0), (0.0, 0.0, 10.0), (0.02, 1.2, -25.0), (1e-5, 3.0, 2000.0)]
)
def test_eq_3_2_against_its_polynomial_expansion(km, kv, kt):
    model = TractiveModel(Km=km, Kv=kv, Kt=kt)
    v = np.linspace(-2.0, 30.0, 77)
    expanded = km * kv**2 * v**4 + kv * v**3 + 2 * km * kv * kt * v**2 + kt * v + km * kt**2
    assert_allclose(model.power(v), expanded, rtol=1e-12, atol=1e-9 * abs(km * kt**2 + 1))
    assert_allclose(model.force(v), kv * v**2 + kt, rtol=1e-14)
    assert_allclose(
        tractive_power(v, km, kv, kt), expanded, rtol=1e-12, atol=1e-9 * abs(km * kt**2 + 1)
    )
    # derivative against a central difference of the power
    h = 1e-6
    numeric = (model.power(v + h) - model.power(v - h)) / (2 * h)
    assert_allclose(model.power_derivative(v), numeric, rtol=1e-6, atol=1e-5)


def test_scalar_in_float_out_and_vector_equals_scalars():
    model = TractiveModel(Km=0.03, Kv=0.5, Kt=40.0)
    assert isinstance(model.power(1.0), float)
    assert isinstance(model.force(1.0), float)
    assert isinstance(model.power(np.float64(1.0)), float)
    speeds = np.array([[0.1, 0.5], [1.0, 2.0]])
    vec = model.power(speeds)
    assert vec.shape == (2, 2)
    assert_allclose(vec, [[model.power(float(s)) for s in row] for row in speeds], rtol=0)


def test_pure_functions_match_from_physical():
    model = TractiveModel.from_physical(**TRUCK)
    assert model.Kv == aerodynamic_coefficient(0.9, 12.0, 0.9, 1.1)
    assert model.Kt == traction_coefficient(0.025, 60000.0, 0.9, 0.05)
    assert model.Km == copper_loss_coefficient(0.02, 4.0, 1.2, 25.0)
    assert energy_model.TractiveModel is TractiveModel
    assert energy_model.traction_coefficient is traction_coefficient


@pytest.mark.parametrize("payload", [0.0, 25.0, 400.0])
@pytest.mark.parametrize("slope", [-0.2, 0.0, 0.03, 0.3])
def test_slope_and_payload_equal_the_physical_model(payload, slope):
    """Kt' from the rule equals from_physical with the loaded mass on the slope."""
    empty = TractiveModel.from_physical(**ROBOT)
    changed = empty.with_slope_and_payload(
        mass_kg=ROBOT["mass_kg"], payload_kg=payload, slope_rad=slope, drivetrain_efficiency=0.8
    )
    direct = TractiveModel.from_physical(
        **{**ROBOT, "mass_kg": ROBOT["mass_kg"] + payload, "slope_rad": slope}
    )
    assert_allclose(
        [changed.Km, changed.Kv, changed.Kt], [direct.Km, direct.Kv, direct.Kt], rtol=1e-13
    )
    m = ROBOT["mass_kg"] + payload
    rule = empty.Kt * (m / ROBOT["mass_kg"]) * math.cos(slope) + m * 9.80665 * math.sin(slope) / 0.8
    assert_allclose(changed.Kt, rule, rtol=1e-14)


def test_slope_and_payload_directions():
    model = TractiveModel(Km=0.02, Kv=0.3, Kt=50.0)
    same = model.with_slope_and_payload(mass_kg=50.0, drivetrain_efficiency=0.8)
    assert same == model
    heavier = model.with_slope_and_payload(mass_kg=50.0, payload_kg=50.0, drivetrain_efficiency=0.8)
    assert_allclose(heavier.Kt, 100.0, rtol=1e-14)
    downhill = model.with_slope_and_payload(mass_kg=50.0, slope_rad=-0.3, drivetrain_efficiency=0.8)
    assert downhill.Kt < 0
    # regeneration: the power turns negative once F*v outweighs the loss term, which stays positive
    assert downhill.power(5.0) < 0
    assert downhill.Km * downhill.force(5.0) ** 2 > 0


@settings(max_examples=60, deadline=None)
@given(
    mass=st.floats(1.0, 1e5),
    cd=st.floats(0.0, 2.0),
    area=st.floats(0.0, 20.0),
    frl=st.floats(0.0, 0.5),
    eta=st.floats(0.3, 1.0),
    ra=st.floats(0.0, 5.0),
    k=st.floats(0.01, 10.0),
    radius=st.floats(0.05, 2.0),
    gear=st.floats(1.0, 100.0),
    slope=st.floats(-0.5, 0.5),
    speed=st.floats(0.0, 40.0),
)
def test_property_eq_3_2_equals_electrical_model(
    mass, cd, area, frl, eta, ra, k, radius, gear, slope, speed
):
    params = dict(
        mass_kg=mass,
        drag_coefficient=cd,
        frontal_area_m2=area,
        rolling_coefficient=frl,
        drivetrain_efficiency=eta,
        armature_resistance_ohm=ra,
        torque_constant_nm_per_a=k,
        wheel_radius_m=radius,
        gear_ratio=gear,
        slope_rad=slope,
    )
    model = TractiveModel.from_physical(**params)
    expected = _electrical_power(speed, params)
    scale = abs(model.Km) * model.force(speed) ** 2 + abs(model.force(speed) * speed) + 1e-9
    assert abs(model.power(speed) - expected) <= 1e-10 * scale


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(Km=-1.0, Kv=0.1, Kt=1.0), "Km"),
        (dict(Km=0.1, Kv=-0.1, Kt=1.0), "Kv"),
        (dict(Km=0.1, Kv=0.1, Kt=float("nan")), "Kt"),
        (dict(Km=float("inf"), Kv=0.1, Kt=1.0), "Km"),
        (dict(Km="a", Kv=0.1, Kt=1.0), "Km"),
    ],
)
def test_model_rejects_bad_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TractiveModel(**kwargs)


@pytest.mark.parametrize(
    "change, name",
    [
        ({"mass_kg": -5.0}, "mass_kg"),
        ({"drivetrain_efficiency": 0.0}, "drivetrain_efficiency"),
        ({"drivetrain_efficiency": 1.5}, "drivetrain_efficiency"),
        ({"slope_rad": 2.0}, "slope_rad"),
        ({"torque_constant_nm_per_a": 0.0}, "torque_constant_nm_per_a"),
        ({"armature_resistance_ohm": float("nan")}, "armature_resistance_ohm"),
        ({"rolling_coefficient": -0.1}, "rolling_coefficient"),
        ({"gear_ratio": -1.0}, "gear_ratio"),
        ({"motor_count": 0}, "motor_count"),
    ],
)
def test_from_physical_rejects_bad_input(change, name):
    with pytest.raises(ValueError, match=name):
        TractiveModel.from_physical(**{**ROBOT, **change})


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(mass_kg=0.0, drivetrain_efficiency=0.8), "mass_kg"),
        (dict(mass_kg=50.0, payload_kg=-1.0, drivetrain_efficiency=0.8), "payload_kg"),
        (dict(mass_kg=50.0, slope_rad=float("nan"), drivetrain_efficiency=0.8), "slope_rad"),
        (dict(mass_kg=50.0, drivetrain_efficiency=0.0), "drivetrain_efficiency"),
    ],
)
def test_with_slope_and_payload_rejects_bad_input(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TractiveModel(Km=0.02, Kv=0.3, Kt=50.0).with_slope_and_payload(**kwargs)


@pytest.mark.parametrize("shape", [(16384,), (16385,), (100_003,), (300, 701)])
def test_large_arrays_equal_scalar_evaluation_exactly(shape):
    """Arrays above the block size take the blocked path; every element still equals the
    scalar evaluation bit for bit, also for non-contiguous input."""
    model = TractiveModel(Km=0.848, Kv=1.698, Kt=8.98)
    v = np.random.default_rng(sum(shape)).normal(1.0, 1.0, shape)
    p = model.power(v)
    assert p.shape == shape
    flat_v, flat_p = v.reshape(-1), p.reshape(-1)
    idx = np.random.default_rng(0).choice(flat_v.size, 500, replace=False)
    assert all(flat_p[i] == model.power(float(flat_v[i])) for i in idx)
    assert_allclose(p, tractive_power(v, model.Km, model.Kv, model.Kt), rtol=1e-13)
    if v.ndim == 2:
        assert np.array_equal(model.power(v.T), p.T)
