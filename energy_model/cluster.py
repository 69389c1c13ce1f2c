"""Connection to a Dask cluster: an existing scheduler, or an embedded local cluster.

:func:`dask_client` is the one place where the fleet, batch-routing and sweep commands get a
:class:`distributed.Client`: ``scheduler`` (``tcp://HOST:PORT``) or, when it is not given,
the ``DASK_SCHEDULER_ADDRESS`` environment variable names an existing scheduler; otherwise a
:class:`distributed.LocalCluster` of ``n_workers`` single-threaded worker processes is
started on the loopback interface and closed again on exit. The numerical code is
single-threaded numpy, so one thread per process uses the cores without contention.
"""

from __future__ import annotations

import os
from contextlib import contextmanager

__all__ = ["SCHEDULER_ENV", "WORKER_PROFILE", "dask_client", "scheduler_address"]

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
#: Dask setting of the workers' statistical profiler (off in the local cluster; for a remote
#: one, ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` in the workers' environment).
WORKER_PROFILE = "distributed.worker.profile.enabled"


def scheduler_address(scheduler: str | None = None) -> str | None:
    """The scheduler to connect to: ``scheduler``, else ``$DASK_SCHEDULER_ADDRESS``, else None."""
    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if address is not None and "://" not in address and ":" not in address:
        raise ValueError(f"scheduler must be an address like tcp://HOST:PORT, got {address!r}")
    return address


@contextmanager
def dask_client(scheduler: str | None = None, n_workers: int | None = None, timeout_s=30.0):
    """A connected :class:`distributed.Client`, closed (with its local cluster) on exit.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:PORT``); default
        ``$DASK_SCHEDULER_ADDRESS``; neither: a local cluster.
    n_workers : int, optional
        Worker processes of the local cluster (default: one per core); not used with a
        scheduler address.
    timeout_s : float
        How long to wait for the scheduler [s].

    Yields
    ------
    distributed.Client
    """
    from distributed import Client, LocalCluster

    address = scheduler_address(scheduler)
    if address is not None:
        try:
            client = Client(address, timeout=timeout_s)
        except OSError as exc:
            raise ValueError(f"--scheduler: cannot connect to {address}: {exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    workers = (os.cpu_count() or 1) if n_workers is None else int(n_workers)
    if workers < 1:
        raise ValueError(f"workers must be a positive integer, got {n_workers!r}")
    import dask

    # The workers' statistical profiler samples every thread's stack every 10 ms, which costs
    # the GIL-bound estimator several per cent (up to 15 % measured on 2 cores): off.
    with dask.config.set({WORKER_PROFILE: False}):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=40,
        )
    try:
        client = Client(cluster, timeout=timeout_s)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()
