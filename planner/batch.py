"""Many route queries on one network: in this process or on a Dask cluster.

:func:`plan_many` answers a shift's worth of queries (each as :func:`planner.plan` would) on
one network. With a :class:`distributed.Client` the loaded network (and the observations,
if any) is sent to every worker once (``client.scatter(..., broadcast=True)``); the queries
go out in chunks, one task per chunk, and every worker reuses its copy of the network and
the per-edge energies cached on it. Answers come back in the order of the queries. A bad
query (a malformed field, an unknown node or terrain) is answered by its error in its own
entry and never fails the batch; an infeasible query is an answer (``feasible`` False and a
``reason``), as in :func:`planner.plan`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from .errors import PlannerError
from .network import load_network
from .search import plan

__all__ = ["plan_many", "plan_chunk", "answer_entry"]

#: Largest number of queries in one task.
MAX_CHUNK = 256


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
        Queries per task (default: about eight tasks per worker, at most
        :data:`MAX_CHUNK`).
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

    workers = max(1, len(client.scheduler_info().get("workers", {})))
    if chunk_size is None:
        chunk_size = min(MAX_CHUNK, max(1, math.ceil(n / (8 * workers))))
    size = int(chunk_size)
    if size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    chunks = [queries[i : i + size] for i in range(0, n, size)]
    net_future = client.scatter(net, broadcast=True)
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
