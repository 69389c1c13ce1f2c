"""GNSS preprocessing: ENU against a closed-form WGS84 computation, trimming, resampling, PCA,
ground speed under noise by Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from energy_model.gnss import (
    enu_to_geodetic,
    geodetic_to_enu,
    ground_speed,
    principal_direction,
    project_principal,
    resample,
    synchronise,
    trim_stages,
)

A = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)


def _ecef(lat_deg, lon_deg, h):
    """Closed-form WGS84 geodetic -> ECEF, independent of pyproj."""
    phi, lam = np.radians(lat_deg), np.radians(lon_deg)
    n = A / np.sqrt(1.0 - E2 * np.sin(phi) ** 2)
    return np.stack(
        [
            (n + h) * np.cos(phi) * np.cos(lam),
            (n + h) * np.cos(phi) * np.sin(lam),
            (n * (1.0 - E2) + h) * np.sin(phi),
        ]
    )


def _enu_closed_form(lat, lon, h, lat0, lon0, h0):
    d = _ecef(lat, lon, h) - _ecef(np.array(lat0), np.array(lon0), np.array(h0))[:, None]
    phi, lam = np.radians(lat0), np.radians(lon0)
    e = -np.sin(lam) * d[0] + np.cos(lam) * d[1]
    n = -np.sin(phi) * np.cos(lam) * d[0] - np.sin(phi) * np.sin(lam) * d[1] + np.cos(phi) * d[2]
    u = np.cos(phi) * np.cos(lam) * d[0] + np.cos(phi) * np.sin(lam) * d[1] + np.sin(phi) * d[2]
    return e, n, u


@pytest.mark.parametrize(
    "lat0, lon0", [(-33.035, -71.595), (51.5, -0.12), (0.0, 0.0), (69.6, 18.9), (-45.0, 170.0)]
)
def test_enu_matches_closed_form_to_millimetres(lat0, lon0):
    rng = np.random.default_rng(1)
    # points over a few kilometres around the first fix
    lat = lat0 + np.concatenate([[0.0], rng.uniform(-0.03, 0.03, 200)])
    lon = lon0 + np.concatenate([[0.0], rng.uniform(-0.03, 0.03, 200)])
    h = 20.0 + np.concatenate([[0.0], rng.uniform(-50, 150, 200)])
    e, n, u = geodetic_to_enu(lat, lon, h)
    e2, n2, u2 = _enu_closed_form(lat, lon, h, lat0, lon0, 20.0)
    assert np.max(np.hypot(e2, n2)) > 2000.0  # really a few km
    assert_allclose(e, e2, atol=1e-3)
    assert_allclose(n, n2, atol=1e-3)
    assert_allclose(u, u2, atol=1e-3)
    assert e[0] == 0.0 and n[0] == 0.0 and u[0] == 0.0


def test_enu_known_small_offsets():
    # one arc-second of latitude at the equator is about 30.7 m; east is zero.
    e, n, u = geodetic_to_enu([0.0, 1.0 / 3600.0], [0.0, 0.0])
    assert_allclose(e[1], 0.0, atol=1e-9)
    assert_allclose(n[1], 30.715, atol=0.01)


def test_enu_explicit_origin_and_roundtrip():
    origin = (-33.035, -71.595, 30.0)
    rng = np.random.default_rng(2)
    east = rng.uniform(-3000, 3000, 50)
    north = rng.uniform(-3000, 3000, 50)
    up = rng.uniform(-10, 10, 50)
    lat, lon, h = enu_to_geodetic(east, north, up, origin=origin)
    e, n, u = geodetic_to_enu(lat, lon, h, origin=origin)
    assert_allclose(e, east, atol=1e-6)
    assert_allclose(n, north, atol=1e-6)
    assert_allclose(u, up, atol=1e-6)


def test_enu_scalar_equals_vector():
    lat = np.array([10.0, 10.001, 10.002])
    lon = np.array([20.0, 20.002, 20.001])
    e, n, _ = geodetic_to_enu(lat, lon, origin=(10.0, 20.0))
    for i in range(3):
        es, ns, _ = geodetic_to_enu(lat[i], lon[i], origin=(10.0, 20.0))
        assert_allclose([es, ns], [e[i], n[i]], atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(lat_deg=[91.0, 0.0], lon_deg=[0.0, 0.0]), "lat_deg"),
        (dict(lat_deg=[10.0, np.nan], lon_deg=[0.0, 0.0]), "lat_deg"),
        (dict(lat_deg=[10.0, 10.0], lon_deg=[0.0, 181.0]), "lon_deg"),
        (dict(lat_deg=[10.0, 10.0], lon_deg=[0.0, 0.0], height_m=[0.0]), "height_m"),
        (dict(lat_deg=[10.0, 10.0], lon_deg=[0.0, 0.0], origin=(95.0, 0.0)), "origin"),
    ],
)
def test_enu_bad_input(kwargs, word):
    with pytest.raises(ValueError, match=word):
        geodetic_to_enu(**kwargs)


def test_trim_stages_drops_leading_and_trailing_slow_segments():
    v = np.array([0.0, 0.1, 0.3, 0.5, 0.6, 0.35, 0.6, 0.5, 0.2, 0.0])
    s = trim_stages(v, 0.4)
    assert s == slice(3, 8)
    kept = v[s]
    assert kept[0] >= 0.4 and kept[-1] >= 0.4
    assert 0.35 in kept  # a slow sample inside the run is kept


def test_trim_stages_bad_input():
    with pytest.raises(ValueError, match="reference_speed_mps"):
        trim_stages([0.1, np.nan])
    with pytest.raises(ValueError, match="threshold_mps"):
        trim_stages([0.1, 0.5], -1.0)
    with pytest.raises(ValueError, match="never reaches"):
        trim_stages([0.1, 0.2], 0.4)


def test_resample_linear_is_exact_on_lines_and_vector_columns():
    t = np.linspace(0.0, 10.0, 2001)
    x = np.column_stack([3.0 * t + 1.0, -2.0 * t])
    tn = np.arange(0.0, 10.0, 0.2)
    y = resample(t, x, tn)
    assert_allclose(y[:, 0], 3.0 * tn + 1.0, atol=1e-12)
    assert_allclose(y[:, 1], -2.0 * tn, atol=1e-12)
    assert_allclose(resample(t, x[:, 0], tn), y[:, 0])


@pytest.mark.parametrize(
    "time_s, word",
    [
        ([0.0, 2.0, 1.0], "time_s"),
        ([0.0, 1.0, 1.0], "repeated"),
        ([0.0, np.nan, 2.0], "time_s"),
    ],
)
def test_resample_bad_times(time_s, word):
    with pytest.raises(ValueError, match=word):
        resample(time_s, [0.0, 1.0, 2.0], [0.5])


def test_resample_refuses_extrapolation():
    with pytest.raises(ValueError, match="new_time_s"):
        resample([0.0, 1.0], [0.0, 1.0], [1.5])


def test_synchronise_adopts_slowest_rate_and_common_span():
    t5 = np.arange(0.0, 20.0, 0.2)  # 5 Hz
    t200 = np.arange(-1.0, 19.0, 0.005)  # 200 Hz, starts earlier, ends earlier
    t1 = np.arange(0.5, 30.0, 1.0)  # 1 Hz: the slowest
    t, out = synchronise({"gnss": (t5, 2.0 * t5), "ref": (t200, np.sin(t200)), "elec": (t1, t1**2)})
    assert_allclose(np.diff(t), 1.0)
    assert t[0] >= 0.0 and t[-1] <= t200[-1]
    assert_allclose(out["gnss"], 2.0 * t, atol=1e-12)
    assert_allclose(out["elec"], t**2)
    assert_allclose(out["ref"], np.sin(t), atol=1e-4)


def test_synchronise_bad_input():
    with pytest.raises(ValueError, match="streams"):
        synchronise({})
    with pytest.raises(ValueError, match="overlap"):
        synchronise({"a": ([0.0, 1.0], [0.0, 1.0]), "b": ([2.0, 3.0], [0.0, 1.0])})


@settings(max_examples=40, deadline=None)
@given(
    angle=st.floats(0.0, 2.0 * np.pi),
    speed=st.floats(0.1, 5.0),
    n=st.integers(5, 200),
)
def test_project_principal_recovers_distance_along_a_line(angle, speed, n):
    t = np.arange(n) * 0.2
    u = np.array([np.cos(angle), np.sin(angle)])
    x = 5.0 + np.outer(speed * t, u)
    s = project_principal(x)
    assert_allclose(s, speed * t, atol=1e-9 * max(1.0, speed * t[-1]))
    assert principal_direction(x) @ u > 0.999999


def test_project_principal_with_noise_is_positive_motion():
    rng = np.random.default_rng(3)
    t = np.arange(500) * 0.2
    x = np.outer(-0.8 * t, [0.6, 0.8]) + rng.normal(0, 0.5, (500, 2))
    s = project_principal(x)
    assert s[-1] > 70.0
    slope = np.polyfit(t, s, 1)[0]
    assert_allclose(slope, 0.8, rtol=0.02)


def test_project_principal_bad_input():
    with pytest.raises(ValueError, match="positions"):
        project_principal(np.array([[0.0, np.nan], [1.0, 1.0]]))
    with pytest.raises(ValueError, match="positions"):
        project_principal(np.zeros(5))


@pytest.mark.parametrize("speed, sigma", [(1.0, 0.2), (0.4, 0.1), (2.0, 0.5), (0.9, 0.3)])
def test_ground_speed_bias_corrected_monte_carlo(speed, sigma):
    rng = np.random.default_rng(4)
    m = 400_000
    heading = 0.7
    ve = speed * np.cos(heading) + rng.normal(0, sigma, m)
    vn = speed * np.sin(heading) + rng.normal(0, sigma, m)
    raw = ground_speed(ve, vn)
    corr = ground_speed(ve, vn, sigma)
    sq = ground_speed(ve, vn, sigma, method="square")
    se = sigma / np.sqrt(m)
    raw_bias = raw.mean() - speed
    # the raw norm is biased upwards by about sigma^2 / (2 v) (Rice mean)
    assert raw_bias > 0.8 * sigma**2 / (2 * speed)
    # corrected: the remaining bias is O(sigma^4 / v^3) and far below the raw bias
    assert abs(corr.mean() - speed) < 4 * se + 0.6 * sigma**4 / speed**3
    assert abs(corr.mean() - speed) < 0.25 * raw_bias
    # square method: E[speed^2] is unbiased (no clipping at these signal-to-noise ratios)
    assert abs(np.mean(sq**2) - speed**2) < 4 * np.std(sq**2) / np.sqrt(m)
    # and the corrected speed's error has std close to sigma (the along-track noise)
    assert_allclose(corr.std(), sigma, rtol=0.05)


def test_ground_speed_scalar_and_bad_input():
    assert_allclose(ground_speed(3.0, 4.0), 5.0)
    assert_allclose(ground_speed(3.0, 4.0, 1.0), np.sqrt(24.0))
    assert ground_speed(0.1, 0.0, 1.0) == 0.0
    with pytest.raises(ValueError, match="sigma_v"):
        ground_speed([1.0], [1.0], -0.1)
    with pytest.raises(ValueError, match="velocity_east"):
        ground_speed([np.nan], [1.0])
    with pytest.raises(ValueError, match="method"):
        ground_speed([1.0], [1.0], 0.1, method="median")


def test_turning_path_per_axis_velocity_and_corrected_ground_speed():
    """A circle of radius 20 m at 1 m/s with white position noise: the norm of the per-axis
    velocity is biased upwards by about sigma_v^2 / (2 v); the corrected ground speed is not."""
    from energy_model.gnss import planar_velocity
    from energy_model.velocity import velocity_std

    rng = np.random.default_rng(5)
    dt, n, radius, speed, sigma_x, Q = 0.2, 40_000, 20.0, 1.0, 0.3, 5
    theta = speed / radius * np.arange(n) * dt
    truth = radius * np.column_stack([np.cos(theta), np.sin(theta)])
    ve, vn = planar_velocity(truth + rng.normal(0, sigma_x, (n, 2)), dt, Q)
    sigma_v = velocity_std(sigma_x, dt, Q)
    raw = ground_speed(ve[Q:], vn[Q:])
    corr = ground_speed(ve[Q:], vn[Q:], sigma_v)
    assert raw.mean() - speed > 0.7 * sigma_v**2 / (2 * speed)
    assert abs(corr.mean() - speed) < 0.015
    # noise-free: the per-axis slope follows the circle (chord effect only)
    ve0, vn0 = planar_velocity(truth, dt, Q)
    assert_allclose(ground_speed(ve0[Q:], vn0[Q:]), speed, rtol=1e-3)


def test_planar_velocity_bad_input():
    from energy_model.gnss import planar_velocity

    with pytest.raises(ValueError, match="positions_en"):
        planar_velocity(np.zeros((10, 3)), 0.2, 2)


@settings(max_examples=40, deadline=None)
@given(
    lat0=st.floats(-85.0, 85.0),
    lon0=st.floats(-179.0, 179.0),
    east=st.floats(-5000.0, 5000.0),
    north=st.floats(-5000.0, 5000.0),
    up=st.floats(-100.0, 100.0),
)
def test_enu_roundtrip_property(lat0, lon0, east, north, up):
    origin = (lat0, lon0, 10.0)
    lat, lon, h = enu_to_geodetic([east], [north], [up], origin=origin)
    e, n, u = geodetic_to_enu(lat, lon, h, origin=origin)
    assert_allclose([e[0], n[0], u[0]], [east, north, up], atol=1e-5)
    e2, n2, u2 = _enu_closed_form(lat, lon, h, lat0, lon0, 10.0)
    assert_allclose([e[0], n[0], u[0]], [e2[0], n2[0], u2[0]], atol=1e-3)
