"""A cooperative time budget for planner computations.

A caller that must bound a computation (a service answering within a per-request budget)
wraps it in :func:`within`; the planner's long Python loops call :func:`check` now and then,
which raises :class:`planner.errors.BudgetExceeded` once the deadline has passed, so the
computation stops and its thread is free again. Outside :func:`within`, :func:`check` costs
one context-variable read and never raises. The deadline is per thread (a context variable),
so concurrent computations each keep their own.
"""

from __future__ import annotations

import contextlib
import contextvars
import time
from collections.abc import Iterator

from .errors import BudgetExceeded

__all__ = ["check", "remaining_s", "within"]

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
    """Raise :class:`~planner.errors.BudgetExceeded` if the current budget has run out."""
    d = _deadline.get()
    if d is not None and time.monotonic() > d[0]:
        raise BudgetExceeded(d[1])


def remaining_s() -> float:
    """Seconds left of the current budget [s] (``inf`` outside :func:`within`)."""
    d = _deadline.get()
    return float("inf") if d is None else d[0] - time.monotonic()
