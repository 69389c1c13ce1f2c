"""Trial simulator: rates, error statistics per model against Table 5.3, mean powers against
Table 5.1, geometry of the streams, determinism, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import trapezoid

from energy_model.gnss import geodetic_to_enu, trim_stages
from energy_model.studies.simulation import (
    ERROR_MODELS,
    TABLE_5_1,
    TABLE_5_3,
    TRUE_KM,
    TRUE_KV,
    WHITE_STD_M,
    gauss_markov,
    positioning_error,
    simulate_campaign,
    simulate_trial,
    true_model,
)
from energy_model.tractive import TractiveModel


@pytest.fixture(scope="module")
def campaign():
    return simulate_campaign(seed=11, trials_per_condition=20)


def _trim_window(trial):
    sl = trim_stages(trial.ref_speed_mps, 0.75 * trial.target_speed_mps)
    return trial.ref_time_s[sl][0], trial.ref_time_s[sl][-1], sl


def test_stream_rates_and_lengths():
    tr = simulate_trial("gravel", 1.0, seed=1)
    assert_allclose(np.diff(tr.gnss_time_s), 0.2, atol=1e-9)
    assert_allclose(np.diff(tr.ref_time_s), 0.005, atol=1e-9)
    assert_allclose(np.diff(tr.elec_time_s), 1.0, atol=1e-9)
    assert tr.voltage_v.shape == tr.current_a.shape == (tr.elec_time_s.size, 2)
    assert tr.ref_position_enu_m.shape == (tr.ref_time_s.size, 2)
    assert tr.lat_deg.shape == tr.lon_deg.shape == tr.height_m.shape == tr.gnss_time_s.shape
    # cruise of about 450 fixes at 1 m/s (thesis: 450 points), 900 at 0.4 m/s
    t0, t1, _ = _trim_window(tr)
    n_cruise = np.count_nonzero((tr.gnss_time_s >= t0) & (tr.gnss_time_s <= t1))
    assert 440 <= n_cruise <= 480
    slow = simulate_trial("grass", 0.4, seed=2)
    t0, t1, _ = _trim_window(slow)
    assert 880 <= np.count_nonzero((slow.gnss_time_s >= t0) & (slow.gnss_time_s <= t1)) <= 960


@pytest.mark.parametrize("error_model", ["gaussian", "biased", "uniform"])
@pytest.mark.parametrize("condition", list(TABLE_5_3))
def test_iid_error_models_statistics(error_model, condition):
    rng = np.random.default_rng(3)
    n = 200_000
    along, cross, _ = positioning_error(n, 0.2, *condition, error_model, rng)
    mean, std = TABLE_5_3[condition]
    expect_mean = 0.0 if error_model == "gaussian" else mean
    se = std / np.sqrt(n)
    assert abs(along.mean() - expect_mean) < 4 * se
    assert abs(cross.mean()) < 4 * se
    assert_allclose(along.std(), std, rtol=0.01)
    assert_allclose(cross.std(), std, rtol=0.01)
    # lag-1 correlation zero for the i.i.d. models
    assert abs(np.corrcoef(along[1:], along[:-1])[0, 1]) < 0.01
    kurt = np.mean((along - along.mean()) ** 4) / along.var() ** 2
    assert_allclose(kurt, 1.8 if error_model == "uniform" else 3.0, atol=0.05)


@pytest.mark.parametrize("condition", list(TABLE_5_3))
def test_correlated_error_model_matches_table_5_3_over_the_ensemble(condition):
    rng = np.random.default_rng(4)
    mean, std = TABLE_5_3[condition]
    m, n = 300, 950
    along = np.array(
        [positioning_error(n, 0.2, *condition, "correlated", rng)[0] for _ in range(m)]
    )
    # ensemble of 300 trials: trial means are nearly independent, each of std ~ std
    assert abs(along.mean() - mean) < 4 * std / np.sqrt(m)
    assert_allclose(along.std(), std, rtol=0.12)
    # strongly correlated in time; the white part is what two-point differencing sees
    d = np.diff(along, axis=1)
    assert np.corrcoef(along[:, 1:].ravel(), along[:, :-1].ravel())[0, 1] > 0.95
    sw = WHITE_STD_M[condition[0]]
    sc2 = std**2 - sw**2
    rho = np.exp(-0.2 / 600.0)
    assert_allclose(d.var(), 2 * sw**2 + 2 * sc2 * (1 - rho), rtol=0.1)


def test_gauss_markov_equals_the_recursion():
    rho = np.exp(-0.2 / 0.3)
    a = gauss_markov(3000, 0.2, 1.5, 0.3, np.random.default_rng(1))
    rng = np.random.default_rng(1)
    w = rng.normal(0.0, 1.5 * np.sqrt(1 - rho**2), 3000)
    w[0] = rng.normal(0.0, 1.5)
    x = np.empty(3000)
    x[0] = w[0]
    for k in range(1, 3000):
        x[k] = rho * x[k - 1] + w[k]
    assert_allclose(a, x, atol=1e-12)


def test_gauss_markov_autocorrelation():
    rng = np.random.default_rng(5)
    x = np.array([gauss_markov(400, 1.0, 2.0, 10.0, rng) for _ in range(500)])
    assert_allclose(x.std(), 2.0, rtol=0.03)
    lag = 10
    c = np.mean(x[:, lag:] * x[:, :-lag]) / np.mean(x * x)
    assert_allclose(c, np.exp(-1.0), atol=0.03)


def test_campaign_design_and_mean_powers_match_table_5_1(campaign):
    keys = {(t.terrain, t.target_speed_mps) for t in campaign}
    assert keys == set(TABLE_5_1)
    assert len(campaign) == 6 * 20
    for key, (v_mean, v_std, d_mean, _, p_mean, p_std) in TABLE_5_1.items():
        trials = [t for t in campaign if (t.terrain, t.target_speed_mps) == key]
        powers, speeds, dists = [], [], []
        for tr in trials:
            t0, t1, sl = _trim_window(tr)
            m = (tr.elec_time_s >= t0) & (tr.elec_time_s <= t1)
            powers.append(tr.electrical_power_w[m].mean())
            speeds.append(tr.ref_speed_mps[sl].mean())
            dists.append(trapezoid(tr.ref_speed_mps[sl], tr.ref_time_s[sl]))
        k = len(trials)
        assert abs(np.mean(powers) - p_mean) < 4 * p_std / np.sqrt(k) + 0.5, key
        assert 0.4 * p_std < np.std(powers, ddof=1) < 1.8 * p_std + 0.5, key
        assert abs(np.mean(speeds) - v_mean) < 4 * v_std / np.sqrt(k) + 0.01, key
        assert abs(np.mean(dists) - d_mean) < 0.05 * d_mean, key


def test_electrical_power_is_true_model_plus_noise():
    tr = simulate_trial("asphalt", 1.0, seed=6)
    t0, t1, _ = _trim_window(tr)
    m = (tr.elec_time_s >= t0 + 2) & (tr.elec_time_s <= t1 - 2)
    v = np.interp(tr.elec_time_s[m], tr.ref_time_s, tr.true_speed_mps)
    resid = tr.electrical_power_w[m] - tr.true_model.power(v)
    assert abs(resid.mean()) < 4 * 4.0 / np.sqrt(m.sum())
    assert 2.0 < resid.std() < 5.0  # ripple 3 W plus sensor noise
    assert tr.true_model.Km == TRUE_KM and tr.true_model.Kv == TRUE_KV


@pytest.mark.parametrize("condition", list(TABLE_5_1))
def test_true_model_reproduces_table_power(condition):
    v, *_, p, _ = TABLE_5_1[condition]
    assert_allclose(true_model(*condition).power(v), p, rtol=1e-12)


def test_gnss_geometry_is_truth_plus_error():
    tr = simulate_trial("grass", 0.4, seed=7, error_model="biased")
    e, n, _ = geodetic_to_enu(tr.lat_deg, tr.lon_deg, tr.height_m, origin=tr.origin)
    gnss = np.column_stack([e, n])
    ref = np.column_stack(
        [np.interp(tr.gnss_time_s, tr.ref_time_s, tr.ref_position_enu_m[:, j]) for j in range(2)]
    )
    u = np.array([np.cos(tr.heading_rad), np.sin(tr.heading_rad)])
    un = np.array([-u[1], u[0]])
    d = gnss - ref
    # reference carries a 0.5 % odometry scale error: compare to the error within that
    scale_err = np.abs(d @ u - tr.gnss_error_along_m)
    assert np.max(scale_err) < 0.03 * 72
    assert_allclose(d @ un, tr.gnss_error_cross_m, atol=1e-6)
    assert_allclose(np.mean(d @ u), TABLE_5_3[("grass", 0.4)][0], atol=0.5)


def test_seeded_and_reproducible():
    a = simulate_trial("gravel", 0.4, seed=9)
    b = simulate_trial("gravel", 0.4, rng=np.random.default_rng(9))
    c = simulate_trial("gravel", 0.4, seed=10)
    assert_allclose(a.lat_deg, b.lat_deg)
    assert_allclose(a.current_a, b.current_a)
    assert not np.allclose(a.current_a[: c.current_a.shape[0]], c.current_a[: a.current_a.shape[0]])
    c1 = simulate_campaign(3, trials_per_condition=1)
    c2 = simulate_campaign(3, trials_per_condition=1)
    assert all(np.array_equal(x.lat_deg, y.lat_deg) for x, y in zip(c1, c2, strict=True))


@pytest.mark.parametrize("error_model", ERROR_MODELS)
def test_every_error_model_runs(error_model):
    tr = simulate_trial("asphalt", 0.4, seed=12, error_model=error_model)
    assert tr.error_model == error_model
    assert np.all(np.isfinite(tr.lat_deg))


@pytest.mark.parametrize(
    "args, kwargs, word",
    [
        (("sand", 0.4), {}, "terrain"),
        (("grass", 0.7), {}, "speed_mps"),
        (("grass", 0.4), {"error_model": "laplace"}, "error_model"),
        (("grass", 0.4), {"seed": 1, "rng": np.random.default_rng(1)}, "seed or rng"),
        (("grass", 0.4), {"gnss_rate_hz": 0.0}, "gnss_rate_hz"),
    ],
)
def test_simulate_trial_bad_input(args, kwargs, word):
    with pytest.raises(ValueError, match=word):
        simulate_trial(*args, **kwargs)


def test_campaign_bad_input():
    with pytest.raises(ValueError, match="trials_per_condition"):
        simulate_campaign(0, trials_per_condition=0)
    with pytest.raises(ValueError, match="sigma"):
        gauss_markov(10, 0.2, -1.0, 10.0, np.random.default_rng(0))


def test_true_parameters_are_the_identified_fit_of_table_5_1():
    from energy_model.identification import identify_parameters

    keys = list(TABLE_5_1)
    fit = identify_parameters(
        [TABLE_5_1[k][0] for k in keys], [TABLE_5_1[k][4] for k in keys], [k[0] for k in keys]
    )
    # Km lies on a flat ridge (interval [0, thousands]): agreement to 2 % is what is meaningful
    assert_allclose(fit.Km, TRUE_KM, rtol=0.02)
    assert_allclose(fit.Kv, TRUE_KV, rtol=0.02)
    model = TractiveModel(Km=TRUE_KM, Kv=TRUE_KV, Kt=fit.Kt["grass"])
    assert_allclose(model.power(0.39) - 78.79, fit.residuals_w[0], atol=0.05)
