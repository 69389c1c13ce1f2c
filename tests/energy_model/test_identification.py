"""Parameter identification: simulate -> identify -> recover, interval coverage, Table 5.1."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import energy_model
from energy_model.identification import (
    IdentificationError,
    IdentificationResult,
    identify_parameters,
)
from energy_model.tractive import TractiveModel

TRUTH = {"Km": 0.05, "Kv": 0.8, "Kt": {"grass": 45.0, "gravel": 35.0, "asphalt": 30.0}}
SPEEDS = [0.2, 0.4, 0.7, 1.0]

# Table 5.1 of the thesis: terrain, mean speed [m/s], mean power [W], power std [W];
# 9 trials per row.
TABLE_5_1 = [
    ("grass", 0.39, 78.79, 5.59),
    ("grass", 0.96, 102.03, 2.95),
    ("gravel", 0.39, 54.14, 3.64),
    ("gravel", 0.96, 79.66, 4.51),
    ("asphalt", 0.38, 47.06, 1.52),
    ("asphalt", 0.95, 75.49, 3.57),
]


def _design(trials_per_speed=9):
    terrain, speed = [], []
    for t in TRUTH["Kt"]:
        for v in SPEEDS:
            terrain += [t] * trials_per_speed
            speed += [v] * trials_per_speed
    speed = np.asarray(speed)
    power = np.array(
        [
            TractiveModel(TRUTH["Km"], TRUTH["Kv"], TRUTH["Kt"][t]).power(v)
            for t, v in zip(terrain, speed, strict=True)
        ]
    )
    return speed, power, terrain


def _truth_vector():
    return [TRUTH["Km"], TRUTH["Kv"], *TRUTH["Kt"].values()]


def test_noise_free_data_recovers_the_parameters_exactly():
    speed, power, terrain = _design(trials_per_speed=1)
    result = identify_parameters(speed, power, terrain)
    assert isinstance(result, IdentificationResult)
    assert result.parameter_names == ("Km", "Kv", "Kt[grass]", "Kt[gravel]", "Kt[asphalt]")
    assert_allclose([result.Km, result.Kv, *result.Kt.values()], _truth_vector(), rtol=1e-7)
    assert result.rmse_w < 1e-8
    assert result.dof == 12 - 5


def test_simulate_identify_recover_within_confidence_intervals():
    speed, power, terrain = _design()
    rng = np.random.default_rng(11)
    noisy = power + rng.normal(0.0, 2.0, power.size)
    # one data set, five parameters: 99 % intervals (the 95 % coverage is tested below)
    result = identify_parameters(speed, noisy, terrain, confidence=0.99)
    for name, value in zip(result.parameter_names, _truth_vector(), strict=True):
        lo, hi = result.confidence_intervals[name]
        assert lo <= value <= hi, (name, value, lo, hi)
        assert result.standard_errors[name] > 0
    # residuals: model minus measurement, their RMSE near the noise level
    assert_allclose(
        result.residuals_w,
        [result.model(t).power(v) - p for t, v, p in zip(terrain, speed, noisy, strict=True)],
        rtol=1e-12,
        atol=1e-12,
    )
    assert_allclose(result.rmse_w, np.sqrt(np.mean(result.residuals_w**2)))
    assert 1.5 < result.rmse_w < 2.5
    assert "poorly determined" not in result.message
    assert result.covariance.shape == (5, 5)
    assert np.all(np.linalg.eigvalsh(result.covariance) > 0)
    assert energy_model.identify_parameters is identify_parameters


def test_confidence_intervals_have_their_nominal_coverage():
    """Over 200 independent noisy data sets the 95 % intervals cover the truth about 95 % of the
    time (binomial standard error 1.5 %; accepted range 90-99 %). Started from the truth for
    speed; the default multi-start reaches the same optimum (checked on the first 5)."""
    speed, power, terrain = _design()
    rng = np.random.default_rng(5)
    truth = _truth_vector()
    hits = np.zeros(5)
    reps = 200
    for rep in range(reps):
        noisy = power + rng.normal(0.0, 2.0, power.size)
        result = identify_parameters(speed, noisy, terrain, initial=TRUTH)
        if rep < 5:
            default = identify_parameters(speed, noisy, terrain)
            assert_allclose(default.Km, result.Km, rtol=1e-6)
            assert_allclose(list(default.Kt.values()), list(result.Kt.values()), rtol=1e-6)
        for k, name in enumerate(result.parameter_names):
            lo, hi = result.confidence_intervals[name]
            hits[k] += lo <= truth[k] <= hi
    coverage = hits / reps
    assert np.all(coverage >= 0.90), coverage
    assert np.all(coverage <= 0.99), coverage


def test_weighted_fit_with_absolute_sigma():
    """Heteroscedastic noise with known std: the weighted fit's standardised residuals have
    unit variance, and absolute_sigma intervals come from the std alone."""
    speed, power, terrain = _design()
    rng = np.random.default_rng(3)
    std = 0.5 + 3.0 * speed
    noisy = power + rng.normal(0.0, 1.0, power.size) * std
    result = identify_parameters(speed, noisy, terrain, power_std_w=std, absolute_sigma=True)
    z = result.residuals_w / std
    assert 0.75 < np.sqrt(np.sum(z**2) / result.dof) < 1.25
    for name, value in zip(result.parameter_names, _truth_vector(), strict=True):
        # one data set, five parameters: check at 3.5 standard errors (coverage of the
        # 95 % intervals is tested over many data sets above)
        assert abs(result.parameters[name] - value) < 3.5 * result.standard_errors[name], name
    # absolute_sigma: intervals use the normal quantile and the std alone
    plain = identify_parameters(speed, noisy, terrain, power_std_w=std)
    ratio = result.standard_errors["Km"] / plain.standard_errors["Km"]
    assert_allclose(ratio, 1.0 / np.sqrt(np.sum(z**2) / result.dof), rtol=1e-6)


def test_model_per_terrain():
    speed, power, terrain = _design(trials_per_speed=1)
    result = identify_parameters(speed, power, terrain)
    m = result.model("gravel")
    assert isinstance(m, TractiveModel)
    assert m.Kt == result.Kt["gravel"] and m.Km == result.Km and m.Kv == result.Kv
    assert result.terrains == ("grass", "gravel", "asphalt")
    with pytest.raises(ValueError, match="sand"):
        result.model("sand")


def test_identified_model_is_a_vehicle_with_the_same_power():
    """The thesis parameters per terrain, as a Vehicle on flat ground at constant speed, give
    the identified model's power through the one physics (energy_model.power)."""
    from energy_model.power import battery_power
    from energy_model.vehicle import Vehicle

    speed, power, terrain = _design(trials_per_speed=1)
    result = identify_parameters(speed, power, terrain)
    robot = Vehicle(
        Km=result.Km, Kv=result.Kv, Kt=dict(result.Kt), mass_kg=50.0, drivetrain_efficiency=1.0
    )
    per_sample = battery_power(robot, speed, terrain=np.asarray(terrain))
    expected = [result.model(t).power(v) for t, v in zip(terrain, speed, strict=True)]
    assert_allclose(per_sample, expected, rtol=1e-15)
    for t in result.terrains:
        assert robot.tractive(t) == result.model(t)


def _table_arrays():
    terrain = [r[0] for r in TABLE_5_1]
    speed = np.array([r[1] for r in TABLE_5_1])
    power = np.array([r[2] for r in TABLE_5_1])
    std = np.array([r[3] for r in TABLE_5_1])
    return speed, power, terrain, std


def test_table_5_1_achieved_fit():
    """The fit to the six published row means (5 parameters, 1 residual degree of freedom).

    The residuals are consistent with the per-trial scatter of the table: each within twice
    its row's trial std, and their RMSE below the pooled trial std. They are not within the
    standard error of the row means (std/3): a lack-of-fit F test gives F = 17.2 on (1, 48)
    degrees of freedom, so shared Km and Kv cannot explain all six row means to their own
    precision. With two speeds per terrain the parameters are weakly identified (Km and the
    Kt's are almost perfectly correlated), hence the wide intervals.
    """
    speed, power, terrain, std = _table_arrays()
    result = identify_parameters(speed, power, terrain)
    assert_allclose(result.Km, 0.84807, rtol=1e-4)
    assert_allclose(result.Kv, 1.69782, rtol=1e-4)
    assert_allclose(
        [result.Kt["grass"], result.Kt["gravel"], result.Kt["asphalt"]],
        [8.98007, 7.54807, 7.20879],
        rtol=1e-4,
    )
    assert_allclose(result.rmse_w, 2.16985, rtol=1e-4)
    assert result.dof == 1
    # consistent with the per-trial std of each row
    assert np.all(np.abs(result.residuals_w) < 2 * std)
    pooled_trial_std = math.sqrt(np.mean(std**2))
    assert result.rmse_w < pooled_trial_std
    # lack-of-fit F test against the pure error of the 9 trials per row
    pure_error = 8 * np.sum(std**2) / (6 * 9 - 6)
    lack_of_fit = 9 * np.sum(result.residuals_w**2) / result.dof
    assert_allclose(lack_of_fit / pure_error, 17.23, rtol=2e-3)
    assert "poorly determined" in result.message and "Km" in result.message
    # weak identification: Km and Kt strongly anti-correlated
    cov = result.covariance
    corr = cov[0, 2] / math.sqrt(cov[0, 0] * cov[2, 2])
    assert corr < -0.99


def test_table_5_1_expanded_to_nine_trials_per_row():
    """Nine synthetic trials per row with exactly the row's mean and std (speed at the row
    mean): the same estimates, with residual variance now pooling within-row scatter."""
    speed, power, terrain, std = _table_arrays()
    z = np.linspace(-1.0, 1.0, 9)
    z = (z - z.mean()) / z.std(ddof=1)
    v9 = np.repeat(speed, 9)
    p9 = (power[:, None] + std[:, None] * z[None, :]).ravel()
    t9 = [t for t in terrain for _ in range(9)]
    means = identify_parameters(speed, power, terrain)
    trials = identify_parameters(v9, p9, t9)
    assert_allclose(trials.Km, means.Km, rtol=1e-4)
    assert_allclose(list(trials.Kt.values()), list(means.Kt.values()), rtol=1e-4)
    assert trials.dof == 54 - 5
    # the residual sum of squares splits into within-row and lack-of-fit parts
    rss = np.sum(trials.residuals_w**2)
    assert_allclose(rss, 8 * np.sum(std**2) + 9 * np.sum(means.residuals_w**2), rtol=1e-6)
    for name, value in means.parameters.items():
        lo, hi = trials.confidence_intervals[name]
        assert lo <= value <= hi


def test_failed_fit_carries_the_optimizer_message():
    speed, power, terrain = _design(trials_per_speed=1)
    with pytest.raises(IdentificationError) as info:
        identify_parameters(speed, power * 1.3 + 5.0, terrain, max_nfev=1)
    assert "maximum number of function evaluations" in info.value.optimizer_message
    assert info.value.optimizer_message in str(info.value)
    assert isinstance(info.value, ValueError)


def test_unidentifiable_design_is_an_error():
    """One speed per terrain: Km, Kv and the Kt's cannot be separated."""
    terrain = ["grass", "grass", "gravel", "gravel", "asphalt", "asphalt"]
    speed = [0.5] * 6
    power = [80.0, 81.0, 60.0, 61.0, 50.0, 49.0]
    with pytest.raises(IdentificationError, match="not identifiable"):
        identify_parameters(speed, power, terrain)


@pytest.mark.parametrize(
    "args, kwargs, name",
    [
        (([0.4, 1.0, 0.4], [50.0, 70.0], ["a", "a", "a"]), {}, "mean_power_w"),
        (([0.4, 1.0, 0.4], [50.0, 70.0, 52.0], ["a", "a"]), {}, "terrain"),
        (([0.4, float("nan"), 0.4], [50.0, 70.0, 52.0], ["a"] * 3), {}, "mean_speed_mps"),
        (([0.4, 1.0, 0.4], [50.0, float("inf"), 52.0], ["a"] * 3), {}, "mean_power_w"),
        (([0.4, 1.0], [50.0, 70.0], ["a", "a"]), {}, "fewer than the 3 parameters"),
        (([0.4, 1.0, 0.4], [50.0, 70.0, 52.0], ["a", "a", "b"]), {}, "fewer than the 4"),
        (([-0.4, 1.0, 0.4], [50.0, 70.0, 52.0], ["a"] * 3), {}, "mean_speed_mps"),
        (([0.4, 1.0, 0.4], [50.0, 70.0, 52.0], "aaa"), {}, "terrain"),
        (
            ([0.4, 1.0, 0.4], [50.0, 70.0, 52.0], ["a"] * 3),
            {"power_std_w": [1.0, 0.0, 1.0]},
            "power_std_w",
        ),
        (([0.4, 1.0, 0.4], [50.0, 70.0, 52.0], ["a"] * 3), {"power_std_w": [1.0]}, "power_std_w"),
        (([0.4, 1.0, 0.4], [50.0, 70.0, 52.0], ["a"] * 3), {"confidence": 1.5}, "confidence"),
        (([0.4, 1.0, 0.4], [50.0, 70.0, 52.0], ["a"] * 3), {"initial": {"Km": 1.0}}, "initial"),
        (([[0.4, 1.0, 0.4]], [50.0, 70.0, 52.0], ["a"] * 3), {}, "mean_speed_mps"),
    ],
)
def test_bad_input(args, kwargs, name):
    with pytest.raises(ValueError, match=name):
        identify_parameters(*args, **kwargs)


def test_fit_does_not_depend_on_trial_order():
    speed, power, terrain = _design(trials_per_speed=3)
    noisy = power + np.random.default_rng(8).normal(0.0, 2.0, power.size)
    base = identify_parameters(speed, noisy, terrain)
    perm = np.random.default_rng(1).permutation(power.size)
    shuffled = identify_parameters(speed[perm], noisy[perm], [terrain[i] for i in perm])
    assert_allclose(shuffled.Km, base.Km, rtol=1e-6)
    assert_allclose(shuffled.Kv, base.Kv, rtol=1e-6)
    for t in base.Kt:
        assert_allclose(shuffled.Kt[t], base.Kt[t], rtol=1e-6)
        lo, hi = base.confidence_intervals[f"Kt[{t}]"]
        lo2, hi2 = shuffled.confidence_intervals[f"Kt[{t}]"]
        assert_allclose([lo2, hi2], [lo, hi], rtol=1e-5)
    # residuals agree to 1e-6 W (the optimum is located to about 1e-8 relative)
    assert_allclose(shuffled.residuals_w, base.residuals_w[perm], rtol=0, atol=1e-6)


def test_identified_vehicle_is_the_one_vehicle():
    """identify -> vehicle -> power: the vehicle reproduces the identified model per terrain."""
    from energy_model.vehicle import Vehicle, VehicleError

    truth = {"Km": 0.8, "Kv": 1.7, "Kt": {"grass": 9.0, "gravel": 7.5}}
    speeds, powers, terrains = [], [], []
    for terrain, kt in truth["Kt"].items():
        for v in (0.3, 0.5, 0.8, 1.1):
            f = truth["Kv"] * v * v + kt
            speeds.append(v)
            powers.append(truth["Km"] * f * f + f * v)
            terrains.append(terrain)
    fit = identify_parameters(speeds, powers, terrains)
    vehicle = fit.vehicle(mass_kg=50.0, drivetrain_efficiency=0.7, regen_efficiency=0.4)
    assert isinstance(vehicle, Vehicle)
    assert vehicle.regen_efficiency == 0.4 and vehicle.auxiliary_power_w == 0.0
    for terrain in truth["Kt"]:
        np.testing.assert_allclose(
            vehicle.tractive(terrain).power(np.array(speeds)),
            fit.model(terrain).power(np.array(speeds)),
            rtol=1e-12,
        )
        np.testing.assert_allclose(vehicle.kt(terrain), truth["Kt"][terrain], rtol=1e-6)
    with pytest.raises(ValueError, match="Km"):
        fit.vehicle(mass_kg=50.0, drivetrain_efficiency=0.7, Km=1.0)
    with pytest.raises(VehicleError, match="vehicle.mass_kg"):
        fit.vehicle(mass_kg=-1.0, drivetrain_efficiency=0.7)
