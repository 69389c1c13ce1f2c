"""Connection to a Dask cluster: an existing scheduler, or an embedded local cluster.

:func:`dask_client` is the one place where the fleet, batch-routing and sweep commands get a
:class:`distributed.Client`: ``scheduler`` (``tcp://HOST:PORT``) or, when it is not given,
the ``DASK_SCHEDULER_ADDRESS`` environment variable names an existing scheduler; otherwise a
:class:`distributed.LocalCluster` of ``n_workers`` single-threaded worker processes is
started on the loopback interface (:func:`local_cluster`) and closed again on exit. The
numerical code is single-threaded numpy, so one thread per process uses the cores without
contention.

The local cluster's workers start with :data:`WORKER_ENV`: one BLAS / OpenMP thread each (two
workers on two cores with a BLAS pool each would oversubscribe the cores) and glibc's heap
kept for arrays up to 32 MiB. Dask's default for workers, ``MALLOC_TRIM_THRESHOLD_=65536``,
turns off glibc's adaptive threshold, so every array over 128 KiB is a fresh ``mmap`` whose
pages fault in on first touch: the estimator's temporary arrays (windows of a trip) then
cost five times the page faults and about 15 % more CPU per trip than in a plain process.
For workers of a cluster started elsewhere (``dask worker``), set the same variables in
their environment. Variables already set in this process's environment take precedence.
"""

from __future__ import annotations

import os
from contextlib import contextmanager

__all__ = [
    "SCHEDULER_ENV",
    "WORKER_ENV",
    "WORKER_PROFILE",
    "dask_client",
    "local_cluster",
    "scheduler_address",
    "worker_config",
]

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
#: Dask setting of the workers' statistical profiler (off in the local cluster; for a remote
#: one, ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` in the workers' environment).
WORKER_PROFILE = "distributed.worker.profile.enabled"
#: Dask setting of the environment a nanny sets before it starts its worker process.
PRE_SPAWN_ENVIRON = "distributed.nanny.pre-spawn-environ"
#: Environment of the local cluster's worker processes (module docstring): one BLAS / OpenMP
#: thread, and glibc's heap for arrays up to 32 MiB, trimmed above 64 MiB free [bytes].
WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "MALLOC_MMAP_THRESHOLD_": str(32 * 2**20),
    "MALLOC_TRIM_THRESHOLD_": str(64 * 2**20),
}


#: Dask setting of the scheduler's active memory manager, whose default policy drops the
#: copies of a broadcast object (a route network) down to one between batches.
MEMORY_MANAGER = "distributed.scheduler.active-memory-manager.start"


def worker_config() -> dict:
    """Dask settings of the local cluster (for :func:`dask.config.set`): the workers'
    profiler off, :data:`WORKER_ENV` set before each worker process starts, and no active
    memory manager, so that an object broadcast to every worker stays there."""
    return {WORKER_PROFILE: False, PRE_SPAWN_ENVIRON: dict(WORKER_ENV), MEMORY_MANAGER: False}


def local_cluster(n_workers: int, *, silence_logs: int = 40):
    """A :class:`distributed.LocalCluster` of ``n_workers`` single-threaded worker processes
    on 127.0.0.1 (dashboard on a free port), with :func:`worker_config`.

    Parameters
    ----------
    n_workers : int
        Worker processes (>= 1).
    silence_logs : int
        Logging level below which the cluster's messages are dropped.

    Returns
    -------
    distributed.LocalCluster
        Started; the caller closes it.
    """
    import dask
    from distributed import LocalCluster

    if isinstance(n_workers, bool) or int(n_workers) != n_workers or n_workers < 1:
        raise ValueError(f"workers must be a positive integer, got {n_workers!r}")
    # The workers' statistical profiler samples every thread's stack every 10 ms, which costs
    # the GIL-bound estimator several per cent (up to 15 % measured on 2 cores): off.
    with dask.config.set(worker_config()):
        return LocalCluster(
            n_workers=int(n_workers),
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=silence_logs,
        )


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
    from distributed import Client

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
    cluster = local_cluster(workers)
    try:
        client = Client(cluster, timeout=timeout_s)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()
