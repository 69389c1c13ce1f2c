"""Bias and variance of the IPC estimate (Eq. 3.3-3.5) and the unbiased estimator.

Checked two independent ways: Gauss-Hermite quadrature (exact for these polynomials) and Monte
Carlo with 1e6 draws per point, within 4 standard errors. The standard error of the sample
variance uses the sample 4th central moment, ``sqrt((m4 - m2^2) / N)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

import energy_model
from energy_model.statistics import power_bias, power_polynomial, power_variance, unbiased_power
from energy_model.tractive import TractiveModel

N_DRAWS = 1_000_000
MODELS = {
    # Table 5.1 fit of the thesis robot (shared Km, Kv; grass Kt)
    "robot": TractiveModel(Km=0.848, Kv=1.698, Kt=8.98),
    # large copper loss, moderate drag
    "lossy": TractiveModel(Km=0.03, Kv=0.5, Kt=40.0),
    # downhill: Kt < 0 (regeneration)
    "downhill": TractiveModel(Km=0.02, Kv=1.2, Kt=-25.0),
}
SPEEDS = [0.0, 0.4, 1.0, 2.5]
SIGMAS = [0.05, 0.3, 1.0]


def _draw(model, speed, sigma, seed):
    rng = np.random.default_rng(seed)
    vh = speed + sigma * rng.standard_normal(N_DRAWS)
    return vh, model.power(vh)


@pytest.mark.parametrize("sigma", SIGMAS)
@pytest.mark.parametrize("speed", SPEEDS)
@pytest.mark.parametrize("name", sorted(MODELS))
def test_monte_carlo_bias_variance_and_unbiased_mean(name, speed, sigma):
    model = MODELS[name]
    seed = 1_000 * SIGMAS.index(sigma) + 100 * SPEEDS.index(speed) + sorted(MODELS).index(name)
    vh, p = _draw(model, speed, sigma, seed)
    truth = model.power(speed)

    # bias: E[P(vh)] - P(v)
    mean = p.mean()
    centred = p - mean
    m2 = np.mean(centred**2)
    se_mean = math.sqrt(m2 / N_DRAWS)
    assert abs((mean - truth) - power_bias(model, speed, sigma)) < 4 * se_mean

    # variance, with the standard error of a variance estimate from the 4th central moment
    var_hat = p.var(ddof=1)
    m4 = np.mean(centred**4)
    se_var = math.sqrt((m4 - m2 * m2) / N_DRAWS)
    assert abs(var_hat - power_variance(model, speed, sigma)) < 4 * se_var

    # unbiased estimator: its mean is P(v)
    pu = unbiased_power(model, vh, sigma)
    se_u = pu.std(ddof=1) / math.sqrt(N_DRAWS)
    assert abs(pu.mean() - truth) < 4 * se_u


def test_monte_carlo_detects_the_s8_term():
    """The thesis's three-term variance (no s^8 term) is rejected by Monte Carlo where the
    exact variance is not: the fourth term matters at large sigma."""
    model = MODELS["robot"]
    speed, sigma = 0.0, 2.0
    vh, p = _draw(model, speed, sigma, 77)
    centred = p - p.mean()
    m2 = np.mean(centred**2)
    se_var = math.sqrt((np.mean(centred**4) - m2 * m2) / N_DRAWS)
    exact = power_variance(model, speed, sigma)
    c4 = 96 * model.Km**2 * model.Kv**4
    three_terms = exact - c4 * sigma**8
    assert abs(p.var(ddof=1) - exact) < 4 * se_var
    assert abs(p.var(ddof=1) - three_terms) > 20 * se_var


def _gauss_hermite_moments(model, speed, sigma):
    """Mean and variance of P(v + sigma*z), z ~ N(0, 1), by 12-node Gauss-Hermite (exact for
    polynomials up to degree 23; P^2 has degree 8)."""
    z, w = np.polynomial.hermite_e.hermegauss(12)
    w = w / w.sum()
    p = model.power(speed + sigma * z)
    mean = w @ p
    return mean, w @ (p - mean) ** 2, w @ unbiased_power(model, speed + sigma * z, sigma)


@settings(max_examples=80, deadline=None)
@given(
    km=st.floats(0.0, 2.0),
    kv=st.floats(0.0, 3.0),
    kt=st.floats(-100.0, 200.0),
    speed=st.floats(-1.0, 5.0),
    sigma=st.floats(0.0, 2.0),
)
def test_property_closed_forms_equal_quadrature(km, kv, kt, speed, sigma):
    model = TractiveModel(Km=km, Kv=kv, Kt=kt)
    mean, var, mean_u = _gauss_hermite_moments(model, speed, sigma)
    truth = model.power(speed)
    coeffs = np.abs(power_polynomial(model))
    scale = coeffs @ (abs(speed) + 4 * sigma + 1.0) ** np.arange(5)  # bounds |P| on the nodes
    assert abs((mean - truth) - power_bias(model, speed, sigma)) <= 1e-11 * scale
    assert abs(var - power_variance(model, speed, sigma)) <= 1e-10 * scale**2
    assert abs(mean_u - truth) <= 1e-11 * scale


def test_power_polynomial_matches_model():
    model = MODELS["downhill"]
    v = np.linspace(-1, 4, 11)
    assert_allclose(np.polynomial.polynomial.polyval(v, power_polynomial(model)), model.power(v))


def test_zero_sigma_is_exact():
    model = MODELS["lossy"]
    v = np.array([0.0, 0.7, 3.0])
    assert_allclose(power_bias(model, v, 0.0), 0.0, atol=0)
    assert_allclose(power_variance(model, v, 0.0), 0.0, atol=0)
    assert_allclose(unbiased_power(model, v, 0.0), model.power(v), rtol=1e-14)


def test_first_variance_term_is_the_squared_derivative():
    """For small sigma, Var ~ P'(v)^2 * sigma^2 (the delta method)."""
    model = MODELS["robot"]
    v = np.array([0.3, 1.0, 2.0])
    s = 1e-4
    assert_allclose(power_variance(model, v, s) / s**2, model.power_derivative(v) ** 2, rtol=1e-5)


def test_broadcasting_and_scalars():
    model = MODELS["robot"]
    speed = np.array([0.0, 0.5, 1.0, 2.0])[:, None]
    sigma = np.array([0.1, 0.2, 0.5])
    for fn in (power_bias, power_variance, unbiased_power):
        grid = fn(model, speed, sigma)
        assert grid.shape == (4, 3)
        for i in range(4):
            for j in range(3):
                scalar = fn(model, float(speed[i, 0]), float(sigma[j]))
                assert isinstance(scalar, float)
                assert_allclose(grid[i, j], scalar, rtol=1e-15)
    assert energy_model.power_variance is power_variance


@pytest.mark.parametrize("fn", [power_bias, power_variance, unbiased_power])
def test_bad_input(fn):
    model = MODELS["robot"]
    with pytest.raises(ValueError, match="sigma_v"):
        fn(model, 1.0, -0.1)
    with pytest.raises(ValueError, match="sigma_v"):
        fn(model, 1.0, float("nan"))
    with pytest.raises(ValueError, match="speed"):
        fn(model, [1.0, float("nan")], 0.1)
    with pytest.raises(ValueError, match="model"):
        fn({"Km": 1.0}, 1.0, 0.1)
    with pytest.raises(ValueError, match="broadcast"):
        fn(model, [1.0, 2.0, 3.0], [0.1, 0.2])
