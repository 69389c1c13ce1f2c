"""A cooperative time budget for long computations (planner searches, calibration fits).

A caller that must bound a computation (a service answering within a per-request budget)
wraps it in :func:`within`; long Python loops (the curved-charger search of
``planner.profile_search``, the residual functions of the calibration fits) call
:func:`check` now and then, which raises :class:`BudgetExceeded` once the deadline has
passed, so the computation stops and its thread is free again. Outside :func:`within`,
:func:`check` costs one context-variable read and never raises. The deadline is per thread
(a context variable), so concurrent computations each keep their own.
"""

from __future__ import annotations

import contextlib
import contextvars
import time
from collections.abc import Iterator

__all__ = ["BudgetExceeded", "check", "remaining_s", "within"]


class BudgetExceeded(RuntimeError):
    """A computation ran past the time budget it was given (:func:`within`).

    Attributes
    ----------
    budget_s : float
        The budget that was exceeded [s].
    """

    def __init__(self, budget_s: float):
        self.budget_s = float(budget_s)
        self.message = f"the computation ran past its budget of {self.budget_s:g} s"
        super().__init__(self.message)


_deadline: contextvars.ContextVar[tuple[float, float] | None] = contextvars.ContextVar(
    "planner_deadline", default=None
)


@contextlib.contextmanager
def within(budget_s: float | None) -> Iterator[None]:
    """Run the enclosed computation under a budget of ``budget_s`` seconds (None: unbounded).

    Parameters
    ----------
    budget_s : float or None
        Wall time the computation may take from entering the block [s].
    """
    if budget_s is None:
        yield
        return
    budget_s = float(budget_s)
    if not budget_s > 0:
        raise ValueError(f"budget_s must be a positive number of seconds, got {budget_s!r}")
    token = _deadline.set((time.monotonic() + budget_s, budget_s))
    try:
        yield
    finally:
        _deadline.reset(token)


def check() -> None:
    """Raise :class:`BudgetExceeded` if the current budget has run out."""
    d = _deadline.get()
    if d is not None and time.monotonic() > d[0]:
        raise BudgetExceeded(d[1])


def remaining_s() -> float:
    """Seconds left of the current budget [s] (``inf`` outside :func:`within`)."""
    d = _deadline.get()
    return float("inf") if d is None else d[0] - time.monotonic()
