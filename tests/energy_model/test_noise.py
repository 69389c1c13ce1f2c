"""Noise from the trace: recovery of the white and slow parts, predicted velocity variance
against Monte Carlo, and the automatic queue size against Algorithm 1 on the total std."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model.noise import PositionNoise, auto_queue_size, estimate_position_noise
from energy_model.simulation import gauss_markov
from energy_model.velocity import queue_size, velocity_series, weights_variance_factor

DT = 0.2


def _track(n, rng, *, sigma_white, sigma_gm, tau, amplitude=0.3, period=20.0, mean=0.7):
    """True distance and speed of a vehicle whose speed varies sinusoidally, and a noisy copy."""
    t = np.arange(n) * DT
    w = 2 * np.pi / period
    speed = mean + amplitude * np.sin(w * t)
    dist = mean * t + amplitude / w * (1 - np.cos(w * t))
    err = gauss_markov(n, DT, sigma_gm, tau, rng) + rng.normal(0.0, sigma_white, n)
    return dist, speed, err


@pytest.mark.parametrize(
    "sigma_white, sigma_gm, tau",
    [(0.1, 1.1, 300.0), (0.05, 1.37, 100.0), (0.2, 4.0, 600.0), (0.3, 0.0, 100.0)],
)
def test_estimate_recovers_white_and_slow_parts(sigma_white, sigma_gm, tau):
    est_w, est_q = [], []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        dist, _, err = _track(1500, rng, sigma_white=sigma_white, sigma_gm=sigma_gm, tau=tau)
        noise = estimate_position_noise(dist + err, DT)
        est_w.append(noise.sigma_white_m)
        est_q.append(noise.random_walk_m2ps)
    q_true = 2 * sigma_gm**2 / tau
    assert_allclose(np.mean(est_w), sigma_white, rtol=0.08)
    # the slow part: within 25 % (plus what the vehicle's own speed changes leave)
    assert abs(np.mean(est_q) - q_true) < 0.25 * q_true + 0.008


def test_white_noise_only_auto_q_is_algorithm_1_with_the_true_sigma():
    rng = np.random.default_rng(7)
    sigma = 0.5
    x = 0.8 * np.arange(4000) * DT + rng.normal(0, sigma, 4000)
    Q, noise = auto_queue_size(x, DT, 0.05)
    assert_allclose(noise.sigma_white_m, sigma, rtol=0.05)
    assert noise.random_walk_m2ps < 0.01
    assert abs(Q - queue_size(sigma, DT, 0.05)) <= 1


def test_multi_axis_positions_pool_the_axes():
    rng = np.random.default_rng(8)
    n = 2000
    t = np.arange(n) * DT
    x = np.column_stack([0.6 * t, -0.8 * t]) + rng.normal(0, 0.2, (n, 2))
    noise = estimate_position_noise(x, DT)
    assert_allclose(noise.sigma_white_m, 0.2, rtol=0.06)


@pytest.mark.parametrize("Q", [1, 3, 8, 20])
def test_predicted_velocity_variance_matches_monte_carlo(Q):
    sw, sc, tau = 0.1, 1.1, 300.0
    noise = PositionNoise(
        sigma_white_m=sw,
        random_walk_m2ps=2 * sc**2 / tau,
        sigma_detrended_m=sc,
        dt_s=DT,
        n_samples=0,
        max_window=12,
    )
    rng = np.random.default_rng(Q)
    var = []
    for _ in range(20):
        err = gauss_markov(3000, DT, sc, tau, rng) + rng.normal(0, sw, 3000)
        var.append(np.var(velocity_series(err, DT, Q)[Q:]))
    # the Gauss-Markov process is a random walk only over windows << tau: 15 % agreement
    assert_allclose(np.mean(var), noise.velocity_variance(Q), rtol=0.15)
    # with no slow part the prediction is the i.i.d. formula of Algorithm 1
    white_only = PositionNoise(sw, 0.0, sw, DT, 0, 12)
    assert_allclose(
        white_only.velocity_variance(Q), sw**2 * weights_variance_factor(Q) / DT**2, rtol=1e-12
    )


def _compare(seed, target, sigma_white=0.1, sigma_gm=1.1, tau=300.0):
    rng = np.random.default_rng(seed)
    dist, speed, err = _track(1500, rng, sigma_white=sigma_white, sigma_gm=sigma_gm, tau=tau)
    q_auto, _ = auto_queue_size(dist + err, DT, target)
    q_total = queue_size(np.hypot(sigma_white, sigma_gm), DT, target)
    out = {}
    for name, Q in (("auto", q_auto), ("total", q_total)):
        v = velocity_series(dist + err, DT, Q)
        out[name] = {
            "Q": Q,
            "rmse": float(np.sqrt(np.mean((v[40:] - speed[40:]) ** 2))),
            "noise_var": float(np.var(velocity_series(err, DT, Q)[40:])),
        }
    return out


def test_auto_queue_beats_algorithm_1_on_total_std():
    """Speed varying (0.7 +- 0.3 m/s, period 20 s), error Gauss-Markov (1.1 m, 300 s) + white
    (0.1 m), 5 Hz, target velocity variance 0.01 (m/s)^2, 8 seeds.

    "Beats": (a) a lower speed RMSE against the true speed for every seed (the long queue from
    the total std lags the speed changes); (b) the realised velocity-noise variance is near the
    target (within a factor 2) whereas the total-std choice over-smooths far below it."""
    target = 0.01
    results = [_compare(seed, target) for seed in range(8)]
    for r in results:
        assert r["auto"]["Q"] < r["total"]["Q"]
        assert r["auto"]["rmse"] < 0.75 * r["total"]["rmse"]
        assert 0.5 * target < r["auto"]["noise_var"] < 2.0 * target
        assert r["total"]["noise_var"] < 0.3 * target
    mean_auto = np.mean([r["auto"]["rmse"] for r in results])
    mean_total = np.mean([r["total"]["rmse"] for r in results])
    assert mean_auto < 0.6 * mean_total


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(positions=[0.0, np.nan] + [1.0] * 20, dt=0.2), "positions"),
        (dict(positions=np.arange(30.0), dt=0.0), "dt"),
        (dict(positions=np.arange(30.0), dt=-0.2), "dt"),
        (dict(positions=np.arange(5.0), dt=0.2), "positions"),
        (dict(positions=np.arange(30.0), dt=0.2, max_window=2), "max_window"),
        (dict(positions=np.zeros((3, 3, 3)), dt=0.2), "positions"),
    ],
)
def test_estimate_bad_input(kwargs, word):
    with pytest.raises(ValueError, match=word):
        estimate_position_noise(**kwargs)


def test_auto_queue_bad_target():
    with pytest.raises(ValueError, match="target_velocity_variance"):
        auto_queue_size(np.arange(50.0), 0.2, -1.0)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="target_velocity_variance"):
        auto_queue_size(rng.normal(0, 5.0, 20), 0.2, 1e-6)


def test_slow_part_not_invented_under_strong_white_noise():
    rng = np.random.default_rng(21)
    n = 474
    zero = 0
    for _ in range(60):
        x = 0.2 * np.arange(n) + rng.normal(0.0, 4.23, n)
        noise = estimate_position_noise(x, DT)
        zero += noise.random_walk_m2ps == 0.0
        assert np.isfinite(noise.random_walk_se_m2ps)
    assert zero >= 57  # about 0.5 % false detections expected


def test_auto_queue_not_strict_returns_longest_queue():
    rng = np.random.default_rng(0)
    x = rng.normal(0, 5.0, 20)
    Q, noise = auto_queue_size(x, DT, 1e-6, strict=False)
    assert Q == 19
    assert noise.velocity_variance(Q) > 1e-6


@pytest.mark.parametrize("Q", [1, 2, 3, 7, 50, 400])
def test_random_walk_factor_closed_form_equals_sum(Q):
    from energy_model.noise import _rw_weights_factor, _rw_weights_factor_sum

    assert_allclose(_rw_weights_factor(Q), _rw_weights_factor_sum(Q), rtol=1e-10)
    # and equals Phi^T C Phi with the explicit random-walk covariance min(i, j)
    if Q <= 50:
        from energy_model.velocity import optimal_weights

        phi = optimal_weights(Q)
        i = np.arange(1, Q + 2)
        assert_allclose(phi @ np.minimum.outer(i, i) @ phi, _rw_weights_factor(Q), rtol=1e-10)


def test_auto_queue_is_the_smallest_meeting_the_target():
    rng = np.random.default_rng(3)
    x = 0.5 * np.arange(3000) * DT + gauss_markov(3000, DT, 1.0, 300.0, rng)
    x += rng.normal(0, 0.2, 3000)
    for target in (0.5, 0.05, 0.01, 0.003):
        Q, noise = auto_queue_size(x, DT, target)
        assert noise.velocity_variance(Q) <= target
        assert Q == 1 or noise.velocity_variance(Q - 1) > target
