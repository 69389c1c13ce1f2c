"""The cluster options shared by the commands that run on Dask (not a subcommand).

``--scheduler tcp://HOST:PORT`` (or ``$DASK_SCHEDULER_ADDRESS``) connects to a running
scheduler; otherwise a local cluster of ``--workers N`` worker processes is started for the
command and stopped after it (``energy_model.cluster.dask_client``).
"""

from __future__ import annotations

import sys
from contextlib import contextmanager, nullcontext

__all__ = ["add_cluster_arguments", "cluster_client", "progress_callback"]


def add_cluster_arguments(parser, *, local_default: bool = True) -> None:
    """Add ``--scheduler`` and ``--workers`` to a subcommand's parser."""
    parser.add_argument(
        "--scheduler",
        metavar="ADDR",
        default=None,
        help="Dask scheduler to run on, tcp://HOST:PORT (default: $DASK_SCHEDULER_ADDRESS, "
        + ("else a local cluster)" if local_default else "else no cluster)"),
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        default=None,
        help=(
            "worker processes of the local cluster (default: one per core; 0: no cluster, "
            "run in this process)"
            if local_default
            else "run on a local cluster of N worker processes (default: in this process)"
        ),
    )


@contextmanager
def cluster_client(args, *, local_default: bool = True):
    """The Dask client of a command's options, or None for a run in this process."""
    from energy_model.cluster import dask_client, scheduler_address

    workers = getattr(args, "workers", None)
    if workers is not None and workers < 0:
        raise ValueError(f"--workers must be 0 or a positive integer, got {workers}")
    address = scheduler_address(getattr(args, "scheduler", None))
    if address is None and (workers == 0 or (workers is None and not local_default)):
        with nullcontext() as none:
            yield none
        return
    with dask_client(address, workers) as client:
        yield client


def progress_callback(enabled: bool, unit: str):
    """``(on_done, close)``: a tqdm bar on standard error following ``on_done(done, total)``
    (nothing when disabled or not a terminal)."""
    if not enabled or not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    state = {}

    def on_done(done: int, total: int) -> None:
        bar = state.get("bar")
        if bar is None:
            bar = state["bar"] = tqdm(total=total, file=sys.stderr, unit=unit, leave=False)
        bar.update(done - bar.n)

    def close() -> None:
        if "bar" in state:
            state["bar"].close()

    return on_done, close
