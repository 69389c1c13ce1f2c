"""The cooperative time budget, as the planner's loops use it.

One implementation, :mod:`energy_model.budget` (the calibration fits check it too):
:func:`within` sets a per-thread deadline, :func:`check` raises
:class:`~energy_model.budget.BudgetExceeded` past it.
"""

from __future__ import annotations

from energy_model.budget import BudgetExceeded, check, remaining_s, within

__all__ = ["BudgetExceeded", "check", "remaining_s", "within"]
