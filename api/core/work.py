"""The bounded worker pool of the service: planning, estimates and calibrations.

Every operation that computes (route search, trip energy, calibration, observations) runs
through :class:`WorkPool`: a fixed number of worker threads (the compiled planner kernels
release the GIL, so searches run in parallel; numpy and scipy release it in their loops),
a bounded queue in front of them, and a per-request budget. The event loop only reads
requests and writes answers, so ``/healthz`` and cheap requests are answered while the
pool is saturated.

The worker threads run at a lower scheduling priority than the event loop (Linux: ``nice``
:data:`WORKER_NICE` for each worker thread): on a machine with as many busy workers as
cores, the event loop still gets a core as soon as a request arrives (measured by
``benchmarks/api_load.py``: ``/healthz`` under saturation, beside the idle baseline).

Budget: each computation runs inside :func:`planner.budget.within` with what is left of the
request's budget once it leaves the queue; the planner's long Python loops call
:func:`planner.budget.check`, so a search past its budget stops with
:class:`planner.errors.BudgetExceeded` and its worker is free at once. Over budget, or with
the queue full, the request is answered with 503 naming the budget or the limits
(:class:`api.core.errors.Overloaded`, :func:`api.core.errors.over_budget`). A computation
without such checks (a compiled kernel, a calibration's solver) cannot be stopped from
outside its thread: past its budget the request is answered 503 all the same, and the
computation finishes in the background, its slot busy until then (the queue bound keeps
such work from piling up).
"""

from __future__ import annotations

import asyncio
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from planner import budget
from planner.errors import BudgetExceeded

from .errors import Overloaded, over_budget

__all__ = ["WORKER_NICE", "Readiness", "WorkPool", "lower_thread_priority"]

WORKER_NICE = 10
"""Niceness added to each worker thread [-] (Linux; elsewhere the threads keep the
process's priority): the event loop thread wins a core over the computations."""


def lower_thread_priority(increment: int = WORKER_NICE) -> bool:
    """Lower the calling thread's scheduling priority by ``increment`` nice levels.

    On Linux a thread is a task of its own and ``setpriority`` with its native id changes
    that thread only; elsewhere nothing changes.

    Parameters
    ----------
    increment : int
        Nice levels to add [-] (0 to 19).

    Returns
    -------
    bool
        True when the priority was lowered.
    """
    if increment <= 0 or not hasattr(os, "setpriority") or not os.uname().sysname == "Linux":
        return False
    tid = threading.get_native_id()
    try:
        now = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(19, now + int(increment)))
    except OSError:  # not permitted in this sandbox or container: run at the same priority
        return False
    return True


class WorkPool:
    """A fixed pool of worker threads with a queue bound and a per-request budget.

    Parameters
    ----------
    workers : int
        Computations run at once [threads].
    queue : int
        Requests that may wait for a worker beyond those running [requests].
    budget_s : float
        Longest a request may wait and compute together [s].
    nice : int
        Nice levels added to each worker thread [-] (:func:`lower_thread_priority`; 0: the
        event loop's priority).
    """

    def __init__(self, workers: int, queue: int, budget_s: float, nice: int = WORKER_NICE):
        self.workers = int(workers)
        self.queue = int(queue)
        self.budget_s = float(budget_s)
        self.nice = int(nice)
        self._executor: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()
        self._pending = 0

    @property
    def pending(self) -> int:
        """Requests waiting for or running on a worker."""
        return self._pending

    def _done(self, _future) -> None:
        with self._lock:
            self._pending -= 1

    async def run(self, fn: Callable[..., Any], *args, **kwargs) -> Any:
        """``fn(*args, **kwargs)`` on a worker thread, within the budget.

        The call runs inside :func:`planner.budget.within` with the budget left when it
        leaves the queue, so the planner's loops stop it once the budget is spent.

        Raises
        ------
        Overloaded
            503: the queue is full, or the request took longer than ``budget_s`` (stopped
            by :func:`planner.budget.check`, or still running in the background).
        """
        with self._lock:
            if self._pending >= self.workers + self.queue:
                raise Overloaded(
                    f"the service is busy: {self.workers} computations are running and "
                    f"{self.queue} waiting (work_workers, work_queue); retry later",
                    retry_after_s=1,
                )
            self._pending += 1
            if self._executor is None:
                self._executor = ThreadPoolExecutor(
                    self.workers,
                    thread_name_prefix="evplan-work",
                    initializer=lower_thread_priority,
                    initargs=(self.nice,),
                )
            executor = self._executor
        deadline = time.monotonic() + self.budget_s
        try:
            future = executor.submit(self._within, deadline, fn, args, kwargs)
        except BaseException:
            self._done(None)
            raise
        future.add_done_callback(self._done)
        try:
            return await asyncio.wait_for(asyncio.wrap_future(future), self.budget_s)
        except asyncio.TimeoutError:
            future.cancel()  # a queued computation does not start; a running one stops at
            raise over_budget(self.budget_s) from None  # its next budget check
        except BudgetExceeded:
            raise over_budget(self.budget_s) from None

    def _within(self, deadline: float, fn: Callable[..., Any], args, kwargs) -> Any:
        """``fn`` in the worker thread, under what is left of the request's budget."""
        left = deadline - time.monotonic()
        if left <= 0:  # the budget went by in the queue
            raise BudgetExceeded(self.budget_s)
        with budget.within(left):
            return fn(*args, **kwargs)

    def shutdown(self) -> None:
        """Cancel queued computations (running ones finish in their threads); a later
        :meth:`run` starts a new set of threads."""
        with self._lock:
            executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)


class Readiness:
    """Whether the planner's kernels are compiled: :meth:`start` runs ``planner.warm_up()``
    in a background thread (numba compiles, or loads its on-disk cache)."""

    def __init__(self):
        self._done = threading.Event()
        self._error: str | None = None
        self._seconds: float | None = None
        self._thread: threading.Thread | None = None

    def start(self, warm_up: bool = True) -> None:
        """Start the warm-up (once); ``warm_up`` False marks the service ready at once."""
        if not warm_up:
            self._done.set()
            return
        if self._thread is not None:
            return

        def run():
            import time

            t0 = time.perf_counter()
            try:
                import planner

                planner.warm_up()
            except Exception as exc:  # reported by /readyz, the service still answers
                self._error = f"warm-up failed: {type(exc).__name__}: {exc}"
            self._seconds = time.perf_counter() - t0
            self._done.set()

        self._thread = threading.Thread(target=run, name="evplan-warm-up", daemon=True)
        self._thread.start()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for the warm-up [s]; True once it is done."""
        return self._done.wait(timeout_s)

    @property
    def ready(self) -> bool:
        return self._done.is_set() and self._error is None

    def as_dict(self) -> dict:
        """The ``/readyz`` body."""
        if not self._done.is_set():
            detail = "warming up"
        else:
            detail = self._error or "ready"
        return {"ready": self.ready, "warm_up_s": self._seconds, "detail": detail}
