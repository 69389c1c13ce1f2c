"""The cooperative budget: check() raises only inside an expired within(), per context."""

from __future__ import annotations

import threading
import time

import pytest

from planner import BudgetExceeded, budget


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
