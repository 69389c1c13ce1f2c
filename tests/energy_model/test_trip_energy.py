"""Trip energy from GNSS alone: synthetic trips with known energy, real MOTIVES trips."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model.consumption import accuracy_pct
from energy_model.gnss import enu_to_geodetic
from energy_model.kinematics import gnss_distance_m, gnss_kinematics
from energy_model.power import battery_power
from energy_model.trace import Trace
from energy_model.trip_energy import estimate_trip_energy
from energy_model.vehicle import UnknownTerrainError, Vehicle, VehicleError

CAR = Vehicle(
    Km=5.4e-4,
    Kv=0.40,
    Kt={"road": 210.0},
    mass_kg=1919.0,
    drivetrain_efficiency=0.95,
    regen_efficiency=0.9,
    auxiliary_power_w=590.0,
)
ORIGIN = (43.87, 125.28, 0.0)


def _trip(seed=0, n=1500):
    """A 1 Hz trip along a winding road with stops and hills; returns (trace, true energy)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=float)
    # Speed: smooth random cruise levels, with three stops of 40-90 s.
    v = np.zeros(n)
    level = 12.0
    for i in range(1, n):
        if i % 150 == 0:
            level = rng.uniform(6, 25)
        v[i] = v[i - 1] + np.clip(level - v[i - 1], -2.5, 1.5) * 0.5
    for frac in (0.2, 0.47, 0.77):
        start = int(frac * n)
        stop = start + int(rng.integers(40, 90) * n / 1500)
        ramp = np.linspace(1, 0, 8)
        v[start - 8 : start] *= ramp
        v[start:stop] = 0.0
        v[stop : stop + 8] *= ramp[::-1]
    v = np.maximum(v, 0.0)
    a = np.gradient(v, t)
    s = np.cumsum(v) - 0.5 * v
    heading = 0.6 * np.sin(s / 700.0)  # winding road
    step = np.r_[0.0, np.diff(s)]
    east = np.cumsum(step * np.cos(heading))
    north = np.cumsum(step * np.sin(heading))
    z_true = 230.0 + 15.0 * np.sin(s / 1200.0)
    theta = np.arcsin(np.clip(15.0 / 1200.0 * np.cos(s / 1200.0), -1, 1))
    power = battery_power(CAR, v, a, theta)
    lat, lon, _ = enu_to_geodetic(east, north, origin=ORIGIN)
    lat, lon = np.round(lat, 7), np.round(lon, 7)
    # Held positions while standing still: the logger repeats the last fix.
    still = v < 0.05
    for i in np.flatnonzero(still)[1:] if still[0] else np.flatnonzero(still):
        if i > 0:
            lat[i], lon[i] = lat[i - 1], lon[i - 1]
    z = np.round(z_true)
    z = np.repeat(z[::3], 3)[:n]  # integer metres, updated every 3 s
    trace = Trace(t, lat, lon, z, channels={"speed_mps": v, "power_w": power}, name=f"sim{seed}")
    return trace, float(power.sum() / 3600.0), float(s[-1])


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("method", ["proposed", "unbiased", "can_speed"])
def test_synthetic_trip_energy(seed, method):
    trace, truth, dist = _trip(seed)
    est = estimate_trip_energy(trace, CAR, method=method)
    assert accuracy_pct(est.energy_wh, truth) > 98.0
    assert_allclose(est.distance_m, dist, rtol=5e-3)
    assert est.duration_s == len(trace)  # 1 Hz: t[-1] - t[0] + 1 s
    assert_allclose(est.average_power_w, est.energy_wh * 3600.0 / len(trace), rtol=1e-12)
    assert est.method == method
    assert est.power_w.shape == trace.time_s.shape
    assert np.all(est.speed_mps >= 0)


def test_uses_positions_only():
    trace, truth, _ = _trip(2)
    bare = Trace(trace.time_s, trace.lat_deg, trace.lon_deg, trace.elevation_m)
    a = estimate_trip_energy(trace, CAR)
    b = estimate_trip_energy(bare, CAR)
    assert a.energy_wh == b.energy_wh
    with pytest.raises(ValueError, match="speed_mps"):
        estimate_trip_energy(bare, CAR, method="can_speed")


def test_repeated_rows_while_moving_and_dropouts():
    """Rows that repeat the previous position while moving (lost fixes) and a 4 s dropout
    change neither the distance nor the energy much."""
    trace, truth, dist = _trip(3)
    lat, lon = trace.lat_deg.copy(), trace.lon_deg.copy()
    moving = np.flatnonzero(trace.channels["speed_mps"] > 3)
    for i in moving[::17]:
        lat[i], lon[i] = lat[i - 1], lon[i - 1]
    k = moving[len(moving) // 2]
    lat[k : k + 4], lon[k : k + 4] = lat[k - 1], lon[k - 1]
    holey = Trace(trace.time_s, lat, lon, trace.elevation_m)
    est = estimate_trip_energy(holey, CAR)
    assert_allclose(est.distance_m, dist, rtol=5e-3)
    assert accuracy_pct(est.energy_wh, truth) > 97.0


def test_standing_still_all_trip():
    n = 300
    t = np.arange(n, dtype=float)
    trace = Trace(t, np.full(n, 43.9), np.full(n, 125.3), np.full(n, 240.0))
    est = estimate_trip_energy(trace, CAR)
    assert est.distance_m == 0.0
    assert_allclose(est.energy_wh, battery_power(CAR, 0.0) * n / 3600.0, rtol=1e-12)


def test_two_point_is_noisier_on_jittered_times():
    """With fix times jittering inside their 1 s bins (as the MOTIVES logger does), the
    two-point difference inflates energy (Km*F^2 of the noisy acceleration); the proposed
    queue, sized from the noise estimate, stays accurate."""
    from energy_model.gnss import geodetic_to_enu

    trace, truth, _ = _trip(4)
    rng = np.random.default_rng(4)
    # Positions at t + jitter, labelled t: move each fix along its path by v * jitter.
    v = trace.channels["speed_mps"]
    jitter = rng.uniform(-0.2, 0.2, len(trace))
    e, n_, _ = geodetic_to_enu(trace.lat_deg, trace.lon_deg, origin=ORIGIN)
    lat, lon, _ = enu_to_geodetic(
        e + np.gradient(e) * jitter, n_ + np.gradient(n_) * jitter, origin=ORIGIN
    )
    still = v < 0.05
    lat[still], lon[still] = trace.lat_deg[still], trace.lon_deg[still]
    noisy = Trace(trace.time_s, lat, lon, trace.elevation_m)
    two = estimate_trip_energy(noisy, CAR, method="two_point")
    prop = estimate_trip_energy(noisy, CAR, method="proposed")
    unb = estimate_trip_energy(noisy, CAR, method="unbiased")
    assert two.Q == 1 and prop.Q > 3
    assert accuracy_pct(prop.energy_wh, truth) > 97.0
    assert accuracy_pct(unb.energy_wh, truth) > 97.0
    assert accuracy_pct(two.energy_wh, truth) < 50.0
    # A fixed short acceleration queue is visibly worse than the automatic choice.
    short = estimate_trip_energy(noisy, CAR, Q=4, acceleration_Q=4)
    assert accuracy_pct(short.energy_wh, truth) < accuracy_pct(prop.energy_wh, truth) - 3.0


def test_lag_shifts_the_series():
    trace, _, _ = _trip(5)
    # Q = 2: the velocity series is piecewise linear between whole seconds, so sampling it
    # half a second later is exact linear interpolation of the unshifted samples.
    k0 = gnss_kinematics(trace, Q=2, acceleration_Q=2)
    k1 = gnss_kinematics(trace, Q=2, acceleration_Q=2, gnss_lag_s=0.5)
    inner = slice(20, -20)
    expected = np.interp(trace.time_s + 0.5, trace.time_s, k0.speed_mps)
    assert_allclose(k1.speed_mps[inner], expected[inner], atol=1e-9)


def test_bad_inputs_are_named():
    trace, _, _ = _trip(6, n=200)
    with pytest.raises(ValueError, match="method"):
        estimate_trip_energy(trace, CAR, method="kalman")
    with pytest.raises(ValueError, match="Q must"):
        estimate_trip_energy(trace, CAR, Q=0)
    with pytest.raises(ValueError, match="two_point"):
        estimate_trip_energy(trace, CAR, method="two_point", Q=3)
    with pytest.raises(ValueError, match="vehicle"):
        estimate_trip_energy(trace, "car")
    with pytest.raises(VehicleError, match="vehicle.Kv: Field required"):
        estimate_trip_energy(trace, {"Km": 1.0})
    with pytest.raises(UnknownTerrainError, match="terrain 'gravel'"):
        estimate_trip_energy(trace, CAR, terrain="gravel")
    two = Vehicle(**{**CAR.model_dump(), "Kt": {"road": 210.0, "gravel": 480.0}})
    with pytest.raises(UnknownTerrainError, match="several Kt terrains"):
        estimate_trip_energy(trace, two)
    with pytest.raises(ValueError, match="payload_kg"):
        estimate_trip_energy(trace, CAR, payload_kg=-5.0)
    with pytest.raises(ValueError, match="at least 3"):
        estimate_trip_energy(Trace([0.0, 1.0], [0.0, 0.0], [0.0, 0.0]), CAR)
    with pytest.raises(ValueError, match="Trace"):
        estimate_trip_energy({"time_s": [1, 2, 3]}, CAR)
    with pytest.raises(ValueError, match="gnss_lag_s"):
        estimate_trip_energy(trace, CAR, gnss_lag_s=float("nan"))


def test_vehicle_json_fields_accepted():
    trace, _, _ = _trip(7, n=400)
    a = estimate_trip_energy(trace, CAR)
    b = estimate_trip_energy(trace, json.loads(CAR.model_dump_json()))
    assert_allclose(a.energy_wh, b.energy_wh, rtol=1e-12)
    # A vehicle with several terrains gives the same energy on the terrain named.
    two = Vehicle(**{**CAR.model_dump(), "Kt": {"gravel": 480.0, "road": 210.0}})
    c = estimate_trip_energy(trace, two, terrain="road")
    assert_allclose(c.energy_wh, a.energy_wh, rtol=1e-12)


def test_payload_and_terrain_reach_the_power():
    """The per-sample power of an estimate is battery_power of its own kinematics, with the
    payload and the terrain's Kt."""
    trace, _, _ = _trip(7, n=400)
    two = Vehicle(**{**CAR.model_dump(), "Kt": {"gravel": 480.0, "road": 210.0}})
    est = estimate_trip_energy(trace, two, terrain="gravel", payload_kg=300.0)
    p = battery_power(
        two, est.speed_mps, est.acceleration_mps2, est.slope_rad, 300.0, terrain="gravel"
    )
    assert_allclose(est.power_w, p, rtol=1e-12)
    light = estimate_trip_energy(trace, two, terrain="road")
    assert est.energy_wh > light.energy_wh


# ------------------------------------------------------------------------------ real data

TRAIN = ("001", "010", "016", "026", "060", "090")
SCORED = ("050", "074", "106")


@pytest.fixture(scope="module")
def real(motives_dir):
    from energy_model.calibration import calibrate
    from energy_model.io.motives import list_motives_trips, read_motives_trip

    files = list_motives_trips(motives_dir)
    train = [read_motives_trip(files[i]) for i in TRAIN]
    scored = [read_motives_trip(files[i]) for i in SCORED]
    return calibrate(train).vehicle, scored


@pytest.mark.parametrize("method", ["proposed", "unbiased", "can_speed"])
def test_real_trips_held_out(real, method):
    vehicle, scored = real
    for trace in scored:
        truth = float(trace.channels["power_w"].sum() / 3600.0)
        if method == "can_speed":
            est = estimate_trip_energy(trace, vehicle, method=method)
        else:
            bare = Trace(trace.time_s, trace.lat_deg, trace.lon_deg, trace.elevation_m)
            est = estimate_trip_energy(
                bare, vehicle, method=method, Q=2, acceleration_Q=5, gnss_lag_s=0.13,
                glitch_threshold=1.0,
            )  # fmt: skip
        assert accuracy_pct(est.energy_wh, truth) > 88.0, (trace.name, method, est.energy_wh)
        if method != "can_speed":
            # The glitch filter redistributes distance but keeps the path length.
            assert_allclose(est.distance_m, gnss_distance_m(trace), rtol=1e-3)


def test_real_distance_matches_manifest(motives_dir):
    from energy_model.io.motives import list_motives_trips, read_motives_manifest, read_motives_trip

    files = list_motives_trips(motives_dir)
    manifest = read_motives_manifest(motives_dir)
    for tid in SCORED:
        d = gnss_distance_m(read_motives_trip(files[tid]))
        assert_allclose(d, manifest[tid]["distance_m_gnss_1hz"], rtol=2e-3)


def test_speed_banded_acceleration_queue():
    trace, _, _ = _trip(8)
    inf = float("inf")
    same = gnss_kinematics(trace, Q=2, acceleration_Q=((8.0, 6), (inf, 6)))
    fixed6 = gnss_kinematics(trace, Q=2, acceleration_Q=6)
    assert np.array_equal(same.acceleration_mps2, fixed6.acceleration_mps2)
    banded = gnss_kinematics(trace, Q=2, acceleration_Q=((8.0, 4), (18.0, 6), (inf, 10)))
    k4 = gnss_kinematics(trace, Q=2, acceleration_Q=4)
    k10 = gnss_kinematics(trace, Q=2, acceleration_Q=10)
    v = banded.speed_mps
    assert np.any(v < 8) and np.any(v >= 18)
    assert np.array_equal(banded.acceleration_mps2[v < 8], k4.acceleration_mps2[v < 8])
    mid = (v >= 8) & (v < 18)
    assert np.array_equal(banded.acceleration_mps2[mid], fixed6.acceleration_mps2[mid])
    assert np.array_equal(banded.acceleration_mps2[v >= 18], k10.acceleration_mps2[v >= 18])
    for bad in (((8.0, 4),), ((8.0, 4), (5.0, 6), (inf, 8)), ((inf, 1),), "x"):
        with pytest.raises(ValueError, match="acceleration_Q"):
            gnss_kinematics(trace, acceleration_Q=bad)


def test_acceleration_queue_from_variance_target():
    from energy_model.kinematics import acceleration_sigma
    from energy_model.noise import estimate_position_noise

    trace, _, _ = _trip(9)
    k = gnss_kinematics(trace, Q=2, target_acceleration_variance=0.05, repair_glitches=False)
    # Recompute the noise on the same along-track grid and check the choice is the smallest.
    grid_s = np.interp(
        np.arange(trace.time_s[0], trace.time_s[-1] + 1),
        trace.time_s,
        k.distance_m,
    )
    noise = estimate_position_noise(grid_s, 1.0, max_window=12, degree=3)
    assert acceleration_sigma(noise, k.acceleration_Q, 1.0) ** 2 <= 0.05 * 1.05
    if k.acceleration_Q > 2:
        assert acceleration_sigma(noise, k.acceleration_Q - 1, 1.0) ** 2 > 0.05 * 0.95
    with pytest.raises(ValueError, match="target_acceleration_variance"):
        gnss_kinematics(trace, target_acceleration_variance=-1.0)


# ------------------------------------------------------- estimator against the true motion

HEAVY = Vehicle(
    Km=5.0e-4,
    Kv=0.40,
    Kt={"road": 300.0},
    mass_kg=2000.0,
    drivetrain_efficiency=0.9,
    regen_efficiency=0.7,
    auxiliary_power_w=500.0,
)


def _motion(profile, t):
    """True along-track distance [m], speed [m/s] and acceleration [m/s^2] at times ``t``."""
    if profile == "constant":
        return 5.0 * t, np.full_like(t, 5.0), np.zeros_like(t)
    # accelerating from 4 m/s at 0.05 m/s^2 (4 -> 19 m/s over 300 s)
    return 4.0 * t + 0.025 * t * t, 4.0 + 0.05 * t, np.full_like(t, 0.05)


def _true_energy_wh(profile, t0, t1):
    """Exact energy of the true motion through the vehicle model over [t0, t1] [Wh]
    (fine trapezoid at 100 Hz, independent of the estimator's sampling)."""
    tf = np.linspace(t0, t1, int((t1 - t0) * 100) + 1)
    _, v, a = _motion(profile, tf)
    return float(np.trapezoid(battery_power(HEAVY, v, a), tf) / 3600.0)


def _noisy_trace(profile, rate_hz, noise, seed, duration_s=300.0):
    from energy_model.studies.simulation import gauss_markov

    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    t = np.arange(int(round(duration_s / dt))) * dt
    s, _, _ = _motion(profile, t)
    heading = np.deg2rad(30.0)
    if noise == "white":
        err = 0.5 * rng.standard_normal((2, t.size))
    else:  # Gauss-Markov, 2 m std and 30 s correlation time, plus 0.3 m white
        err = np.array([gauss_markov(t.size, dt, 2.0, 30.0, rng) for _ in range(2)])
        err += 0.3 * rng.standard_normal((2, t.size))
    east = s * np.cos(heading) + err[0]
    north = s * np.sin(heading) + err[1]
    lat, lon, _ = enu_to_geodetic(east, north, origin=ORIGIN)
    return Trace(t, lat, lon)


@pytest.mark.parametrize("method", ["proposed", "unbiased"])
@pytest.mark.parametrize("noise", ["white", "gauss_markov"])
@pytest.mark.parametrize("rate_hz", [1.0, 5.0])
@pytest.mark.parametrize("profile", ["constant", "accelerating"])
def test_energy_against_true_motion(profile, rate_hz, noise, method):
    """Noisy positions of a 2 t vehicle: the default queues keep the acceleration noise out
    of the energy (the regeneration asymmetry does not let it cancel), and the chord-length
    bias of cross-track noise out of the distance."""
    trace = _noisy_trace(profile, rate_hz, noise, seed=int(rate_hz) + 7 * (noise == "white"))
    dt = 1.0 / rate_hz
    t_end = trace.time_s[-1] + dt
    truth = _true_energy_wh(profile, trace.time_s[0], t_end)
    est = estimate_trip_energy(trace, HEAVY, method=method)
    # The slow Gauss-Markov error is real apparent motion to any estimator (2 m over 30 s
    # moves the speed by ~0.1 m/s): a looser bound there (worst of 10 seeds: 96.7 %).
    floor = 98.0 if noise == "white" else 96.0
    assert accuracy_pct(est.energy_wh, truth) > floor, (est.energy_wh, truth)
    s_true = _motion(profile, trace.time_s[-1:])[0][0]
    assert_allclose(est.distance_m, s_true, rtol=0.01)
    assert_allclose(est.duration_s, t_end - trace.time_s[0], rtol=1e-12)
    assert_allclose(est.average_power_w, est.energy_wh * 3600.0 / est.duration_s, rtol=1e-12)


def test_acceleration_variance_target_bounds_the_bias():
    """The target solves A s^2 + B s = 1 % of the steady power; Monte Carlo of the power
    bias under that acceleration noise, at zero mean electrical power (the worst case of the
    regeneration split), stays at the budget."""
    from energy_model.trip_energy import acceleration_variance_target

    v = 5.0
    var = acceleration_variance_target(HEAVY, v)
    rng = np.random.default_rng(0)
    e = np.sqrt(var) * rng.standard_normal(400_000)
    # acceleration offset a0 that makes the mean electrical power zero at speed v
    M = HEAVY.mass_kg / HEAVY.drivetrain_efficiency
    f0 = HEAVY.Kv * v * v + HEAVY.kt()
    a0 = -f0 / M  # drive force zero: electrical power zero
    bias = np.mean(battery_power(HEAVY, v, a0 + e)) - battery_power(HEAVY, v, a0)
    budget = 0.01 * battery_power(HEAVY, v)
    assert_allclose(bias, budget, rtol=0.05)
    with pytest.raises(ValueError, match="speed_mps"):
        acceleration_variance_target(HEAVY, 0.0)


@pytest.mark.parametrize("rate_hz", [1.0, 5.0])
def test_constant_speed_end_samples_keep_the_power(rate_hz):
    """No noise, constant speed: every sample, the first and the last included, has the
    steady power (the last one used to drop to the standstill power), and the energy is that
    power times the covered time t[-1] - t[0] + dt."""
    dt = 1.0 / rate_hz
    t = np.arange(int(300 * rate_hz)) * dt
    lat, lon, _ = enu_to_geodetic(5.0 * t, np.zeros_like(t), origin=ORIGIN)
    est = estimate_trip_energy(Trace(t, lat, lon), HEAVY, Q=3, acceleration_Q=3)
    steady = battery_power(HEAVY, 5.0)
    assert_allclose(est.power_w, steady, rtol=1e-6)
    assert_allclose(est.duration_s, t[-1] - t[0] + dt, rtol=1e-12)
    assert_allclose(est.energy_wh, steady * (t[-1] - t[0] + dt) / 3600.0, rtol=1e-6)
    assert_allclose(est.average_power_w, steady, rtol=1e-6)


def test_sample_intervals_cover_the_trace():
    from energy_model.trip_energy import sample_intervals

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.5, 1.5, 50))
    w = sample_intervals(t)
    assert_allclose(w[:-1], np.diff(t), rtol=1e-12)
    assert_allclose(w.sum(), t[-1] - t[0] + np.median(np.diff(t)), rtol=1e-12)
    with pytest.raises(ValueError, match="time_s"):
        sample_intervals([1.0])


def test_stop_at_the_end_of_the_trace():
    """Cruise at 5 m/s, brake at 1 m/s^2 to rest, stand with the position held: the speed falls
    to 0 at the last fix (not at the last queue centre, nor held at the braking speed), and
    the braking keeps its deceleration up to the stop."""
    t = np.arange(130.0)
    v = np.clip(5.0 - np.maximum(t - 100.0, 0.0), 0.0, None)  # rest from t = 105 s
    s = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]))]
    lat, lon, _ = enu_to_geodetic(s, np.zeros_like(s), origin=ORIGIN)
    kin = gnss_kinematics(Trace(t, lat, lon), Q=4, acceleration_Q=4)
    assert np.all(kin.speed_mps[t >= 105] == 0.0)
    assert np.all(kin.acceleration_mps2[t >= 105] == 0.0)
    braking = (t >= 102) & (t <= 104)
    assert_allclose(kin.speed_mps[braking], v[braking], atol=0.6)
    assert_allclose(kin.acceleration_mps2[braking], -1.0, atol=0.35)


def test_rescale_kinematics_and_errors():
    from energy_model.kinematics import rescale_kinematics

    trace, _, _ = _trip(0, n=400)
    kin = gnss_kinematics(trace)
    assert rescale_kinematics(kin, 1.0) is kin
    half = rescale_kinematics(kin, 0.98)
    assert_allclose(half.speed_mps, 0.98 * kin.speed_mps)
    assert_allclose(half.acceleration_mps2, 0.98 * kin.acceleration_mps2)
    assert_allclose(half.distance_m, 0.98 * kin.distance_m)
    assert_allclose(half.slope_rad, kin.slope_rad)
    assert_allclose(half.time_s, kin.time_s)
    for bad in (0.0, -1.0, 2.5, float("nan")):
        with pytest.raises(ValueError, match="speed_scale"):
            rescale_kinematics(kin, bad)
    with pytest.raises(ValueError, match="speed_scale"):
        estimate_trip_energy(trace, CAR, method="can_speed", speed_scale=0.98)
    est = estimate_trip_energy(trace, CAR, speed_scale=0.98)
    direct = estimate_trip_energy(trace, CAR)
    assert est.distance_m == pytest.approx(0.98 * direct.distance_m)


def test_speed_scale_of_a_low_reading_on_board_speed():
    """Simulate, calibrate, recover: an on-board speed reading 2 % low makes the calibrated
    parameters refer to its scale; the calibration's gnss_speed_scale recovers the 0.98 and
    mapping GNSS speeds with it predicts a new trip's energy better than leaving them."""
    from dataclasses import replace as dc_replace

    from energy_model.calibration import calibrate

    def low_reading(trace):
        ch = dict(trace.channels)
        ch["speed_mps"] = 0.98 * ch["speed_mps"]
        return dc_replace(trace, channels=ch)

    train = [low_reading(_trip(seed, n=1200)[0]) for seed in (10, 11, 12, 13)]
    cal = calibrate(train, mass_kg=CAR.mass_kg)
    assert_allclose(cal.gnss_speed_scale, 0.98, rtol=5e-3)
    assert cal.to_dict()["gnss_speed_scale"] == cal.gnss_speed_scale
    trace, truth, _ = _trip(14, n=1200)
    scaled = estimate_trip_energy(trace, cal.vehicle, speed_scale=cal.gnss_speed_scale)
    plain = estimate_trip_energy(trace, cal.vehicle)
    assert abs(scaled.energy_wh / truth - 1) < abs(plain.energy_wh / truth - 1)
    assert accuracy_pct(scaled.energy_wh, truth) > 98.0
    # GNSS-based calibrations have no on-board scale to map onto.
    assert calibrate(train[:2], mass_kg=CAR.mass_kg, speed_source="gnss").gnss_speed_scale is None
