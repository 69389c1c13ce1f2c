"""A real Dask cluster for the tests: two single-threaded worker processes on loopback."""

from __future__ import annotations

import logging
import os
import signal
from contextlib import contextmanager

#: Longest wait for a cluster operation or a batch in the tests [s].
TIMEOUT_S = 120


@contextmanager
def two_worker_cluster():
    """``(client, cluster)`` of a LocalCluster with two worker processes on 127.0.0.1."""
    import dask
    from distributed import Client, LocalCluster

    from energy_model.cluster import WORKER_PROFILE

    with dask.config.set({WORKER_PROFILE: False}):  # as the commands' local cluster
        cluster = LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.CRITICAL,
        )
    client = Client(cluster, timeout=TIMEOUT_S)
    try:
        client.wait_for_workers(2, timeout=TIMEOUT_S)
        yield client, cluster
    finally:
        client.close(timeout=TIMEOUT_S)
        cluster.close(timeout=TIMEOUT_S)


def worker_killer(client):
    """``on_done`` callback that kills, at the first finished task, a worker process that is
    running a task (SIGKILL; its nanny starts a new one). ``killed`` records the keys that
    worker was processing at that moment."""
    pids = client.run(os.getpid)
    state = {"killed": None}

    def on_done(done: int, total: int) -> None:
        if state["killed"] is not None or done >= total:
            return
        busy = {w: keys for w, keys in client.processing().items() if keys}
        if not busy:
            return
        worker = sorted(busy)[0]
        state["killed"] = list(busy[worker])
        os.kill(pids[worker], signal.SIGKILL)

    return on_done, state
