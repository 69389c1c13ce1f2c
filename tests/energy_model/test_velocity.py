"""Optimal velocity weights (Eq. 3.17-3.38), Algorithm 1 and velocity series."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

import energy_model
from energy_model.velocity import (
    difference_matrix,
    least_squares_slope_weights,
    optimal_weights,
    queue_size,
    queue_size_loop,
    two_point_velocity,
    velocity_series,
    velocity_series_times,
    velocity_std,
    weights_kkt,
    weights_qp,
    weights_variance_factor,
)

ALL_Q = list(range(1, 201))


# ----------------------------------------------------------------------------- weights


def test_difference_matrix_q3_is_the_published_one():
    expected = np.array(
        [[1, -1, 0, 0], [1 / 2, 0, -1 / 2, 0], [1 / 3, 0, 0, -1 / 3]],
    )
    assert_allclose(difference_matrix(3), expected, rtol=0, atol=0)


@pytest.mark.parametrize("Q", [1, 2, 5, 17, 60])
def test_a_matrix_structure(Q):
    D = difference_matrix(Q)
    A = D @ D.T
    i = np.arange(1, Q + 1, dtype=float)
    expected = 1.0 / np.outer(i, i) + np.diag(1.0 / i**2)  # A_ii = 2/i^2, A_ij = 1/(i*j)
    assert_allclose(A, expected, rtol=1e-15)


def test_q1_is_the_two_point_difference():
    assert_array_equal(optimal_weights(1), [1.0, -1.0])
    assert weights_variance_factor(1) == 2.0


@pytest.mark.parametrize("Q", ALL_Q)
def test_closed_form_equals_kkt_and_least_squares(Q):
    """Eq. 3.37 against the KKT solve (Eq. 3.20-3.23, A built explicitly) and an explicit
    least-squares slope (pseudo-inverse of the design matrix). Both are plain float64 linear
    algebra; the KKT matrix has a condition number growing like Q^4 (about 1e9 at Q = 200), so
    its error is bounded by a few 1e-11 relative to max|Phi|."""
    phi = optimal_weights(Q)
    scale = np.abs(phi).max()
    assert_allclose(weights_kkt(Q), phi, rtol=0, atol=1e-10 * scale)
    assert_allclose(least_squares_slope_weights(Q), phi, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("Q", ALL_Q)
def test_closed_form_equals_clarabel_qp(Q):
    """Eq. 3.37 against the QP of Eq. 3.17 solved by cvxpy + Clarabel.

    The QP is solved as ``min ||Q^1.5 * D_Q^T alpha||^2`` (the same minimiser; the scale makes
    the optimum O(1) so absolute solver tolerances do not swamp a 1/Q^3 objective) with
    Clarabel tolerances 1e-12. An interior-point solution with gap 1e-12 is accurate to about
    sqrt(1e-12) = 1e-6 in the worst case of a flat objective; measured errors are about 1e-13,
    and the test allows 1e-8 relative to max|Phi|.
    """
    phi = optimal_weights(Q)
    qp = weights_qp(Q)
    assert_allclose(qp, phi, rtol=0, atol=1e-8 * np.abs(phi).max())
    # the QP optimum equals Eq. 3.38
    assert_allclose(qp @ qp, 12.0 / (Q * (Q + 1) * (Q + 2)), rtol=1e-8)


@pytest.mark.parametrize("Q", [1, 2, 3, 7, 10, 50, 200])
def test_weight_properties(Q):
    phi = optimal_weights(Q)
    k = np.arange(Q + 1)
    assert_allclose(phi.sum(), 0.0, atol=1e-15)  # constant position -> zero velocity
    assert_allclose(-(k * phi).sum(), 1.0, rtol=1e-13)  # unit slope reproduced exactly
    assert_allclose(phi @ phi, weights_variance_factor(Q), rtol=1e-13)
    assert phi[0] > 0 > phi[-1]
    assert_allclose(phi, -phi[::-1], atol=1e-16)  # antisymmetric about the middle


@pytest.mark.parametrize("Q", [1, 4, 30])
def test_kkt_solution_is_the_minimum_variance_alpha(Q):
    """Any other alpha with sum 1 has a larger Phi^T Phi."""
    rng = np.random.default_rng(Q)
    D = difference_matrix(Q)
    best = weights_variance_factor(Q)
    for _ in range(50):
        alpha = rng.normal(size=Q)
        alpha /= alpha.sum()
        phi = D.T @ alpha
        assert phi @ phi >= best * (1 - 1e-12)


# ----------------------------------------------------------------------------- queue size


def test_queue_size_thesis_example():
    assert queue_size(1.12, 0.2) == 7
    assert queue_size_loop(1.12, 0.2) == 7
    assert energy_model.queue_size(1.12, 0.2) == 7


SIGMAS = np.concatenate([[0.0], np.logspace(-3, 1.2, 23)])
DTS = [0.005, 0.05, 0.2, 1.0, 2.0]
TARGETS = [0.01, 0.25, 1.0, 9.0]


@pytest.mark.parametrize("dt", DTS)
@pytest.mark.parametrize("target", TARGETS)
def test_queue_size_closed_form_equals_algorithm_1(dt, target):
    for sx in SIGMAS:
        q = queue_size(sx, dt, target)
        assert q == queue_size_loop(sx, dt, target), (sx, dt, target)
        # and it is the smallest queue meeting the target
        assert sx**2 * weights_variance_factor(q) / dt**2 <= target * (1 + 1e-12)
        if q > 1:
            assert sx**2 * weights_variance_factor(q - 1) / dt**2 > target


@pytest.mark.parametrize("Q", [1, 2, 3, 9, 40])
def test_queue_size_at_exact_ties(Q):
    """sigma_x chosen so the variance of queue Q equals the target up to rounding."""
    dt, target = 0.5, 1.0
    sx = dt * math.sqrt(target / weights_variance_factor(Q))
    assert queue_size(sx, dt, target) == queue_size_loop(sx, dt, target)
    assert queue_size(sx, dt, target) in (Q, Q + 1)


@pytest.mark.parametrize(
    "args, name",
    [
        ((-1.0, 0.2), "sigma_x"),
        ((float("nan"), 0.2), "sigma_x"),
        ((1.0, 0.0), "dt"),
        ((1.0, -0.2), "dt"),
        ((1.0, float("inf")), "dt"),
        ((1.0, 0.2, 0.0), "target_velocity_variance"),
        ((1.0, 0.2, float("nan")), "target_velocity_variance"),
    ],
)
def test_queue_size_bad_input(args, name):
    with pytest.raises(ValueError, match=name):
        queue_size(*args)
    with pytest.raises(ValueError, match=name):
        queue_size_loop(*args)


def test_velocity_std():
    assert_allclose(velocity_std(1.12, 0.2, 7), 1.12 * math.sqrt(12 / (7 * 8 * 9)) / 0.2)
    with pytest.raises(ValueError, match="sigma_x"):
        velocity_std(-1.0, 0.2, 7)


# ----------------------------------------------------------------------------- series


def _naive_series(x, dt, Q):
    """Per-sample reference: a Python loop over samples and the documented head rule."""
    x = np.asarray(x, dtype=float)
    out = np.empty_like(x)
    for i in range(len(x)):
        q = min(Q, i) if i > 0 else 1
        lo = 0 if i < Q else i - Q
        if i == 0:
            out[0] = (x[1] - x[0]) / dt
            continue
        queue = x[lo : i + 1][::-1]  # newest first
        out[i] = optimal_weights(q) @ queue / dt
    return out


@pytest.mark.parametrize("Q", [1, 2, 3, 7, 25])
@pytest.mark.parametrize("n", [None, 0, 1, 40])  # None: exactly Q+1 samples
def test_velocity_series_equals_naive_loop(Q, n):
    n = Q + 1 + (n or 0)
    rng = np.random.default_rng(100 * Q + n)
    x = np.cumsum(rng.normal(1.0, 0.5, n)) + rng.normal(0, 2.0, n) + 5e5
    v = velocity_series(x, 0.2, Q)
    assert v.shape == x.shape
    assert np.all(np.isfinite(v))
    assert_allclose(v, _naive_series(x, 0.2, Q), rtol=1e-9, atol=1e-7)


@pytest.mark.parametrize("Q", [1, 3, 8])
def test_velocity_series_head_is_least_squares_over_available_samples(Q):
    rng = np.random.default_rng(Q)
    x = rng.normal(size=50)
    v = velocity_series(x, 0.5, Q)
    for i in range(1, Q):
        t = np.arange(i + 1) * 0.5
        assert_allclose(v[i], np.polyfit(t, x[: i + 1], 1)[0], rtol=1e-10)
    assert v[0] == v[1]
    assert_allclose(v[0], (x[1] - x[0]) / 0.5, rtol=1e-12)


@pytest.mark.parametrize("Q", [1, 2, 7, 30])
def test_velocity_series_exact_on_linear_motion_2d(Q):
    t = np.arange(200) * 0.2
    x = np.column_stack([3.0 + 1.5 * t, -7.0 - 0.25 * t, np.full_like(t, 12.0)])
    v = velocity_series(x, 0.2, Q)
    assert v.shape == x.shape
    assert_allclose(v, np.tile([1.5, -0.25, 0.0], (200, 1)), atol=1e-11)


def test_velocity_series_columns_are_independent():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(80, 2))
    v = velocity_series(x, 0.1, 4)
    assert_allclose(v[:, 0], velocity_series(x[:, 0], 0.1, 4), rtol=1e-14)
    assert_allclose(v[:, 1], velocity_series(x[:, 1], 0.1, 4), rtol=1e-14)


@pytest.mark.parametrize("Q", [1, 3, 7])
def test_velocity_series_variance_matches_eq_3_38(Q):
    """Monte Carlo: with i.i.d. position noise, Var[vh] = sx^2 * Phi^T Phi / dt^2."""
    rng = np.random.default_rng(42 + Q)
    sx, dt, n = 1.12, 0.2, 400_000
    noise = rng.normal(0.0, sx, n)
    v = velocity_series(noise, dt, Q)[Q:]
    # Successive estimates are correlated over Q samples: use every (Q+1)-th, independent.
    v = v[:: Q + 1]
    var_hat = v.var()
    expected = sx**2 * weights_variance_factor(Q) / dt**2
    m4 = np.mean((v - v.mean()) ** 4)
    se = math.sqrt((m4 - var_hat**2) / v.size)
    assert abs(var_hat - expected) < 4 * se


def test_two_point_velocity():
    x = np.array([0.0, 1.0, 3.0, 6.0, 10.0])
    assert_allclose(two_point_velocity(x, 0.5), [2.0, 2.0, 4.0, 6.0, 8.0])
    assert energy_model.two_point_velocity is two_point_velocity


@pytest.mark.parametrize("Q", [1, 2, 6, 15])
@pytest.mark.parametrize("t0", [0.0, 1.7e9])
def test_velocity_series_times_equals_uniform_version(Q, t0):
    rng = np.random.default_rng(Q)
    dt = 0.25  # exactly representable, so t0 + k*dt is exact
    x = np.cumsum(rng.normal(1.0, 1.0, (120, 2)), axis=0)
    t = t0 + dt * np.arange(120)
    assert_allclose(velocity_series_times(t, x, Q), velocity_series(x, dt, Q), rtol=1e-9, atol=1e-9)
    assert_allclose(
        velocity_series_times(t, x[:, 0], Q), velocity_series(x[:, 0], dt, Q), rtol=1e-9, atol=1e-9
    )


@pytest.mark.parametrize("Q", [1, 2, 5, 12])
def test_velocity_series_times_irregular_equals_polyfit(Q):
    rng = np.random.default_rng(7 + Q)
    n = 60
    t = 1000.0 + np.cumsum(rng.uniform(0.05, 0.6, n))
    x = rng.normal(size=n) + 2.0 * t
    v = velocity_series_times(t, x, Q, chunk_size=7)  # small chunks exercise the blocking
    for i in range(1, n):
        lo = max(0, i - Q)
        assert_allclose(v[i], np.polyfit(t[lo : i + 1], x[lo : i + 1], 1)[0], rtol=1e-8, atol=1e-8)
    assert v[0] == v[1]


def test_velocity_series_times_exact_on_linear_motion():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.1, 2.0, 300))
    x = np.column_stack([4.0 * t - 3.0, -0.5 * t])
    assert_allclose(velocity_series_times(t, x, 9), np.tile([4.0, -0.5], (300, 1)), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    Q=st.integers(1, 12),
    n_extra=st.integers(0, 30),
    a=st.floats(-10, 10),
    b=st.floats(-20, 20),
    c=st.floats(-1e4, 1e4),
    seed=st.integers(0, 2**16),
)
def test_property_velocity_series_is_affine_equivariant(Q, n_extra, a, b, c, seed):
    """velocity(a*x + b*t + c) = a*velocity(x) + b, on every sample including the head."""
    n = Q + 1 + n_extra
    dt = 0.2
    x = np.random.default_rng(seed).normal(0, 3, n)
    t = dt * np.arange(n)
    lhs = velocity_series(a * x + b * t + c, dt, Q)
    rhs = a * velocity_series(x, dt, Q) + b
    assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-8 * (1 + abs(a) * 30 + abs(b) + abs(c) / dt))


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "positions, dt, Q, name",
    [
        ([0.0, 1.0, float("nan"), 3.0], 0.2, 1, "positions"),
        ([0.0, 1.0, float("inf"), 3.0], 0.2, 1, "positions"),
        ([0.0, 1.0, 2.0], 0.2, 3, "positions"),
        ([0.0], 0.2, 1, "positions"),
        ([[[0.0]]], 0.2, 1, "positions"),
        ([0.0, 1.0, 2.0], 0.0, 1, "dt"),
        ([0.0, 1.0, 2.0], -0.2, 1, "dt"),
        ([0.0, 1.0, 2.0], float("nan"), 1, "dt"),
        ([0.0, 1.0, 2.0], 0.2, 0, "Q"),
        ([0.0, 1.0, 2.0], 0.2, 1.5, "Q"),
        ([0.0, 1.0, 2.0], 0.2, True, "Q"),
    ],
)
def test_velocity_series_bad_input(positions, dt, Q, name):
    with pytest.raises(ValueError, match=name):
        velocity_series(positions, dt, Q)


@pytest.mark.parametrize(
    "times, match",
    [
        ([0.0, 0.2, 0.2, 0.6], "repeated"),
        ([0.0, 0.4, 0.2, 0.6], "unsorted"),
        ([0.0, 0.2, float("nan"), 0.6], "NaN"),
        ([0.0, 0.2, 0.4], "time_s has 3 samples"),
        ([[0.0, 0.2, 0.4, 0.6]], "one-dimensional"),
    ],
)
def test_velocity_series_times_bad_times(times, match):
    with pytest.raises(ValueError, match="time_s") as info:
        velocity_series_times(times, [0.0, 1.0, 2.0, 3.0], 1)
    assert match in str(info.value)


def test_velocity_series_times_bad_positions():
    with pytest.raises(ValueError, match="positions"):
        velocity_series_times([0.0, 1.0], [0.0, float("nan")], 1)
    with pytest.raises(ValueError, match="positions"):
        velocity_series_times([0.0, 1.0, 2.0], [0.0, 1.0, 2.0], 5)


@pytest.mark.parametrize("fn", [optimal_weights, weights_kkt, weights_qp, difference_matrix])
def test_weights_bad_queue(fn):
    for bad in (0, -3, 2.0, "3", None):
        with pytest.raises(ValueError, match="Q"):
            fn(bad)


@settings(max_examples=30, deadline=None)
@given(
    Q=st.integers(1, 10),
    n_extra=st.integers(0, 25),
    scale=st.floats(0.01, 100.0),
    shift=st.floats(-1e6, 1e6),
    seed=st.integers(0, 2**16),
)
def test_property_velocity_series_times_time_scaling(Q, n_extra, scale, shift, seed):
    """Irregular times: stretching time by ``scale`` divides the velocity by it; shifting the
    clock changes nothing."""
    rng = np.random.default_rng(seed)
    n = Q + 1 + n_extra
    t = np.cumsum(rng.uniform(0.1, 1.0, n))
    x = rng.normal(0, 5, (n, 2))
    base = velocity_series_times(t, x, Q)
    assert np.all(np.isfinite(base))
    assert_allclose(velocity_series_times(t * scale, x, Q), base / scale, rtol=1e-8, atol=1e-9)
    assert_allclose(velocity_series_times(t + shift, x, Q), base, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("irregular", [False, True])
def test_long_queue_head_is_accurate(irregular):
    """A long queue (Q = 3000): the running-sum head stays accurate against polyfit."""
    rng = np.random.default_rng(9)
    Q, n, dt = 3000, 3200, 0.01
    t = 5e4 + (np.cumsum(rng.uniform(0.5, 1.5, n)) * dt if irregular else dt * np.arange(n))
    x = 1e5 + 2.0 * (t - t[0]) + rng.normal(0.0, 1.5, n)
    v = velocity_series_times(t, x, Q) if irregular else velocity_series(x, dt, Q)
    for i in (1, 2, 10, 500, 2999, 3000, 3199):
        lo = max(0, i - Q)
        ref = np.polyfit(t[lo : i + 1] - t[lo], x[lo : i + 1] - x[lo], 1)[0]
        assert_allclose(v[i], ref, rtol=1e-7, atol=1e-9, err_msg=f"sample {i}")
