"""Many route queries on one network: in this process or on a Dask cluster.

:func:`plan_many` answers a shift's worth of queries (each as :func:`planner.plan` would) on
one network. With a :class:`distributed.Client` the loaded network is sent to every worker
once (``client.scatter(..., broadcast=True)``) and kept there for later batches on the same
network and client, so every worker reuses its copy and the per-edge energies cached on it;
the compiled kernels are loaded in every worker once (:func:`planner.search.warm_up`,
before the first batch's tasks, not inside them); the queries go out as a few large chunks
per worker (one task each). Answers come back in the order of the queries. A bad
query (a malformed field, an unknown node or terrain) is answered by its error in its own
entry and never fails the batch; an infeasible query is an answer (``feasible`` False and a
``reason``), as in :func:`planner.plan`.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections.abc import Callable, Sequence

from .errors import PlannerError
from .network import load_network
from .search import plan, warm_up

__all__ = ["plan_many", "plan_chunk", "answer_entry"]

#: Largest number of queries in one task.
MAX_CHUNK = 256
#: Tasks per worker of a batch by default: few and large (a task costs the scheduler and the
#: transfer of its answers a few milliseconds), enough to even out the last ones.
TASKS_PER_WORKER = 4

# network -> {client id: future of its broadcast copy}; an entry lives as long as the network
_SCATTERED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
# client -> addresses of its workers whose kernels are loaded
_WARM: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def _client_running(client) -> bool:
    return getattr(client, "status", "running") not in ("closing", "closed")


def _network_future(client, net):
    """The network's copy on every worker: scattered once per network and client."""
    with _LOCK:
        per_client = _SCATTERED.setdefault(net, {})
        for cid in [c for c, f in per_client.items() if not _client_running(f.client)]:
            del per_client[cid]  # a closed client's copy is gone
        fut = per_client.get(client.id)
        if fut is not None and fut.status == "finished":
            return fut
        fut = client.scatter(net, broadcast=True, hash=False)
        per_client[client.id] = fut
        return fut


def _warm_workers(client, workers) -> None:
    """Load the compiled kernels in every worker that has not loaded them yet."""
    with _LOCK:
        done = _WARM.setdefault(client, set())
        cold = sorted(set(workers) - done)
    if cold:
        client.run(warm_up, workers=cold)
        with _LOCK:
            done.update(cold)


def answer_entry(query, network, observations=None) -> dict:
    """The answer to one query as a JSON-ready dict, or its error.

    Parameters
    ----------
    query : dict
        A :class:`planner.models.Query` without its network; an ``"id"`` key is passed
        through to the entry.
    network : Network
        The loaded network.
    observations : object, optional
        As in :func:`planner.plan`.

    Returns
    -------
    dict
        ``Answer.model_dump()`` (``feasible``, ``path``, ``charging_stops``, ``energy_wh``,
        times [s], ``soc_final``, ...), or ``{"feasible": False, "error": "field: message",
        "field": ...}`` for a query that cannot be planned; with ``"id"`` first if the query
        had one.
    """
    head = {}
    if isinstance(query, dict) and "id" in query:
        head = {"id": query["id"]}
        query = {k: v for k, v in query.items() if k != "id"}
    try:
        answer = plan(query, network=network, observations=observations)
    except PlannerError as exc:
        field = getattr(exc, "field", None)
        msg = str(exc)
        if field and not msg.startswith(field):
            msg = f"{field}: {msg}"
        return {**head, "feasible": False, "error": msg, "field": field or "query"}
    except (ValueError, KeyError, TypeError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        return {**head, "feasible": False, "error": f"query: {msg}", "field": "query"}
    return {**head, **answer.model_dump(mode="json")}


def plan_chunk(queries: Sequence, network, observations=None) -> list[dict]:
    """:func:`answer_entry` of each query of a chunk (the task of one worker)."""
    return [answer_entry(q, network, observations) for q in queries]


def plan_many(
    queries: Sequence,
    network,
    client=None,
    *,
    observations=None,
    chunk_size: int | None = None,
    on_done: Callable[[int, int], None] | None = None,
) -> list[dict]:
    """Answer many route queries on one network, in their order.

    Parameters
    ----------
    queries : sequence of dict
        Route queries without a network (``vehicle``, ``battery``, ``origin``,
        ``destination``, ``objective``, ``payload_kg``; an optional ``id`` is echoed).
    network : Network or anything :func:`planner.network.load_network` accepts
        Loaded once here.
    client : distributed.Client, optional
        Plan on this Dask cluster (the network broadcast to every worker once); None: in
        this process.
    observations : object, optional
        Per-edge observations, as in :func:`planner.plan` (broadcast with the network).
    chunk_size : int, optional
        Queries per task (default: :data:`TASKS_PER_WORKER` tasks per worker, at most
        :data:`MAX_CHUNK` queries each).
    on_done : callable, optional
        ``on_done(answered, total)`` after each chunk (a progress bar).

    Returns
    -------
    list of dict
        One entry per query (:func:`answer_entry`), in the order of ``queries``.

    Raises
    ------
    NetworkFormatError
        The network itself is malformed (a bad query only gets an error entry).
    """
    queries = list(queries)
    net = load_network(network)
    n = len(queries)
    if n == 0:
        return []
    if client is None:
        out = []
        for i, q in enumerate(queries):
            out.append(answer_entry(q, net, observations))
            if on_done is not None and ((i + 1) % 64 == 0 or i + 1 == n):
                on_done(i + 1, n)
        return out
    from distributed import as_completed

    addresses = list(client.scheduler_info().get("workers", {}))
    workers = max(1, len(addresses))
    if chunk_size is None:
        chunk_size = min(MAX_CHUNK, max(1, math.ceil(n / (TASKS_PER_WORKER * workers))))
    size = int(chunk_size)
    if size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    chunks = [queries[i : i + size] for i in range(0, n, size)]
    _warm_workers(client, addresses)
    net_future = _network_future(client, net)
    obs_future = None if observations is None else client.scatter(observations, broadcast=True)
    futures = client.map(
        plan_chunk, chunks, network=net_future, observations=obs_future, pure=False
    )
    index = {f.key: i for i, f in enumerate(futures)}
    parts: list = [None] * len(futures)
    answered = 0
    for fut in as_completed(futures):
        k = index[fut.key]
        parts[k] = fut.result()
        answered += len(chunks[k])
        if on_done is not None:
            on_done(answered, n)
    return [entry for part in parts for entry in part]
