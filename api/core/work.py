"""The bounded worker pool of the service: planning, estimates and calibrations.

Every operation that computes (route search, trip energy, calibration, observations) runs
through :class:`WorkPool`: a fixed number of worker threads (the compiled planner kernels
release the GIL, so searches run in parallel; numpy and scipy release it in their loops),
a bounded queue in front of them, and a per-request budget. The event loop only reads
requests and writes answers, so ``/healthz`` and cheap requests are answered while the
pool is saturated.

The worker threads run at a lower scheduling priority than the event loop (Linux: ``nice``
:data:`WORKER_NICE` for each worker thread): on a machine with as many busy workers as
cores, the event loop still gets a core as soon as a request arrives. A computation that
holds the GIL for long stretches (a large JSON body parsed by pydantic, Python loops between
numpy calls) would still make the event loop wait for the interpreter, many times per
request; :meth:`WorkPool.run_isolated` runs such a computation (the estimate of a JSON
trace) in one of ``workers`` worker processes instead, each with its own interpreter, the
same lower priority and a repository on the same database (a file or a PostgreSQL server;
with an in-memory database it runs in the threads). ``benchmarks/api_load.py`` measures
``/healthz`` under saturation beside the idle baseline.

Budget: each computation runs inside :func:`planner.budget.within` with what is left of the
request's budget once it leaves the queue (in a worker process too); the planner's long
Python loops, the calibration fits' residual functions and the stages of the GNSS pipeline
call :func:`planner.budget.check` (:mod:`energy_model.budget`), so a search, a fit or an
estimate past its budget stops with
:class:`planner.errors.BudgetExceeded` and its worker is free at once. Over budget, or with
the queue full, the request is answered with 503 naming the budget or the limits
(:class:`api.core.errors.Overloaded`, :func:`api.core.errors.over_budget`). A computation
without such checks (a compiled kernel) cannot be stopped from
outside its thread: past its budget the request is answered 503 all the same, and the
computation finishes in the background, its slot busy until then (the queue bound keeps
such work from piling up).
"""

from __future__ import annotations

import asyncio
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from starlette.exceptions import HTTPException

from planner import budget
from planner.errors import BudgetExceeded

from .errors import Overloaded, error_parts, over_budget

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
        Nice levels added to each worker thread and process [-] (:func:`lower_thread_priority`;
        0: the event loop's priority).
    repository : Repository, optional
        The application's store and caches, the first argument of :meth:`run_isolated`'s
        functions when they run in a thread.
    process_settings : dict, optional
        The application's settings (``Settings.model_dump()``) for :meth:`run_isolated` in
        worker processes: each process opens the same database (a file or a PostgreSQL
        server; not an in-memory one). None: :meth:`run_isolated` runs in the threads.
    """

    def __init__(
        self,
        workers: int,
        queue: int,
        budget_s: float,
        nice: int = WORKER_NICE,
        *,
        repository=None,
        process_settings: dict | None = None,
    ):
        self.workers = int(workers)
        self.queue = int(queue)
        self.budget_s = float(budget_s)
        self.nice = int(nice)
        self.repository = repository
        self.process_settings = process_settings
        self._executor: ThreadPoolExecutor | None = None
        self._processes: ProcessPoolExecutor | None = None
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

    async def run_isolated(self, fn: Callable[..., Any], *args) -> Any:
        """``fn(repository, *args)`` in a worker process, admitted and timed as :meth:`run`.

        A computation that holds the GIL for long stretches (Python loops, JSON parsing of
        a large body) runs in a process of its own, so the event loop's interpreter never
        waits for it; the process runs at the workers' lower priority, under the budget
        left (:func:`planner.budget.within`), with a repository on the same database.
        Without ``process_settings`` (an in-memory database) it runs in a worker thread
        with the application's repository.

        Parameters
        ----------
        fn : callable
            A module-level function (sent to the process by reference) taking the
            repository first; its arguments and result are pickled.

        Raises
        ------
        Overloaded
            As :meth:`run`; an error of ``fn`` is answered as in the application (the
            mapping of :func:`api.core.errors.error_parts`, done in the process).
        """
        if self.process_settings is None:
            return await self.run(fn, self.repository, *args)
        return await self.run(self._in_process, fn, args)

    def call_isolated(self, fn: Callable[..., Any], *args) -> Any:
        """From a computation running in a worker thread (:meth:`run`): ``fn(repository,
        *args)`` in a worker process, waited for within the budget left, as
        :meth:`run_isolated` would; without ``process_settings``, here in the thread."""
        if self.process_settings is None:
            return fn(self.repository, *args)
        return self._in_process(fn, args)

    def _process_pool(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._processes is None:
                self._processes = ProcessPoolExecutor(
                    self.workers,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_process_start,
                    initargs=(self.process_settings, self.nice, os.getpid()),
                )
            return self._processes

    def start_processes(self) -> None:
        """Start the worker processes now (each imports the library and opens the database,
        about a second), not at the first isolated computation; without
        ``process_settings`` nothing happens."""
        if self.process_settings is None:
            return
        pool = self._process_pool()
        for _ in range(self.workers):
            pool.submit(_process_ready)

    def _in_process(self, fn: Callable[..., Any], args: tuple) -> Any:
        """In a worker thread: ``fn`` in a worker process, waited for within the budget."""
        left = budget.remaining_s()
        future = self._process_pool().submit(_process_call, fn, args, left)
        try:
            kind, value = future.result(timeout=None if math.isinf(left) else max(left, 0.0))
        except FutureTimeout:  # the process goes on to its end: its next task waits for it
            raise BudgetExceeded(self.budget_s) from None
        except BrokenProcessPool:  # a process died (killed, out of memory): a new pool next
            with self._lock:
                self._processes = None
            raise
        if kind == "ok":
            return value
        if kind == "answer":
            status, detail, headers = value
            raise HTTPException(status_code=status, detail=detail, headers=headers)
        raise RuntimeError(f"the computation failed in its worker process: {value}")

    def shutdown(self) -> None:
        """Cancel queued computations (running ones finish in their threads and processes,
        within their budgets) and wait for the worker processes to end, so that they leave
        nothing behind (an exit that did not wait left their semaphores to the resource
        tracker, which warned of them); a later :meth:`run` starts a new set of threads and
        processes."""
        with self._lock:
            executor, self._executor = self._executor, None
            processes, self._processes = self._processes, None
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)
        if processes is not None:
            processes.shutdown(wait=True, cancel_futures=True)


# --------------------------------------------------------------------------------------------
# in the worker processes
# --------------------------------------------------------------------------------------------
_PROCESS_REPOSITORY = None


def _process_start(settings_fields: dict, nice: int, parent: int) -> None:
    """Initializer of a worker process: lower priority, a repository on the database, and an
    end as soon as the server process is gone (its pipes stay open in the worker itself, so
    the worker would not notice otherwise)."""
    global _PROCESS_REPOSITORY
    # ``parent``: the server process's pid, given by it (read here, getppid() would already
    # be 1 if the server died while this process was still starting)

    def watch_parent():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch_parent, name="evplan-parent-watch", daemon=True).start()
    if nice > 0 and hasattr(os, "nice"):
        try:
            os.nice(nice)
        except OSError:
            pass
    from ..services.repository import Repository
    from .config import Settings
    from .store import Store

    settings = Settings.from_values(**settings_fields)
    _PROCESS_REPOSITORY = Repository(
        Store(settings.db_path),
        network_cache_size=settings.network_cache_size,
        vehicle_cache_size=settings.vehicle_cache_size,
    )


def _process_ready() -> bool:
    return _PROCESS_REPOSITORY is not None


def _process_call(fn: Callable[..., Any], args: tuple, left_s: float) -> tuple[str, Any]:
    """``fn(repository, *args)`` under the budget left: ``("ok", result)``, ``("answer",
    (status, detail, headers))`` for an error the service answers, ``("failed", text)``."""
    try:
        with budget.within(None if math.isinf(left_s) else max(left_s, 1e-3)):
            return "ok", fn(_PROCESS_REPOSITORY, *args)
    except Exception as exc:
        parts = error_parts(exc)
        if parts is None:
            return "failed", f"{type(exc).__name__}: {exc}"
        return "answer", parts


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
