"""Calibration: simulate-identify-recover, interval coverage, the dynamometer road load."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model.calibration import calibrate
from energy_model.io.motives import LabTest
from energy_model.power import battery_power
from energy_model.trace import Trace
from energy_model.vehicle import Vehicle

TRUE = Vehicle(
    Km=5.0e-4,
    Kv=0.38,
    Kt={"road": 215.0},
    mass_kg=1919.0,
    drivetrain_efficiency=0.93,
    regen_efficiency=0.85,
    auxiliary_power_w=450.0,
)
FITTED = ("Km", "Kv", "Kt", "drivetrain_efficiency", "regen_efficiency", "auxiliary_power_w")


def _value(vehicle, name):
    """A fitted parameter of a vehicle (``Kt`` of its one terrain)."""
    return vehicle.kt() if name == "Kt" else getattr(vehicle, name)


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
        truth = _value(TRUE, name)
        est = res.parameters[name]
        lo, hi = res.ci95[name]
        assert lo < est < hi
        assert lo < truth < hi, name  # exact speed: the 95 % interval covers the truth
        # Within 4 standard errors (the intervals are honest, not just wide) ...
        assert abs(est - truth) < 4 * res.std_errors[name], name
        # ... and the intervals are narrow enough to be useful.
        assert (hi - lo) < 0.5 * abs(truth), name
    assert_allclose(res.parameters["Kv"], TRUE.Kv, rtol=0.05)
    assert_allclose(res.parameters["Kt"], TRUE.kt(), rtol=0.08)
    assert res.vehicle.Kt == {"road": res.parameters["Kt"]}
    assert_allclose(res.parameters["drivetrain_efficiency"], TRUE.drivetrain_efficiency, rtol=0.03)
    assert_allclose(res.residual_rms_w, 400.0, rtol=0.05)
    assert "not identifiable" in res.identifiability["mass_kg"]
    assert res.fixed["mass_kg"] == TRUE.mass_kg


def test_mass_and_efficiency_are_confounded():
    """Halving the assumed mass halves the fitted efficiency: only m/eta is identified."""
    rng = np.random.default_rng(5)
    units = _road_units(rng, 6)
    r1 = calibrate(units, mass_kg=1919.0)
    r2 = calibrate(units, mass_kg=0.5 * 1919.0)
    assert_allclose(
        r2.parameters["drivetrain_efficiency"],
        0.5 * r1.parameters["drivetrain_efficiency"],
        rtol=2e-3,
    )
    assert_allclose(r2.residual_rms_w, r1.residual_rms_w, rtol=1e-4)
    # Doubling it would need an efficiency of ~1.86: the bound holds it at 1 and says so.
    r3 = calibrate(units, mass_kg=2 * 1919.0)
    assert r3.parameters["drivetrain_efficiency"] <= 1.0
    assert "at its bound" in r3.identifiability["drivetrain_efficiency"]
    assert r3.residual_rms_w > 1.2 * r1.residual_rms_w


def test_fixed_parameters_and_errors():
    rng = np.random.default_rng(2)
    units = _lab_units(rng, 4)
    res = calibrate(units, fit=("Kv", "Kt", "auxiliary_power_w"), fixed={
        "Km": TRUE.Km, "drivetrain_efficiency": TRUE.drivetrain_efficiency,
        "regen_efficiency": TRUE.regen_efficiency})  # fmt: skip
    assert set(res.parameters) == {"Kv", "Kt", "auxiliary_power_w"}
    assert res.vehicle.Km == TRUE.Km
    assert_allclose(res.parameters["Kt"], TRUE.kt(), rtol=0.05)
    # The vehicle carries the fixed values, Kt under the calibration's terrain label, and
    # the Vehicle's own defaults for what is neither fitted nor fixed.
    assert res.vehicle.drivetrain_efficiency == TRUE.drivetrain_efficiency
    assert res.vehicle.regen_efficiency == TRUE.regen_efficiency
    assert res.vehicle.rotating_mass_factor == 1.0
    assert res.vehicle.cruise_speed_mps == 10.0
    gravel = calibrate(units, fit=("Kv", "Kt"), fixed={"Km": TRUE.Km}, terrain="gravel")
    assert list(gravel.vehicle.Kt) == ["gravel"]
    assert gravel.vehicle.regen_efficiency == Vehicle.model_fields["regen_efficiency"].default
    assert gravel.vehicle.regen_efficiency == 0.0
    assert gravel.vehicle.auxiliary_power_w == 0.0
    assert gravel.vehicle.drivetrain_efficiency == 1.0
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
    from energy_model.io.motives import read_lab_tests

    labs = read_lab_tests(motives_dir)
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


# ------------------------------------------------ speed from positions: errors in variables

GNSS_TRUE = Vehicle(
    Km=5.0e-4,
    Kv=0.38,
    Kt={"road": 436.0},
    mass_kg=1919.0,
    drivetrain_efficiency=0.9,
    regen_efficiency=0.7,
    auxiliary_power_w=400.0,
)


def _gnss_units(rng, count, n=900, sigma_m=0.5):
    """Drive cycles along a winding road: on-board (exact) speed, 1 Hz positions with white
    noise of ``sigma_m`` per axis, battery power of GNSS_TRUE plus 200 W noise."""
    from energy_model.gnss import enu_to_geodetic

    units = []
    for j in range(count):
        v = _cycle(rng, n)
        t = np.arange(n, dtype=float)
        a = np.gradient(v, t)
        s = np.cumsum(v) - 0.5 * v
        p = battery_power(GNSS_TRUE, v, a, 0.0) + 200.0 * rng.standard_normal(n)
        heading = 0.5 * np.sin(s / 500.0)
        step = np.r_[0.0, np.diff(s)]
        east = np.cumsum(step * np.cos(heading)) + sigma_m * rng.standard_normal(n)
        north = np.cumsum(step * np.sin(heading)) + sigma_m * rng.standard_normal(n)
        lat, lon, _ = enu_to_geodetic(east, north, origin=(45.0, 10.0, 0.0))
        channels = {"speed_mps": v, "power_w": p}
        units.append(Trace(t, lat, lon, np.zeros(n), channels=channels, name=f"g{j}"))
    return units


@pytest.fixture(scope="module")
def gnss_drives():
    rng = np.random.default_rng(1)
    return _gnss_units(rng, 10), _gnss_units(rng, 4)


def test_exact_speed_recovers_within_intervals(gnss_drives):
    """The same drives with the on-board speed: the intervals cover the true values."""
    train, _ = gnss_drives
    res = calibrate(train, mass_kg=GNSS_TRUE.mass_kg, speed_source="can")
    for name in FITTED:
        lo, hi = res.ci95[name]
        assert lo < _value(GNSS_TRUE, name) < hi, (name, lo, hi)
    assert_allclose(res.residual_rms_w, 200.0, rtol=0.05)


def test_interval_coverage_by_monte_carlo():
    """25 independent simulated calibrations (10 dynamometer-like drives of 300 s each, exact
    speed): the 95 % intervals cover the truth about 95 % of the time (the normal 1.96
    intervals of the 10-cluster sandwich covered 75-90 %)."""
    rng = np.random.default_rng(0)
    reps = 25
    hits = dict.fromkeys(FITTED, 0)
    for _ in range(reps):
        units = []
        for j in range(10):
            v = _cycle(rng, 300)
            t = np.arange(v.size, dtype=float)
            p = battery_power(GNSS_TRUE, v, np.gradient(v, t)) + 200.0 * rng.standard_normal(v.size)
            z = np.zeros_like(v)
            units.append(LabTest(f"m{j}", t, v, v, z + 380.0, p / 380.0, p, z))
        res = calibrate(units, mass_kg=GNSS_TRUE.mass_kg)
        assert res.ci_method == "cluster-robust"
        for name in FITTED:
            lo, hi = res.ci95[name]
            hits[name] += lo < _value(GNSS_TRUE, name) < hi
    coverage = {k: h / reps for k, h in hits.items()}
    assert min(coverage.values()) >= 0.8, coverage
    assert np.mean(list(coverage.values())) >= 0.88, coverage


def test_speed_from_positions_is_a_valid_energy_model(gnss_drives):
    """Speed and acceleration from noisy positions: the parameters stay physical, the
    calibrated vehicle predicts new drives' energy through the same pipeline, and the known
    biases (module docstring of energy_model.calibration) are what is left."""
    from energy_model.consumption import accuracy_pct
    from energy_model.trip_energy import estimate_trip_energy

    train, fresh = gnss_drives
    res = calibrate(train, mass_kg=GNSS_TRUE.mass_kg, speed_source="gnss")
    veh = res.vehicle
    assert 0 < veh.drivetrain_efficiency <= 1 and 0 <= veh.regen_efficiency <= 1
    assert veh.auxiliary_power_w >= 0 and veh.kt("road") >= 0 and veh.Kv >= 0
    # Drag and rolling terms carry the steady-speed energy: within 15 % of the truth.
    assert_allclose(res.parameters["Kt"], GNSS_TRUE.kt(), rtol=0.15)
    assert_allclose(res.parameters["Kv"], GNSS_TRUE.Kv, rtol=0.15)
    for tr in fresh:
        truth = float(tr.channels["power_w"].sum() / 3600.0)
        bare = Trace(tr.time_s, tr.lat_deg, tr.lon_deg, tr.elevation_m)
        est = estimate_trip_energy(bare, veh, **res.options)
        assert accuracy_pct(est.energy_wh, truth) > 96.0, tr.name
    # The inertia term (mass/eta) is identified: eta within 0.05 of the truth. Biased and
    # reported, not asserted: regen_efficiency (0.87 against 0.7), Km (+60 %), the auxiliary
    # power (about 100 W against 400 W), all outside their intervals.
    assert abs(res.parameters["drivetrain_efficiency"] - GNSS_TRUE.drivetrain_efficiency) < 0.05
    # A short acceleration queue, as the former default max(Q, 2) (Q = 3..7 here), lets the
    # acceleration noise into the regressors: the attenuated inertia term pushes the
    # efficiency to its bound (unbounded it went to 1.2) and Kt, the load, far off.
    old = calibrate(
        train, mass_kg=GNSS_TRUE.mass_kg, speed_source="gnss", gnss_options={"acceleration_Q": 4}
    )
    assert_allclose(old.parameters["drivetrain_efficiency"], 1.0, rtol=1e-9)
    assert "at its bound" in old.identifiability["drivetrain_efficiency"]
    assert abs(old.parameters["Kt"] / GNSS_TRUE.kt() - 1) > 0.15


def test_short_noisy_drives_stay_physical():
    """240 s drives with position noise fitted regen_efficiency 1.3 without bounds."""
    rng = np.random.default_rng(1)
    units = _gnss_units(rng, 10, n=240)
    res = calibrate(units, mass_kg=GNSS_TRUE.mass_kg, speed_source="gnss")
    for name in ("drivetrain_efficiency", "regen_efficiency"):
        assert 0 < res.parameters[name] <= 1.0
    assert isinstance(res.vehicle, Vehicle)
    assert Vehicle.model_validate(res.vehicle.model_dump()) == res.vehicle  # a valid vehicle
    with pytest.raises(ValueError, match="regen_efficiency"):
        Vehicle(
            Km=0, Kv=0, Kt={"road": 0}, mass_kg=1, drivetrain_efficiency=1.0, regen_efficiency=1.2
        )
    with pytest.raises(ValueError, match="drivetrain_efficiency"):
        Vehicle(Km=0, Kv=0, Kt={"road": 0}, mass_kg=1, drivetrain_efficiency=1.2)
