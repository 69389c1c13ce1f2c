"""Noise from the trace: recovery of the white and slow parts, predicted velocity variance
against Monte Carlo, and the automatic queue size against Algorithm 1 on the total std."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model.noise import PositionNoise, auto_queue_size, estimate_position_noise
from energy_model.studies.simulation import gauss_markov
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


# ------------------------------------------------------------ least predicted MSE criterion


@pytest.mark.parametrize("window", [4, 5, 8, 13])
@pytest.mark.parametrize("order", [1, 2, 3])
def test_derivative_weights_equal_savitzky_golay(window, order):
    from scipy.signal import savgol_coeffs

    from energy_model.noise import derivative_weights

    w = derivative_weights(window, order)
    # savgol_coeffs(use="dot") is also oldest sample first, evaluated at the window centre
    ref = savgol_coeffs(window, 3, deriv=order, use="dot", pos=(window - 1) / 2)
    assert_allclose(w, ref, atol=1e-10)
    assert abs(w.sum()) < 1e-10


@pytest.mark.parametrize("Q", [1, 2, 3, 6, 11])
def test_lag_factors_exact_on_a_cubic(Q):
    """On ``x = a t^2 / 2 + j t^3 / 6`` the queue's slope minus the velocity at the queue
    centre is ``j dt^2 (3Q^2 + 6Q - 4)/120``, and minus the velocity at the newest sample it
    is ``-a_c Q dt/2 + j dt^2 ((3Q^2+6Q-4)/120 - Q^2/8)`` (the expansion is exact for a
    cubic)."""
    from energy_model.noise import _lag_factors

    a, j = 0.7, -0.3
    t = np.arange(40) * DT
    x = a * t**2 / 2 + j * t**3 / 6
    v_hat = velocity_series(x, DT, Q)[Q:]
    tn = t[Q:]
    tc = tn - Q * DT / 2
    fa, fj = _lag_factors(Q, DT)
    assert_allclose(v_hat - (a * tc + j * tc**2 / 2), j * fj, atol=1e-9)
    a_c = a + j * tc
    expected_newest = -a_c * fa + j * (fj - (Q * DT) ** 2 / 8)
    assert_allclose(v_hat - (a * tn + j * tn**2 / 2), expected_newest, atol=1e-9)


def test_motion_power_removes_the_noise_of_its_own_filter():
    """Sinusoidal speed, white noise of known std: the along-track acceleration and jerk
    power, with the filter's noise removed, agree with the same filter on the clean motion
    (Monte Carlo over seeds), whereas the raw power is far above it."""
    from energy_model.noise import motion_power

    n, sigma = 3000, 0.05
    t = np.arange(n) * DT
    w = 2 * np.pi / 10.0
    x = 0.5 * t + 0.4 / w * (1 - np.cos(w * t))
    truth = PositionNoise(sigma, 0.0, sigma, DT, n, 12)
    none = PositionNoise(0.0, 0.0, 0.0, DT, n, 12)
    window = 15
    clean = motion_power(x, DT, window, none)
    # the filter sees the true derivatives (a = 0.4 w sin, j = 0.4 w^2 cos) up to smoothing
    assert_allclose(clean, [(0.4 * w) ** 2 / 2, (0.4 * w * w) ** 2 / 2], rtol=0.15)
    rng = np.random.default_rng(5)
    est, raw = [], []
    for _ in range(10):
        xn = x + rng.normal(0, sigma, n)
        est.append(motion_power(xn, DT, window, truth))
        raw.append(motion_power(xn, DT, window, none))
    assert_allclose(np.mean(est, axis=0), clean, rtol=0.1)
    assert np.mean(raw, axis=0)[1] > 3 * clean[1]


def test_predicted_mse_follows_the_realised_error():
    """The predicted MSE curve against the realised MSE of the queue (compared at the queue
    centre) on a simulated correlated-noise track: within 45 % for Q >= 5 (the Gauss-Markov
    error is only locally a random walk), within 25 % around the optimum, and the predicted
    optimum within 10 samples of the realised one."""
    from energy_model.noise import predicted_velocity_mse

    rng = np.random.default_rng(0)
    n = 1500
    t = np.arange(n) * DT
    w = 2 * np.pi / 20.0
    x = 0.7 * t + 0.3 / w * (1 - np.cos(w * t))
    x = x + gauss_markov(n, DT, 1.1, 300.0, rng) + rng.normal(0, 0.1, n)
    qs = np.array([2, 5, 10, 20, 30, 40, 60])
    pred = predicted_velocity_mse(x, DT, qs)
    real = np.array(
        [
            np.mean(
                (velocity_series(x, DT, Q)[200:] - 0.7 - 0.3 * np.sin(w * (t[200:] - Q * DT / 2)))
                ** 2
            )
            for Q in qs
        ]
    )
    assert_allclose(pred[1:], real[1:], rtol=0.45)
    assert_allclose(pred[3:6], real[3:6], rtol=0.25)
    assert abs(qs[np.argmin(pred)] - qs[np.argmin(real)]) <= 10


def _mse_vs_algorithm_1(seed, *, sigma_white, sigma_gm, tau, period):
    """RMSE at the newest sample of: the mse criterion, Algorithm 1 on the total std at the
    targets 1 and 0.01 (m/s)^2, and the best Q of 1..60 (oracle)."""
    rng = np.random.default_rng(seed)
    n = 1500
    t = np.arange(n) * DT
    w = 2 * np.pi / period
    speed = 0.7 + 0.3 * np.sin(w * t)
    x = 0.7 * t + 0.3 / w * (1 - np.cos(w * t))
    x = x + gauss_markov(n, DT, sigma_gm, tau, rng) + rng.normal(0, sigma_white, n)

    def rmse(Q):
        return float(np.sqrt(np.mean((velocity_series(x, DT, Q)[200:] - speed[200:]) ** 2)))

    q_mse, _ = auto_queue_size(x, DT, criterion="mse", reference="newest", max_queue=60)
    best = min(rmse(Q) for Q in range(1, 61))
    total = np.hypot(sigma_white, sigma_gm)
    alg1 = [rmse(queue_size(total, DT, target)) for target in (1.0, 0.01)]
    return rmse(q_mse), alg1, best


@pytest.mark.parametrize(
    "sigma_white, sigma_gm, tau, period",
    [(0.1, 1.1, 300.0, 20.0), (0.05, 1.37, 100.0, 20.0), (0.1, 1.1, 300.0, 8.0)],
)
def test_mse_criterion_beats_algorithm_1_on_total_std(sigma_white, sigma_gm, tau, period):
    """Gauss-Markov + white error at 5 Hz, speed 0.7 +- 0.3 m/s, scored at the newest sample.

    The least-predicted-MSE queue needs no target. Against Algorithm 1 fed with the total std:
    a lower speed RMSE than at the target 0.01 (m/s)^2 for every seed (there the long queue
    lags); at the thesis's target 1 (m/s)^2 Algorithm 1 happens to land near the optimum on
    these tracks, and the criterion is within 10 % of it. Against the oracle (best Q of
    1..60): within 20 % for every seed and 12 % on the mean."""
    ratios = []
    for seed in range(3):
        own, alg1, best = _mse_vs_algorithm_1(
            seed, sigma_white=sigma_white, sigma_gm=sigma_gm, tau=tau, period=period
        )
        assert own < 0.85 * alg1[1]
        assert own <= 1.10 * alg1[0]
        assert own <= 1.20 * best
        ratios.append(own / best)
    assert np.mean(ratios) <= 1.12


def test_mse_criterion_bad_input():
    x = 0.5 * np.arange(200) * DT + np.random.default_rng(0).normal(0, 0.1, 200)
    with pytest.raises(ValueError, match="criterion"):
        auto_queue_size(x, DT, criterion="rmse")
    with pytest.raises(ValueError, match="reference"):
        auto_queue_size(x, DT, criterion="mse", reference="middle")
    with pytest.raises(ValueError, match="max_queue"):
        auto_queue_size(x, DT, criterion="mse", max_queue=0)
    with pytest.raises(ValueError, match="max_queue"):
        auto_queue_size(x, DT, criterion="mse", max_queue=199)
    with pytest.raises(ValueError, match="degree"):
        estimate_position_noise(x, DT, degree=7)
    with pytest.raises(ValueError, match="weights"):
        PositionNoise(0.1, 0.0, 0.1, DT, 0, 12).filter_variance([1.0, 1.0])
    from energy_model.noise import derivative_weights, motion_power, predicted_velocity_mse

    with pytest.raises(ValueError, match="derivative_weights"):
        derivative_weights(3, 3)
    with pytest.raises(ValueError, match="window"):
        motion_power(x, DT, 3, PositionNoise(0.1, 0.0, 0.1, DT, 0, 12))
    with pytest.raises(ValueError, match="queue_sizes"):
        predicted_velocity_mse(x, DT, [0, 3])


@pytest.mark.parametrize("Q", [1, 4, 9])
def test_filter_variance_matches_velocity_variance(Q):
    from energy_model.velocity import optimal_weights

    noise = PositionNoise(0.2, 0.03, 1.0, DT, 0, 12)
    assert_allclose(
        noise.filter_variance(optimal_weights(Q)) / DT**2, noise.velocity_variance(Q), rtol=1e-12
    )
    # and the random-walk part against Monte Carlo of a pure random walk
    rng = np.random.default_rng(Q)
    rw = np.cumsum(rng.normal(0, np.sqrt(0.03 * DT), (4000, 200)), axis=1)
    w = optimal_weights(Q)[::-1]
    realised = np.var(rw[:, 100 : 101 + Q] @ w)
    assert_allclose(realised, PositionNoise(0.0, 0.03, 1.0, DT, 0, 12).filter_variance(w), rtol=0.1)
