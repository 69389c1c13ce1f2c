"""From positions to power: IPC series, average power, power_from_positions, Eq. 5.1."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

import energy_model
from energy_model.consumption import (
    PowerEstimate,
    accuracy_pct,
    average_power,
    ipc_series,
    power_from_positions,
)
from energy_model.statistics import power_bias
from energy_model.tractive import TractiveModel
from energy_model.velocity import queue_size, velocity_std, weights_variance_factor

MODEL = TractiveModel(Km=0.848, Kv=1.698, Kt=8.98)


def test_ipc_series_is_eq_3_2_per_sample():
    v = np.array([0.0, 0.39, 0.96, 2.0])
    assert_allclose(ipc_series(MODEL, v), MODEL.power(v), rtol=0)
    assert isinstance(ipc_series(MODEL, 0.5), float)
    with pytest.raises(ValueError, match="speed"):
        ipc_series(MODEL, [1.0, float("nan")])
    with pytest.raises(ValueError, match="model"):
        ipc_series("model", [1.0])


def test_average_power_uniform_and_time_weighted():
    p = np.array([10.0, 20.0, 30.0, 40.0])
    assert average_power(p) == 25.0
    # uniform times: the trapezoid mean of a linear ramp equals its mean
    assert_allclose(average_power(p, [0.0, 1.0, 2.0, 3.0]), 25.0)
    # irregular: a long dwell at 10 W dominates; exact integral of the piecewise-linear power
    t = np.array([0.0, 9.0, 10.0, 11.0])
    expected = (9 * 15.0 + 1 * 25.0 + 1 * 35.0) / 11.0
    assert_allclose(average_power(p, t), expected, rtol=1e-15)
    # a constant power is its own average whatever the sampling
    t = np.cumsum(np.random.default_rng(0).uniform(0.01, 3.0, 50))
    assert_allclose(average_power(np.full(50, 73.5), t), 73.5, rtol=1e-14)


@pytest.mark.parametrize(
    "args, name",
    [
        (([],), "power_w"),
        (([1.0, float("nan")],), "power_w"),
        (([[1.0, 2.0]],), "power_w"),
        (([1.0, 2.0], [0.0]), "time_s"),
        (([1.0, 2.0], [1.0, 1.0]), "time_s"),
        (([1.0, 2.0, 3.0], [0.0, 2.0, 1.0]), "time_s"),
        (([1.0, 2.0], [0.0, float("inf")]), "time_s"),
        (([1.0], [0.0]), "time_s"),
    ],
)
def test_average_power_bad_input(args, name):
    with pytest.raises(ValueError, match=name):
        average_power(*args)


@pytest.mark.parametrize("method", ["proposed", "two_point", "unbiased"])
@pytest.mark.parametrize("speed", [0.39, 0.96, 3.0])
def test_noise_free_constant_speed_is_exact(method, speed):
    dt = 0.2
    x = 12.0 + speed * dt * np.arange(300)
    kwargs = {"sigma_x": 0.0} if method == "unbiased" else {}
    result = power_from_positions(
        MODEL, x, dt, None if method == "two_point" else 7, method=method, **kwargs
    )
    assert isinstance(result, PowerEstimate)
    assert result.method == method
    assert result.Q == (1 if method == "two_point" else 7)
    assert_allclose(result.speed_mps, speed, rtol=1e-9)
    assert_allclose(result.average_power_w, MODEL.power(speed), rtol=1e-9)
    assert result.power_w.shape == x.shape


def test_direction_is_oriented_and_2d_uses_the_norm():
    dt, speed = 0.2, 0.96
    s = speed * dt * np.arange(200)
    backwards = power_from_positions(MODEL, -s, dt, 5)
    assert_allclose(backwards.speed_mps, speed, rtol=1e-9)
    heading = np.deg2rad(30.0)
    xy = np.column_stack([s * math.cos(heading), s * math.sin(heading)])
    planar = power_from_positions(MODEL, xy, dt, 5)
    assert_allclose(planar.speed_mps, speed, rtol=1e-9)
    assert_allclose(planar.average_power_w, MODEL.power(speed), rtol=1e-9)


def test_queue_from_sigma_x_is_algorithm_1():
    x = 0.2 * 0.96 * np.arange(100)
    result = power_from_positions(MODEL, x, 0.2, sigma_x=1.12)
    assert result.Q == queue_size(1.12, 0.2) == 7
    assert_allclose(result.sigma_v_mps, velocity_std(1.12, 0.2, 7))


def test_monte_carlo_proposed_is_biased_unbiased_is_not():
    """Straight line at constant speed with i.i.d. Gaussian position noise.

    Per sample, vh ~ N(v, sigma_v^2) with sigma_v = sx*sqrt(Phi^T Phi)/dt, so the mean
    proposed power is P(v) + B (Eq. 3.4) and the unbiased one P(v). The path averages of
    independent repetitions give the standard error."""
    rng = np.random.default_rng(2024)
    dt, sx, speed, n, reps = 0.2, 1.12, 0.96, 4000, 200
    Q = queue_size(sx, dt)
    truth = MODEL.power(speed)
    sigma_v = sx * math.sqrt(weights_variance_factor(Q)) / dt
    track = speed * dt * np.arange(n)
    proposed, unbiased, two_point = [], [], []
    for _ in range(reps):
        x = track + rng.normal(0.0, sx, n)
        # drop the head (shorter queues have a larger variance) by scoring samples >= Q
        proposed.append(power_from_positions(MODEL, x, dt, Q).power_w[Q:].mean())
        unbiased.append(
            power_from_positions(MODEL, x, dt, Q, method="unbiased", sigma_x=sx).power_w[Q:].mean()
        )
        two_point.append(power_from_positions(MODEL, x, dt, method="two_point").power_w[1:].mean())
    proposed, unbiased, two_point = map(np.asarray, (proposed, unbiased, two_point))
    se = lambda a: a.std(ddof=1) / math.sqrt(reps)  # noqa: E731
    bias = power_bias(MODEL, speed, sigma_v)
    assert abs(proposed.mean() - (truth + bias)) < 4 * se(proposed)
    assert abs(unbiased.mean() - truth) < 4 * se(unbiased)
    assert bias > 10 * se(proposed)  # the bias is real and detected
    # the proposed queue beats the two-point baseline by far (Eq. 3.4 with sigma_v grown)
    two_point_bias = power_bias(MODEL, speed, sx * math.sqrt(2) / dt)
    assert abs(two_point.mean() - (truth + two_point_bias)) < 4 * se(two_point)
    assert abs(two_point.mean() - truth) > 5 * abs(proposed.mean() - truth)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(method="fastest"), "method"),
        (dict(Q=3, method="two_point"), "Q"),
        (dict(method="unbiased", Q=3), "sigma_x"),
        (dict(), "Q or sigma_x"),
        (dict(Q=3, sigma_x=-1.0), "sigma_x"),
        (dict(Q=0), "Q"),
        (dict(Q=500), "positions"),
    ],
)
def test_power_from_positions_bad_arguments(kwargs, name):
    x = np.arange(100) * 0.2
    with pytest.raises(ValueError, match=name):
        power_from_positions(MODEL, x, 0.2, **kwargs)


def test_power_from_positions_bad_data():
    with pytest.raises(ValueError, match="positions"):
        power_from_positions(MODEL, [0.0, 1.0, float("nan"), 3.0], 0.2, 1)
    with pytest.raises(ValueError, match="dt"):
        power_from_positions(MODEL, [0.0, 1.0, 2.0], -1.0, 1)
    with pytest.raises(ValueError, match="one-dimensional"):
        power_from_positions(MODEL, np.zeros((10, 2)), 0.2, 2, method="unbiased", sigma_x=1.0)
    with pytest.raises(ValueError, match="model"):
        power_from_positions(None, [0.0, 1.0, 2.0], 0.2, 1)


@pytest.mark.parametrize(
    "estimate, truth, expected",
    [
        (95.0, 100.0, 95.0),
        (105.0, 100.0, 95.0),
        (100.0, 100.0, 100.0),
        (300.0, 100.0, -100.0),
        (-45.0, -50.0, 90.0),  # negative truth (net regeneration): |truth| in the denominator
        (0.0, 78.79, 0.0),
    ],
)
def test_accuracy_eq_5_1(estimate, truth, expected):
    acc = accuracy_pct(estimate, truth)
    assert isinstance(acc, float)
    assert_allclose(acc, expected, rtol=1e-13, atol=1e-12)


def test_accuracy_is_vectorised():
    est = np.array([[95.0, 101.0], [50.0, 100.0]])
    truth = np.array([100.0, 100.0])
    assert_allclose(accuracy_pct(est, truth), [[95.0, 99.0], [50.0, 100.0]])
    assert energy_model.accuracy_pct is accuracy_pct


@pytest.mark.parametrize(
    "estimate, truth, name",
    [
        (1.0, 0.0, "truth"),
        (1.0, float("nan"), "truth"),
        (1.0, float("inf"), "truth"),
        ([1.0, 2.0], [1.0, 0.0], "truth"),
        (float("nan"), 1.0, "estimate"),
        ([1.0, 2.0, 3.0], [1.0, 2.0], "broadcast"),
    ],
)
def test_accuracy_bad_input(estimate, truth, name):
    with pytest.raises(ValueError, match=name):
        accuracy_pct(estimate, truth)


@settings(max_examples=50, deadline=None)
@given(
    truth=st.floats(1e-3, 1e6) | st.floats(-1e6, -1e-3),
    rel=st.floats(0.0, 3.0),
)
def test_property_accuracy_symmetric_and_bounded(truth, rel):
    """Over- and under-estimating by the same fraction score the same; 100 % only if exact."""
    over = accuracy_pct(truth * (1 + rel), truth)
    under = accuracy_pct(truth * (1 - rel), truth)
    assert_allclose(over, under, rtol=1e-9, atol=1e-9)
    assert_allclose(over, 100.0 * (1 - rel), rtol=1e-9, atol=1e-9)
    assert over <= 100.0
