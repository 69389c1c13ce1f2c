"""The bounded worker pool of the service: planning, estimates and calibrations.

Every operation that computes (route search, trip energy, calibration, observations) runs
through :class:`WorkPool`: a fixed number of worker threads (the compiled planner kernels
release the GIL, so searches run in parallel; numpy and scipy release it in their loops),
a bounded queue in front of them, and a per-request budget. The event loop only reads
requests and writes answers, so ``/healthz`` and cheap requests are answered while the
pool is saturated.

Over budget, or with the queue full, the request is answered with 503 naming the budget
(:class:`api.core.errors.Overloaded`). A computation that has started cannot be stopped
from outside its thread: past its budget it finishes in the background and its slot is
busy until then (the queue bound keeps such work from piling up).
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from .errors import Overloaded

__all__ = ["Readiness", "WorkPool"]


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
    """

    def __init__(self, workers: int, queue: int, budget_s: float):
        self.workers = int(workers)
        self.queue = int(queue)
        self.budget_s = float(budget_s)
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

        Raises
        ------
        Overloaded
            503: the queue is full, or the request took longer than ``budget_s``.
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
                self._executor = ThreadPoolExecutor(self.workers, thread_name_prefix="evplan-work")
            executor = self._executor
        try:
            future = executor.submit(fn, *args, **kwargs)
        except BaseException:
            self._done(None)
            raise
        future.add_done_callback(self._done)
        try:
            return await asyncio.wait_for(asyncio.wrap_future(future), self.budget_s)
        except asyncio.TimeoutError:
            future.cancel()  # a queued computation does not start; a running one finishes
            raise Overloaded(
                f"the request did not finish within the work budget of {self.budget_s:g} s "
                "(work_budget_s, EVPLAN_WORK_BUDGET_S): ask a smaller query or raise the "
                "budget",
                retry_after_s=int(max(1, self.budget_s)),
            ) from None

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
