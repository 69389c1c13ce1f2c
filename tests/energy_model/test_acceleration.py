"""Minimum-variance acceleration weights: closed form vs KKT vs convex program, exactness,
the time point the estimate refers to, and the variance against Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.signal import savgol_coeffs, savgol_filter

from energy_model.acceleration import (
    acceleration_series,
    acceleration_series_times,
    acceleration_std,
    acceleration_variance_factor,
    acceleration_weights,
    acceleration_weights_kkt,
    acceleration_weights_qp,
)

QS = [2, 3, 4, 5, 6, 7, 8, 10, 13, 20, 31, 50, 80, 120, 200]


@pytest.mark.parametrize("Q", QS)
def test_closed_form_equals_kkt_and_qp(Q):
    w = acceleration_weights(Q)
    scale = np.abs(w).max()
    assert_allclose(acceleration_weights_kkt(Q), w, rtol=0, atol=1e-12 * scale)
    assert_allclose(acceleration_weights_qp(Q), w, rtol=0, atol=1e-8 * scale)


@pytest.mark.parametrize("Q", range(2, 41))
def test_closed_form_is_least_squares_parabola(Q):
    """Independent: 2 x (coefficient of j^2) of the least-squares quadratic fit."""
    j = np.arange(Q + 1, dtype=float)
    V = np.vander(j, 3, increasing=True)
    ls = 2.0 * np.linalg.pinv(V)[2]
    w = acceleration_weights(Q)
    assert_allclose(w, ls, rtol=0, atol=1e-12 * np.abs(w).max())
    # the constraints and the variance factor
    assert_allclose([w.sum(), w @ j, w @ j**2], [0.0, 0.0, 2.0], atol=1e-10)
    assert_allclose(w @ w, acceleration_variance_factor(Q), rtol=1e-12)
    # symmetric: refers to the queue centre
    assert_allclose(w, w[::-1], rtol=0, atol=1e-15 * Q**2)


@pytest.mark.parametrize("Q", [2, 4, 6, 10, 20])
def test_equals_savitzky_golay_second_derivative(Q):
    """scipy's order-2 Savitzky-Golay second-derivative filter (window Q+1) is the same
    filter; as a centred filter it refers to the window centre."""
    assert_allclose(
        savgol_coeffs(Q + 1, 2, deriv=2, use="dot")[::-1], acceleration_weights(Q), atol=1e-12
    )
    rng = np.random.default_rng(Q)
    x = np.cumsum(np.cumsum(rng.normal(size=300)))
    dt = 0.2
    ours = acceleration_series(x, dt, Q)
    sg = savgol_filter(x, Q + 1, 2, deriv=2, delta=dt, mode="interp")
    h = Q // 2
    # our causal estimate at sample i refers to sample i - Q/2
    assert_allclose(ours[Q:], sg[h : len(x) - h], rtol=1e-9, atol=1e-9)


def test_known_small_queues():
    assert_allclose(acceleration_weights(2), [1.0, -2.0, 1.0])
    assert_allclose(acceleration_weights(3), [0.5, -0.5, -0.5, 0.5])
    assert_allclose(acceleration_variance_factor(2), 6.0)
    assert_allclose(acceleration_variance_factor(3), 1.0)


@pytest.mark.parametrize("Q", [2, 3, 5, 9, 16])
@pytest.mark.parametrize("dt", [0.05, 0.2, 1.0])
def test_series_exact_on_quadratics(Q, dt):
    rng = np.random.default_rng(17 * Q)
    n = 120
    t = np.arange(n) * dt
    coef = rng.normal(size=(3, 3)) * [[100.0], [10.0], [1.0]]  # 3 axes
    x = coef[0] + np.outer(t, coef[1]) + 0.5 * np.outer(t * t, coef[2])
    acc = acceleration_series(x, dt, Q)
    assert acc.shape == x.shape
    assert_allclose(acc, np.broadcast_to(coef[2], x.shape), rtol=0, atol=1e-6 / dt**2 * 1e-3)
    # scalar (one axis) equals vector
    assert_allclose(acceleration_series(x[:, 1], dt, Q), acc[:, 1], rtol=0, atol=1e-12 / dt**2)


@pytest.mark.parametrize("Q", [2, 4, 7, 12])
def test_series_refers_to_queue_centre_on_cubics(Q):
    """For x = c t^3 / 6 (acceleration c t) the estimate at sample i is c (t_i - Q dt / 2)."""
    dt, c = 0.5, 0.3
    t = np.arange(80) * dt
    acc = acceleration_series(c * t**3 / 6.0, dt, Q)
    assert_allclose(acc[Q:], c * (t[Q:] - Q * dt / 2.0), rtol=1e-9, atol=1e-9)
    # head: sample i (2 <= i < Q) uses samples 0..i and refers to t_i - i dt / 2
    for i in range(2, Q):
        assert_allclose(acc[i], c * (t[i] - i * dt / 2.0), rtol=1e-9, atol=1e-9)
    assert_allclose(acc[:2], acc[2])
    assert np.all(np.isfinite(acc))


@pytest.mark.parametrize("Q", [2, 5, 10])
@pytest.mark.parametrize("sigma_x, dt", [(1.0, 1.0), (0.3, 0.2)])
def test_variance_against_monte_carlo(Q, sigma_x, dt):
    rng = np.random.default_rng(1000 + Q)
    m = 400_000
    noise = rng.normal(0.0, sigma_x, size=(m, Q + 1))
    est = noise @ acceleration_weights(Q) / dt**2
    expected = acceleration_std(sigma_x, dt, Q) ** 2
    se = expected * np.sqrt(2.0 / (m - 1))
    assert abs(est.var(ddof=1) - expected) < 4 * se
    assert abs(est.mean()) < 4 * np.sqrt(expected / m)
    # the series over one long noisy trace has the same marginal variance
    series = acceleration_series(rng.normal(0.0, sigma_x, 200_000), dt, Q)[Q:]
    assert_allclose(series.var(), expected, rtol=0.03)


@settings(max_examples=60, deadline=None)
@given(
    Q=st.integers(min_value=2, max_value=40),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
)
def test_minimum_variance_among_exact_filters(Q, seed):
    """Any other filter exact on quadratics (w + p, C p = 0) has a larger variance."""
    rng = np.random.default_rng(seed)
    j = np.arange(Q + 1, dtype=float)
    C = np.vstack([np.ones_like(j), j, j * j])
    p = rng.normal(size=Q + 1)
    p -= C.T @ np.linalg.lstsq(C.T, p, rcond=None)[0]  # project onto the null space of C
    w = acceleration_weights(Q)
    other = w + p * np.abs(w).max()
    assert_allclose(C @ other, [0.0, 0.0, 2.0], atol=1e-8)
    assert other @ other >= w @ w * (1 - 1e-12)


@pytest.mark.parametrize("Q", [2, 3, 6, 11])
def test_series_times_equals_uniform_series(Q):
    rng = np.random.default_rng(Q)
    x = np.cumsum(np.cumsum(rng.normal(size=(150, 2)), axis=0), axis=0)
    dt = 0.5
    t = 1.6e9 + dt * np.arange(150)  # absolute epoch times: centred per window
    a = acceleration_series(x, dt, Q)
    assert_allclose(acceleration_series_times(t, x, Q), a, rtol=0, atol=1e-9 * np.abs(a).max())


@pytest.mark.parametrize("Q", [2, 4, 9])
def test_series_times_exact_on_quadratics_at_irregular_times(Q):
    rng = np.random.default_rng(100 + Q)
    t = np.cumsum(rng.uniform(0.2, 2.0, 80))
    tt = t - t[0]
    x = np.column_stack([3.0 + 2.0 * tt - 0.7 * tt**2, -1.0 + 0.25 * tt**2])
    acc = acceleration_series_times(t, x, Q)
    assert_allclose(acc, np.broadcast_to([-1.4, 0.5], x.shape), rtol=0, atol=1e-8)
    assert_allclose(acceleration_series_times(t, x[:, 0], Q), acc[:, 0], rtol=0, atol=1e-8)


def test_series_times_bad_input():
    with pytest.raises(ValueError, match="strictly increasing"):
        acceleration_series_times([0, 1, 1, 2], [0, 1, 2, 3], 2)
    with pytest.raises(ValueError, match="time_s must have shape"):
        acceleration_series_times([0, 1, 2], [0, 1, 2, 3], 2)
    with pytest.raises(ValueError, match="time_s contains NaN"):
        acceleration_series_times([0, np.nan, 2, 3], [0, 1, 2, 3], 2)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: acceleration_weights(1), "Q must be an integer >= 2"),
        (lambda: acceleration_weights(2.0), "Q must be an integer"),
        (lambda: acceleration_weights_kkt(True), "Q must be an integer"),
        (lambda: acceleration_series(np.zeros(5), 1.0, 5), "needs at least 6"),
        (lambda: acceleration_series(np.zeros(10), 0.0, 3), "dt must be"),
        (lambda: acceleration_series([0, 1, np.nan, 3, 4], 1.0, 2), "first at sample 2"),
        (lambda: acceleration_series(np.zeros((4, 2, 2)), 1.0, 2), "shape"),
        (lambda: acceleration_std(-1.0, 1.0, 3), "sigma_x"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()
