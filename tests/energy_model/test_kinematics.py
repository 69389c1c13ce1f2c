"""GNSS kinematics pipeline: one projection per estimate, stages equal to a recomputation.

The reference below recomputes every step straight from the trace (its own projection for
the direction of motion, another for the distances, another for the path length), as the
pipeline did before its stages shared one :class:`energy_model.kinematics.LocalTrack`; the
staged pipeline must give the same numbers (rtol 1e-12).
"""

from __future__ import annotations

from unittest import mock

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.ndimage import median_filter

import energy_model.kinematics as kinematics
from energy_model.acceleration import acceleration_series
from energy_model.gnss import enu_to_geodetic, geodetic_to_enu
from energy_model.grade import grade_from_elevation
from energy_model.kinematics import (
    AlongTrack,
    LocalTrack,
    along_track,
    along_track_kinematics,
    gnss_distance_m,
    gnss_kinematics,
    project_trace,
    velocity_queue,
)
from energy_model.noise import auto_queue_size, estimate_position_noise
from energy_model.trace import Trace
from energy_model.trip_energy import (
    acceleration_variance_target,
    energy_from_kinematics,
    estimate_trip_energy,
)
from energy_model.vehicle import Vehicle
from energy_model.velocity import velocity_series

ORIGIN = (45.2, 7.6, 0.0)
CAR = Vehicle(
    Km=5.4e-4,
    Kv=0.40,
    Kt={"road": 210.0},
    mass_kg=1919.0,
    drivetrain_efficiency=0.95,
    regen_efficiency=0.9,
    auxiliary_power_w=590.0,
)


def _trace(rate_hz, n, sigma_m, seed, *, speed_mps=9.0, hold_end=0, elevation=True):
    """A curved drive with white position noise; ``hold_end`` rows repeat the last fix."""
    rng = np.random.default_rng(seed)
    t = 100.0 + np.arange(n) / rate_hz
    x = t - t[0]
    v = speed_mps + 0.4 * speed_mps * np.sin(2 * np.pi * x / 60.0)
    heading = 0.6 * np.sin(2 * np.pi * x / 200.0)
    dt = 1.0 / rate_hz
    east = np.cumsum(v * np.cos(heading)) * dt + rng.normal(0.0, sigma_m, n)
    north = np.cumsum(v * np.sin(heading)) * dt + rng.normal(0.0, sigma_m, n)
    if hold_end:
        east[-hold_end:] = east[-hold_end - 1]
        north[-hold_end:] = north[-hold_end - 1]
    lat, lon, _ = enu_to_geodetic(east, north, origin=ORIGIN)
    z = np.round(20.0 * np.sin(2 * np.pi * x / 300.0)) if elevation else None
    speed = np.abs(v + rng.normal(0.0, 0.2, n))
    return Trace(t, lat, lon, elevation_m=z, channels={"speed_mps": speed}, name=f"d{seed}")


TRACES = {
    "1 Hz car, held end": lambda: _trace(1.0, 400, 1.0, 0, hold_end=6),
    "1 Hz car, flat": lambda: _trace(1.0, 300, 0.5, 1, elevation=False),
    "1 Hz car, chords": lambda: _trace(1.0, 300, 0.1, 3),
    "5 Hz slow (secant)": lambda: _trace(5.0, 600, 0.5, 2, speed_mps=1.0),
}


# ------------------------------------------------------------------ straightforward recomputation


def _enu(trace, idx):
    east, north, _ = geodetic_to_enu(trace.lat_deg[idx], trace.lon_deg[idx])
    return east, north


def _reference(trace, *, Q=None, Qa=None, lag=0.0, repair=None, threshold=3.0):
    """Speed, acceleration, distance, slope, Q and noise, every step from the trace itself."""
    t = trace.time_s
    n = t.size
    dt = float(np.median(np.diff(t)))
    moved = (np.diff(trace.lat_deg) != 0) | (np.diff(trace.lon_deg) != 0)
    idx = np.flatnonzero(np.r_[True, moved])
    # direction of motion: a projection of its own
    east, north = _enu(trace, idx)
    span = 0
    if idx.size >= 15:
        xy = np.column_stack([east, north])
        sigma = estimate_position_noise(xy, dt, max_window=min(12, idx.size // 3), degree=2)
        need = 20.0 * sigma.sigma_white_m
        chords = np.hypot(np.diff(east), np.diff(north))
        if np.median(chords[chords > 0]) < need:
            span = 25
            for h in range(1, 26):
                sec = np.hypot(
                    east[2 * h + 1 :] - east[: -2 * h - 1], north[2 * h + 1 :] - north[: -2 * h - 1]
                )
                sec = sec[sec > 0]
                if sec.size and np.median(sec) >= need:
                    span = h
                    break
    # distances: another projection
    east, north = _enu(trace, idx)
    de, dn = np.diff(east), np.diff(north)
    if span == 0:
        s_fix = np.r_[0.0, np.cumsum(np.hypot(de, dn))]
    else:
        k = np.arange(idx.size - 1)
        hi, lo = np.minimum(k + 1 + span, idx.size - 1), np.maximum(k - span, 0)
        ue, un = east[hi] - east[lo], north[hi] - north[lo]
        s_fix = np.r_[0.0, np.cumsum((de * ue + dn * un) / np.hypot(ue, un))]
    t_fix = t[idx] - lag
    m = int(np.floor((t_fix[-1] - t_fix[0]) / dt)) + 1
    grid = t_fix[0] + dt * np.arange(m)
    s = np.interp(grid, t_fix, s_fix)
    if repair is None:
        repair = dt >= 1.0 - 1e-6
    if repair:
        u = np.diff(s)
        med = median_filter(u, size=5, mode="nearest")
        mad = median_filter(np.abs(u - med), size=5, mode="nearest")
        fixed = np.where(np.abs(u - med) > np.maximum(threshold * 1.4826 * mad, 0.5), med, u)
        s = np.r_[0.0, np.cumsum(fixed * (u.sum() / fixed.sum()))]
    noise = estimate_position_noise(s, dt, max_window=min(12, m - 1))
    if Q is None:
        Q = auto_queue_size(s, dt, 1.0, max_window=min(12, m - 1))[0]
    Q = min(Q, m - 1)
    Qa = min(max(Q, 2) if Qa is None else Qa, m - 1)
    inside = (t >= t_fix[0] - 1e-9) & (t <= t_fix[-1] + 1e-9)
    stops = idx[-1] < n - 1

    def at_trace(series, q):
        c, vals = grid[q:] - q * dt / 2.0, series[q:]
        return np.where(inside, np.interp(t, c, vals, left=vals[0], right=vals[-1]), 0.0), c[-1]

    v = velocity_series(s, dt, Q)
    speed, c_last = at_trace(v, Q)
    if stops and t_fix[-1] > c_last:
        tail = (t > c_last) & inside
        speed[tail] = v[-1] * (t_fix[-1] - t[tail]) / (t_fix[-1] - c_last)
    speed = np.maximum(speed, 0.0)
    acc = at_trace(acceleration_series(s, dt, Qa), Qa)[0]
    if stops:
        acc[t >= t_fix[-1] - 1e-9] = 0.0
    dist = np.maximum.accumulate(np.interp(t, grid, s))
    if trace.elevation_m is None:
        slope = np.zeros(n)
    else:
        slope = grade_from_elevation(dist, trace.elevation_m, window_m=100.0)
    # path length: a third projection
    east, north = _enu(trace, idx)
    length = float(np.hypot(np.diff(east), np.diff(north)).sum())
    return {
        "speed_mps": speed,
        "acceleration_mps2": acc,
        "distance_m": dist,
        "slope_rad": slope,
        "Q": Q,
        "acceleration_Q": Qa,
        "noise_sigma_m": noise.sigma_white_m,
        "length_m": length,
    }


def _assert_equal_to_reference(kin, ref):
    for name in ("speed_mps", "acceleration_mps2", "distance_m", "slope_rad"):
        assert_allclose(getattr(kin, name), ref[name], rtol=1e-12, atol=1e-12, err_msg=name)
    assert (kin.Q, kin.acceleration_Q) == (ref["Q"], ref["acceleration_Q"])
    assert_allclose(kin.noise_sigma_m, ref["noise_sigma_m"], rtol=1e-12)


@pytest.mark.parametrize("name", TRACES)
def test_pipeline_equals_a_straightforward_recomputation(name):
    trace = TRACES[name]()
    ref = _reference(trace)
    _assert_equal_to_reference(gnss_kinematics(trace), ref)
    track = project_trace(trace)
    _assert_equal_to_reference(gnss_kinematics(track), ref)
    assert_allclose(gnss_distance_m(track), ref["length_m"], rtol=1e-12)
    assert_allclose(gnss_distance_m(trace), ref["length_m"], rtol=1e-12)


@pytest.mark.parametrize("name", TRACES)
def test_one_along_track_serves_every_queue(name):
    """The stages reused across settings (as the validation study does) equal fresh runs."""
    trace = TRACES[name]()
    track = project_trace(trace)
    for lag, repair in ((0.0, None), (0.13, False), (0.13, True)):
        along = along_track(track, gnss_lag_s=lag, repair_glitches=repair)
        for Q, Qa in ((None, None), (2, 4), (5, 10), (1, 2)):
            kin = along_track_kinematics(along, Q=Q, acceleration_Q=Qa)
            _assert_equal_to_reference(kin, _reference(trace, Q=Q, Qa=Qa, lag=lag, repair=repair))
            fresh = gnss_kinematics(
                trace, Q=Q, acceleration_Q=Qa, gnss_lag_s=lag, repair_glitches=repair
            )
            for field in ("speed_mps", "acceleration_mps2", "distance_m", "slope_rad"):
                assert_allclose(getattr(kin, field), getattr(fresh, field), rtol=1e-12)


@pytest.mark.parametrize("method", ["proposed", "unbiased", "two_point"])
@pytest.mark.parametrize("name", TRACES)
def test_trip_energy_equals_the_recomputed_estimate(name, method):
    trace = TRACES[name]()
    est = estimate_trip_energy(trace, CAR, method=method)
    Q, Qa, target = (1, 2, None) if method == "two_point" else (None, None, None)
    if method != "two_point":
        ref_len = _reference(trace)["length_m"]
        span = float(trace.time_s[-1] - trace.time_s[0])
        target = acceleration_variance_target(CAR, ref_len / span)
        kin = gnss_kinematics(trace, target_acceleration_variance=target)
    else:
        kin = gnss_kinematics(trace, Q=Q, acceleration_Q=Qa)
    expected = energy_from_kinematics(kin, CAR, method)
    assert_allclose(est.energy_wh, expected.energy_wh, rtol=1e-12)
    assert_allclose(est.power_w, expected.power_w, rtol=1e-12, atol=1e-9)


# ------------------------------------------------------------------ one projection per estimate


def _spy():
    return mock.patch.object(kinematics, "geodetic_to_enu", wraps=geodetic_to_enu)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"method": "unbiased"},
        {"method": "two_point"},
        {"q_reference": "speed_mps"},
        {"acceleration_Q": 6},
        {"speed_scale": 0.99},
    ],
)
def test_an_estimate_projects_the_trace_once(kwargs):
    trace = TRACES["1 Hz car, held end"]()
    with _spy() as spy:
        estimate_trip_energy(trace, CAR, **kwargs)
    assert spy.call_count == 1


def test_stages_project_only_a_trace_not_a_track():
    trace = TRACES["5 Hz slow (secant)"]()
    with _spy() as spy:
        track = project_trace(trace)
        assert spy.call_count == 1
        gnss_kinematics(track)
        gnss_distance_m(track)
        along_track_kinematics(along_track(track, repair_glitches=True), Q=3)
        assert spy.call_count == 1
        gnss_kinematics(trace)
        assert spy.call_count == 2
    with _spy() as spy:
        estimate_trip_energy(trace, CAR, method="can_speed")
    assert spy.call_count == 0


# ------------------------------------------------------------------ stage types and errors


def test_stage_results():
    trace = TRACES["1 Hz car, held end"]()
    track = project_trace(trace)
    assert isinstance(track, LocalTrack)
    assert track.n_fixes == len(trace) - 6
    assert track.east_m[0] == 0.0 and track.north_m[0] == 0.0
    along = along_track(track, gnss_lag_s=0.13)
    assert isinstance(along, AlongTrack) and along.moving
    assert_allclose(along.fix_time_s, trace.time_s[track.fix_index] - 0.13)
    assert along.distance_m.shape == along.grid_time_s.shape
    Q, rule = velocity_queue(along)
    kin = along_track_kinematics(along)
    assert (Q, rule) == (kin.Q, kin.q_rule) == (kin.Q, "noise")
    assert velocity_queue(along, Q=4) == (4, "given")
    Q_ref, rule = velocity_queue(along, q_reference="speed_mps")
    assert rule == "reference"
    assert along_track_kinematics(along, q_reference="speed_mps").Q == Q_ref


def test_a_trace_that_never_moves():
    t = np.arange(20.0)
    trace = Trace(t, np.full(20, 45.0), np.full(20, 7.0))
    along = along_track(project_trace(trace))
    assert not along.moving and along.noise is None and along.grid_time_s.size == 0
    assert velocity_queue(along) == (1, "none")
    assert velocity_queue(along, Q=3) == (3, "given")
    kin = along_track_kinematics(along)
    assert kin.q_rule == "none" and not kin.speed_mps.any() and kin.n_fixes == 1
    assert gnss_distance_m(trace) == 0.0


def test_errors_name_the_argument():
    trace = TRACES["1 Hz car, flat"]()
    along = along_track(trace)
    with pytest.raises(ValueError, match="trace must be an energy_model.trace.Trace"):
        project_trace(np.zeros(3))
    with pytest.raises(ValueError, match="at least 3"):
        project_trace(Trace(np.arange(2.0), np.zeros(2), np.zeros(2)))
    with pytest.raises(ValueError, match="gnss_lag_s"):
        along_track(trace, gnss_lag_s=20.0)
    with pytest.raises(ValueError, match="glitch_threshold"):
        along_track(project_trace(trace), glitch_threshold=0.0)
    with pytest.raises(ValueError, match="Q must be an integer"):
        velocity_queue(along, Q=0)
    with pytest.raises(ValueError, match="q_reference must name"):
        velocity_queue(along, q_reference="nope")
    with pytest.raises(ValueError, match="acceleration_Q"):
        along_track_kinematics(along, acceleration_Q=1)
    with pytest.raises(ValueError, match="too short a time"):
        along_track(Trace(np.arange(3.0), [45.0, 45.00001, 45.00002], [7.0, 7.0, 7.0]))
