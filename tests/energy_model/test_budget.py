"""The cooperative budget: check() raises only inside an expired within(), per context."""

from __future__ import annotations

import threading
import time

import pytest

from energy_model import budget
from energy_model.budget import BudgetExceeded


def test_check_outside_a_budget_never_raises():
    budget.check()
    assert budget.remaining_s() == float("inf")


def test_check_raises_once_the_budget_has_passed_and_names_it():
    with budget.within(0.01):
        budget.check()
        time.sleep(0.03)
        with pytest.raises(BudgetExceeded, match=r"budget of 0\.01 s") as info:
            budget.check()
    assert info.value.budget_s == 0.01
    budget.check()  # the block's end restores "no budget"


@pytest.mark.parametrize("bad", [0, -1.0, float("nan")])
def test_a_budget_must_be_positive(bad):
    with pytest.raises(ValueError, match="budget_s"):
        with budget.within(bad):
            pass


def test_budgets_are_per_thread():
    seen = {}

    def other():
        time.sleep(0.03)
        try:
            budget.check()
            seen["other"] = "ok"
        except BudgetExceeded:
            seen["other"] = "raised"

    with budget.within(0.01):
        t = threading.Thread(target=other)
        t.start()
        t.join()
    assert seen["other"] == "ok"


def test_the_planner_uses_the_same_budget():
    import planner
    import planner.budget
    import planner.errors

    assert planner.errors.BudgetExceeded is BudgetExceeded
    assert planner.BudgetExceeded is BudgetExceeded
    assert planner.budget.check is budget.check
    assert planner.budget.within is budget.within


def _slow_check(monkeypatch):
    """Each budget check first waits 20 ms, so a fit checks past a 10 ms budget at once."""
    real = budget.check

    def slow():
        time.sleep(0.02)
        real()

    monkeypatch.setattr(budget, "check", slow)


def test_a_trials_fit_stops_at_its_budget(monkeypatch):
    import numpy as np

    from energy_model.identification import identify_parameters

    v = np.repeat([1.0, 2.0, 3.0, 4.0], 3)
    terrain = ["a", "b", "c"] * 4
    kt = {"a": 700.0, "b": 1600.0, "c": 3300.0}
    f = 2.0 * v * v + np.array([kt[t] for t in terrain])
    p = 3e-5 * f * f + f * v
    fit = identify_parameters(v, p, terrain)  # unbounded: it finishes
    np.testing.assert_allclose(fit.Kv, 2.0, rtol=1e-6)
    _slow_check(monkeypatch)
    with budget.within(0.01), pytest.raises(BudgetExceeded):
        identify_parameters(v, p, terrain)


def test_a_series_calibration_stops_at_its_budget(monkeypatch):
    import numpy as np

    from energy_model.calibration import calibrate
    from energy_model.trace import Trace

    t = np.arange(600.0)
    speed = 5.0 + np.sin(t / 40.0)
    lat = np.full(t.size, 43.9)
    power = 900.0 * speed + 50.0
    trace = Trace(
        t, lat, lat + 81.3, np.zeros_like(t), channels={"speed_mps": speed, "power_w": power}
    )
    _slow_check(monkeypatch)
    with budget.within(0.01), pytest.raises(BudgetExceeded):
        calibrate([trace], fit=("Kv", "Kt"), mass_kg=1500.0)


def test_a_trip_estimate_stops_at_its_budget(monkeypatch):
    import numpy as np

    from energy_model.trace import Trace
    from energy_model.trip_energy import estimate_trip_energy
    from energy_model.vehicle import Vehicle

    rng = np.random.default_rng(3)
    t = np.arange(900.0)
    north_m = np.cumsum(5.0 + np.sin(t / 60.0)) + rng.normal(0.0, 1.5, t.size)
    lat = -23.0 + north_m / 111_320.0
    trace = Trace(t, lat, np.full(t.size, 120.0), np.zeros(t.size))
    vehicle = Vehicle(
        Km=2.78e-5, Kv=1.9, Kt={"farm_track": 1660.0}, mass_kg=3200.0, drivetrain_efficiency=0.85
    )
    whole = estimate_trip_energy(trace, vehicle)  # unbounded: it finishes
    assert np.isfinite(whole.energy_wh) and whole.energy_wh > 0
    _slow_check(monkeypatch)
    with budget.within(0.01), pytest.raises(BudgetExceeded):
        estimate_trip_energy(trace, vehicle)
