"""The fit at fixed Km and the full fit with its fallback: simulate -> identify -> recover,
the three stages (fitted, restarted, Km fixed) and their notes, and the errors."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model.identification import (
    FallbackIdentification,
    IdentificationError,
    fit_at_fixed_km,
    identify_parameters,
    identify_with_fallback,
)
from energy_model.studies.simulation import TRUE_KM, TRUE_KV
from energy_model.tractive import TractiveModel

TRUTH = {"Km": 0.05, "Kv": 0.8, "Kt": {"grass": 45.0, "gravel": 35.0, "asphalt": 30.0}}
SPEEDS = [0.2, 0.4, 0.7, 1.0]
# the robot of the chapter-5 simulation, two speeds per terrain (where Km is on a ridge)
ROBOT_KT = {"grass": 8.9, "gravel": 7.5, "asphalt": 7.1}


def _trials(truth, speeds, per_speed, *, noise_w=0.0, speed_std=0.0, seed=0):
    rng = np.random.default_rng(seed)
    v, p, terrain = [], [], []
    for t, kt in truth["Kt"].items():
        model = TractiveModel(truth["Km"], truth["Kv"], kt)
        for s in speeds:
            for _ in range(per_speed):
                vi = s + rng.normal(0.0, speed_std) if speed_std else s
                v.append(vi)
                terrain.append(t)
                p.append(float(model.power(vi)) + (rng.normal(0.0, noise_w) if noise_w else 0.0))
    return np.array(v), np.array(p), terrain


def _ridge_trials():
    """Two speeds per terrain, 9 trials each, 3 W noise: the plain fit runs out of
    evaluations along the Km ridge (as for the trials of ``evplan reproduce``)."""
    truth = {"Km": TRUE_KM, "Kv": TRUE_KV, "Kt": ROBOT_KT}
    return _trials(truth, (0.39, 0.96), 9, noise_w=3.0, speed_std=0.01, seed=2)


# along the ridge every start spends its whole budget: a smaller one keeps the tests quick
RIDGE_NFEV = 300


def test_fixed_km_recovers_kv_and_kt_exactly_from_noise_free_trials():
    v, p, terrain = _trials(TRUTH, SPEEDS, 1)
    fit = fit_at_fixed_km(v, p, terrain, TRUTH["Km"])
    assert_allclose([fit.Kv, *fit.Kt.values()], [TRUTH["Kv"], *TRUTH["Kt"].values()], rtol=1e-9)
    assert fit.Km == TRUTH["Km"] and fit.fixed == {"Km": TRUTH["Km"]}
    assert fit.rmse_w < 1e-9


def test_fixed_km_recovers_kv_and_kt_from_noisy_trials_within_their_intervals():
    v, p, terrain = _trials(TRUTH, SPEEDS, 9, noise_w=0.5, seed=4)
    fit = fit_at_fixed_km(v, p, terrain, TRUTH["Km"])
    ci = fit.confidence_intervals
    assert ci["Km"] == (TRUTH["Km"], TRUTH["Km"]) and fit.standard_errors["Km"] == 0.0
    assert ci["Kv"][0] <= TRUTH["Kv"] <= ci["Kv"][1]
    for t, kt in TRUTH["Kt"].items():
        assert ci[f"Kt[{t}]"][0] <= kt <= ci[f"Kt[{t}]"][1]
    assert_allclose(fit.Kv, TRUTH["Kv"], rtol=0.05)
    assert_allclose(list(fit.Kt.values()), list(TRUTH["Kt"].values()), rtol=0.01)
    # the residual spread is the noise's: 0.5 W
    assert 0.35 < fit.rmse_w < 0.65
    # degrees of freedom count only Kv and the three Kt
    assert fit.dof == len(v) - 4
    assert np.all(fit.covariance[0] == 0.0) and np.all(fit.covariance[:, 0] == 0.0)
    assert "Km fixed at 0.05 W/N^2" in fit.message


def test_fixed_km_at_the_plain_fits_km_is_the_plain_fit():
    v, p, terrain = _trials(TRUTH, SPEEDS, 3, noise_w=0.5, seed=7)
    full = identify_parameters(v, p, terrain)
    profile = fit_at_fixed_km(v, p, terrain, full.Km)
    assert_allclose([profile.Kv, *profile.Kt.values()], [full.Kv, *full.Kt.values()], rtol=1e-6)
    assert profile.rmse_w <= full.rmse_w * (1 + 1e-9)


def test_plain_fit_succeeds_no_note_same_numbers():
    v, p, terrain = _trials(TRUTH, SPEEDS, 3, noise_w=0.5, seed=1)
    out = identify_with_fallback(v, p, terrain, km_fallback=1.0)
    plain = identify_parameters(v, p, terrain)
    assert isinstance(out, FallbackIdentification)
    assert out.stage == "fitted" and out.note is None and not out.km_fixed
    assert out.fit.parameters == plain.parameters
    assert out.fit.confidence_intervals == plain.confidence_intervals


def test_ridge_falls_back_on_the_fixed_km_and_says_why():
    v, p, terrain = _ridge_trials()
    with pytest.raises(IdentificationError, match="maximum number of function evaluations"):
        identify_parameters(v, p, terrain, max_nfev=RIDGE_NFEV)
    out = identify_with_fallback(
        v, p, terrain, km_fallback=TRUE_KM, km_fallback_source="known", max_nfev=RIDGE_NFEV
    )
    assert out.stage == "fixed_km" and out.km_fixed
    profile = fit_at_fixed_km(v, p, terrain, TRUE_KM)
    assert out.fit.parameters == profile.parameters
    assert out.fit.confidence_intervals["Km"] == (TRUE_KM, TRUE_KM)
    note = out.note
    assert note.startswith("full fit failed") and "not identifiable" in note
    assert f"Km fixed at {TRUE_KM:.6g} W/N^2 (known)" in note
    # the ridge: the fit at ten times the Km is (slightly) better, as the note reports
    far = fit_at_fixed_km(v, p, terrain, 10 * TRUE_KM)
    assert far.rmse_w < profile.rmse_w < far.rmse_w + 0.1
    assert f"{profile.rmse_w:.4f} W at Km = {TRUE_KM:.6g}" in note
    assert f"{far.rmse_w:.4f} W at Km = {10 * TRUE_KM:.6g}" in note
    # the fixed-Km fit is still a fit of the trials: the noise is 3 W
    assert 2.0 < out.fit.rmse_w < 4.0
    assert_allclose(out.fit.Kv, TRUE_KV, rtol=0.25)


def test_ridge_without_fallback_raises_the_optimizers_error():
    v, p, terrain = _ridge_trials()
    with pytest.raises(IdentificationError) as info:
        identify_with_fallback(v, p, terrain, max_nfev=RIDGE_NFEV)
    assert info.value.reason == "optimizer"
    assert "maximum number of function evaluations" in info.value.optimizer_message


def test_restart_from_the_fixed_km_fit_when_the_default_starts_fail():
    # noise-free: from the fit at the true Km the full fit converges at once, while the
    # default starts need more than 4 evaluations
    v, p, terrain = _trials(TRUTH, SPEEDS, 1)
    with pytest.raises(IdentificationError):
        identify_parameters(v, p, terrain, max_nfev=4)
    out = identify_with_fallback(v, p, terrain, km_fallback=TRUTH["Km"], max_nfev=4)
    assert out.stage == "restarted" and not out.km_fixed
    assert out.note.startswith("Km, Kv, Kt per terrain fitted, started from the fit at Km = 0.05")
    assert_allclose([out.fit.Km, out.fit.Kv], [TRUTH["Km"], TRUTH["Kv"]], rtol=1e-9)


def test_one_speed_per_terrain_is_singular_even_with_a_fallback():
    terrain = ["grass", "grass", "gravel", "gravel", "asphalt", "asphalt"]
    speed = [0.5] * 6
    power = [80.0, 81.0, 60.0, 61.0, 50.0, 49.0]
    with pytest.raises(IdentificationError) as info:
        identify_with_fallback(speed, power, terrain, km_fallback=0.5)
    assert info.value.reason == "singular" and "not identifiable" in str(info.value)
    with pytest.raises(IdentificationError, match="Kv and Kt are not identifiable"):
        fit_at_fixed_km(speed, power, terrain, 0.5)


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda v, p, t: fit_at_fixed_km(v, p, t, -1.0), "km must be finite and non-negative"),
        (lambda v, p, t: fit_at_fixed_km(v, p, t, float("nan")), "km must be finite"),
        (lambda v, p, t: fit_at_fixed_km(v, p, t, "x"), "km must be a number"),
        (lambda v, p, t: fit_at_fixed_km(v[:1], p[:1], t[:1], 0.1), "trials"),
        (lambda v, p, t: fit_at_fixed_km(v, p[:-1], t, 0.1), "mean_power_w"),
        (lambda v, p, t: fit_at_fixed_km(v, p, t, 0.1, confidence=2), "confidence"),
        (lambda v, p, t: identify_with_fallback(v, p, t, km_fallback=-1), "km_fallback"),
        (lambda v, p, t: identify_with_fallback(v, p, t, km_fallback="a"), "km_fallback"),
    ],
)
def test_bad_input_names_the_argument(call, name):
    v, p, terrain = _trials(TRUTH, SPEEDS, 1)
    with pytest.raises(ValueError, match=name):
        call(v, p, terrain)


def test_too_few_trials_for_the_fixed_km_fit_names_the_count():
    # two terrains, Km fixed: three parameters (Kv, two Kt), two trials
    with pytest.raises(ValueError, match="2 trials are fewer than the 3 parameters"):
        fit_at_fixed_km([0.5, 1.0], [50.0, 70.0], ["a", "b"], 0.1)
