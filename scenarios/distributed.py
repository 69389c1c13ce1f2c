"""Scenario sweeps on a Dask cluster: the combinations planned by the workers.

:func:`cluster_plan_fn` builds the route query of every combination in the
order of :func:`scenarios.sweep.iter_combinations` (as the serial sweep does), sends each
distinct network to every worker once (``client.scatter(..., broadcast=True)``), and plans
the queries in chunks, one task per chunk of consecutive combinations that share a network.
The answers are then handed, in combination order, to
:func:`scenarios.sweep.compute_scenario` in place of its own planner calls, with the
networks loaded here (each network is loaded once), so the table is built by the same code
as the serial one: the rows equal the serial run's, in the same
order, and a bad combination raises the same located :class:`scenarios.ScenarioError`. The
progress bar advances as the tasks finish.
"""

from __future__ import annotations

import math
import sys

from energy_model.vehicle import VehicleError
from planner.errors import PlannerError
from planner.network import load_network
from planner.search import plan

from .loading import Scenario

__all__ = ["ClusterAnswers", "cluster_plan_fn", "plan_queries", "MAX_CHUNK"]

#: Largest number of combinations in one task.
MAX_CHUNK = 128


def plan_queries(queries: list, network) -> list:
    """Plan each query on ``network`` (the task of one worker).

    Returns
    -------
    list
        Per query, the :class:`planner.models.Answer`, or ``("error", message, field)`` for
        a :class:`planner.errors.PlannerError` (re-raised in order on the client).
    """
    out = []
    for q in queries:
        try:
            out.append(plan(q, network=network))
        except PlannerError as exc:
            out.append(("error", str(exc), exc.field))
    return out


def _queries(scenario: Scenario, combinations):
    """``(network_key, query)`` per combination, and the networks, stopping at the first
    combination that cannot be built (the serial pass reports it with its line)."""
    net_keys = [a.key for a in scenario.axes if a.kind == "network"]
    networks: dict[tuple, object] = {}
    items = []
    for q, params in combinations:
        nk = tuple((k, params[k]) for k in net_keys if k in params)
        if nk not in networks:
            try:
                networks[nk] = load_network(scenario.network_for(dict(nk)))
            except PlannerError:
                break
        try:
            vehicle = scenario.vehicle_for(params)
            battery = scenario.battery_for(params)
        except VehicleError:
            break
        query = {
            "vehicle": vehicle,
            "battery": battery,
            "origin": q.origin,
            "destination": q.destination,
            "objective": q.objective,
            "payload_kg": params.get("payload_kg", q.payload_kg),
            "via": list(q.via),
            "dwell_s": None if q.dwell_s is None else list(q.dwell_s),
        }
        items.append((nk, query))
    return items, networks


def _bar(total: int, enabled: bool):
    if not enabled or total < 2 or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, unit="plan", leave=False, dynamic_ncols=True)


def cluster_plan_fn(
    scenario: Scenario,
    client,
    combinations,
    progress: bool = True,
    chunk_size: int | None = None,
):
    """Plan every combination on a Dask cluster; return the ``plan_fn`` that hands the
    answers, in order, to :func:`scenarios.sweep.compute_scenario`.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario.
    client : distributed.Client
        The cluster.
    combinations : iterable of (ScenarioQuery, dict)
        :func:`scenarios.sweep.iter_combinations` of the scenario.
    progress : bool
        A progress bar on standard error (a terminal only), following the tasks.
    chunk_size : int, optional
        Combinations per task (default: about eight tasks per worker, at most
        :data:`MAX_CHUNK`).

    Returns
    -------
    ClusterAnswers
        ``plan_fn(query, network=...)``: the next answer (or raises the next error), with
        the loaded networks as ``plan_fn.networks``;
        ``compute_scenario(scenario, progress=False, plan_fn=fn, networks=fn.networks)``
        then gives the table, row for row equal to the serial sweep's, in the same order.
    """
    from distributed import as_completed

    items, networks = _queries(scenario, combinations)
    n = len(items)
    workers = max(1, len(client.scheduler_info().get("workers", {})))
    size = int(chunk_size or min(MAX_CHUNK, max(1, math.ceil(n / (8 * workers)))))
    if size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    scattered = {nk: client.scatter(net, broadcast=True) for nk, net in networks.items()}
    chunks: list[tuple[tuple, list]] = []  # consecutive combinations sharing a network
    for nk, query in items:
        if not chunks or chunks[-1][0] != nk or len(chunks[-1][1]) >= size:
            chunks.append((nk, []))
        chunks[-1][1].append(query)
    futures = [client.submit(plan_queries, qs, scattered[nk], pure=False) for nk, qs in chunks]
    index = {f.key: i for i, f in enumerate(futures)}
    parts: list = [None] * len(futures)
    bar = _bar(n, progress)
    try:
        for fut in as_completed(futures):
            k = index[fut.key]
            parts[k] = fut.result()
            if bar is not None:
                bar.update(len(parts[k]))
    finally:
        if bar is not None:
            bar.close()
    return ClusterAnswers([a for part in parts for a in part], networks)


class ClusterAnswers:
    """The answers of a distributed sweep, handed out in combination order.

    Parameters
    ----------
    answers : list
        Per combination, an :class:`planner.models.Answer` or ``("error", message, field)``.
    networks : dict
        The networks the combinations were planned on, by network key (for
        :func:`scenarios.sweep.compute_scenario`'s ``networks``).
    """

    def __init__(self, answers: list, networks: dict):
        self._answers = iter(answers)
        self.networks = networks

    def __call__(self, query, network=None):
        """The next answer; raises the next error as the serial planner call would."""
        a = next(self._answers, None)
        if a is None:  # beyond the first bad combination: plan it here (raises its error)
            return plan(query, network=network)
        if isinstance(a, tuple):
            raise PlannerError(a[1], field=a[2])
        return a
