"""Calibration: simulate-identify-recover, interval coverage, the dynamometer road load."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model.calibration import calibrate
from energy_model.extended import VehicleModel, battery_power
from energy_model.readers import LabTest
from energy_model.trace import Trace

TRUE = VehicleModel(
    Km=5.0e-4,
    Kv=0.38,
    Kt=215.0,
    mass_kg=1919.0,
    drivetrain_efficiency=0.93,
    regen_efficiency=0.85,
    auxiliary_power_w=450.0,
)
FITTED = ("Km", "Kv", "Kt", "drivetrain_efficiency", "regen_efficiency", "auxiliary_power_w")


def _cycle(rng, n=900):
    """A drive cycle at 1 Hz: stops, accelerations up to ~2.5 m/s^2, cruising at 5-30 m/s."""
    v = np.zeros(n)
    i, target = 0, 0.0
    while i < n:
        target = 0.0 if rng.random() < 0.25 else rng.uniform(5, 30)
        hold = rng.integers(20, 120)
        for _ in range(hold):
            if i >= n:
                break
            prev = v[i - 1] if i else 0.0
            step = np.clip(target - prev, -3.0, rng.uniform(0.8, 2.5))
            v[i] = max(prev + step, 0.0)
            i += 1
    return v


def _lab_units(rng, count, noise_w=400.0):
    units = []
    for j in range(count):
        v = _cycle(rng)
        t = np.arange(v.size, dtype=float)
        a = np.gradient(v, t)
        p = battery_power(TRUE, v, a) + noise_w * rng.standard_normal(v.size)
        z = np.zeros_like(v)
        units.append(LabTest(f"sim{j}", t, v, v, z + 380.0, p / 380.0, p, z))
    return units


def _road_units(rng, count, noise_w=400.0):
    units = []
    for j in range(count):
        v = _cycle(rng)
        t = np.arange(v.size, dtype=float)
        a = np.gradient(v, t)
        s = np.cumsum(v) - 0.5 * v
        z = 230.0 + 25.0 * np.sin(s / 1500.0 + j)  # smooth hills, grade up to ~1.7 %
        theta = np.arcsin(25.0 / 1500.0 * np.cos(s / 1500.0 + j))
        p = battery_power(TRUE, v, a, theta) + noise_w * rng.standard_normal(v.size)
        lat = np.full(v.size, 43.9)
        units.append(
            Trace(t, lat, lat + 81.3, z, channels={"speed_mps": v, "power_w": p}, name=f"r{j}")
        )
    return units


@pytest.mark.parametrize("kind", ["lab", "road"])
def test_recovers_simulated_parameters(kind):
    rng = np.random.default_rng(11 if kind == "lab" else 12)
    units = _lab_units(rng, 10) if kind == "lab" else _road_units(rng, 10)
    res = calibrate(units, mass_kg=TRUE.mass_kg)
    assert res.source == kind and res.ci_method == "cluster-robust"
    for name in FITTED:
        truth = getattr(TRUE, name)
        est = res.parameters[name]
        lo, hi = res.ci95[name]
        assert lo < est < hi
        # Within 4 standard errors (the intervals are honest, not just wide) ...
        assert abs(est - truth) < 4 * res.std_errors[name], name
        # ... and the intervals are narrow enough to be useful.
        assert (hi - lo) < 0.5 * abs(truth), name
    assert_allclose(res.parameters["Kv"], TRUE.Kv, rtol=0.05)
    assert_allclose(res.parameters["Kt"], TRUE.Kt, rtol=0.08)
    assert_allclose(res.parameters["drivetrain_efficiency"], TRUE.drivetrain_efficiency, rtol=0.03)
    assert_allclose(res.residual_rms_w, 400.0, rtol=0.05)
    assert "not identifiable" in res.identifiability["mass_kg"]
    assert res.fixed["mass_kg"] == TRUE.mass_kg


def test_mass_and_efficiency_are_confounded():
    """Doubling the assumed mass doubles the fitted efficiency: only m/eta is identified."""
    rng = np.random.default_rng(5)
    units = _road_units(rng, 6)
    r1 = calibrate(units, mass_kg=1919.0)
    r2 = calibrate(units, mass_kg=2 * 1919.0)
    assert_allclose(
        r2.parameters["drivetrain_efficiency"],
        2 * r1.parameters["drivetrain_efficiency"],
        rtol=2e-3,
    )
    assert_allclose(r2.residual_rms_w, r1.residual_rms_w, rtol=1e-4)


def test_fixed_parameters_and_errors():
    rng = np.random.default_rng(2)
    units = _lab_units(rng, 4)
    res = calibrate(units, fit=("Kv", "Kt", "auxiliary_power_w"), fixed={
        "Km": TRUE.Km, "drivetrain_efficiency": TRUE.drivetrain_efficiency,
        "regen_efficiency": TRUE.regen_efficiency})  # fmt: skip
    assert set(res.parameters) == {"Kv", "Kt", "auxiliary_power_w"}
    assert res.vehicle.Km == TRUE.Km
    assert_allclose(res.parameters["Kt"], TRUE.Kt, rtol=0.05)
    with pytest.raises(ValueError, match="empty"):
        calibrate([])
    with pytest.raises(ValueError, match="fit must name"):
        calibrate(units, fit=("mass",))
    with pytest.raises(ValueError, match="both fitted and fixed"):
        calibrate(units, fixed={"Kv": 0.3})
    no_power = Trace(np.arange(5.0), np.zeros(5), np.zeros(5), name="x")
    with pytest.raises(ValueError, match="power_w"):
        calibrate([no_power])
    with pytest.raises(ValueError, match="Trace or LabTest"):
        calibrate([object()])


def test_lab_calibration_matches_dynamometer_road_load(motives_dir):
    """Independent check: the car's dynamometer road load F = A + B v + C v^2 (README)."""
    from energy_model.validation import _lab_tests

    labs = _lab_tests(motives_dir)
    assert len(labs) == 34  # 46 tests minus the 12 high-SOC starts
    res = calibrate(labs)
    eta = res.parameters["drivetrain_efficiency"]
    A, B, C = 179.4, 0.28 * 3.6, 0.0235 * 3.6**2  # N, N/(m/s), N/(m/s)^2
    # Aerodynamic coefficient at the wheel against C.
    assert_allclose(res.parameters["Kv"] * eta, C, rtol=0.10)
    for v in (10.0, 20.0, 30.0):
        wheel = (res.parameters["Kv"] * v * v + res.parameters["Kt"]) * eta
        assert_allclose(wheel, A + B * v + C * v * v, rtol=0.20)
    assert 0.8 < eta < 1.0
    assert 0.6 < res.parameters["regen_efficiency"] <= 1.0
