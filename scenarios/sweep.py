"""The sweep engine: every query planned for every combination of the swept values.

:func:`compute_scenario` plans each query of a :class:`~scenarios.loading.Scenario` for the
cartesian product of the sweep axes that apply to it, with :func:`planner.plan` on a network
loaded once per distinct value of the network-level axes (charger power, speed scale), and
returns a :class:`ScenarioResult`: one row per plan. An infeasible query is an answer (a row
with ``feasible`` False and the planner's ``reason``), not an error.
"""

from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass, field
from pathlib import Path

from energy_model.vehicle import VehicleError
from planner.errors import PlannerError
from planner.network import load_network
from planner.search import plan

from .errors import ScenarioText
from .loading import Scenario, load_scenario
from .output import write_results

__all__ = [
    "RESULT_COLUMNS",
    "ScenarioResult",
    "iter_combinations",
    "compute_scenario",
    "run_scenario",
]

RESULT_COLUMNS = [
    "query",
    "origin",
    "destination",
    "objective",
    "payload_kg",
    "capacity_wh",
    "soc_initial",
    "feasible",
    "distance_m",
    "energy_wh",
    "drive_time_s",
    "charge_time_s",
    "total_time_s",
    "soc_final",
    "charged_wh",
    "n_charging_stops",
    "charging_nodes",
    "path",
    "reason",
]
"""Columns of the results table; swept parameters other than these go after ``objective``."""


@dataclass
class ScenarioResult:
    """What :func:`compute_scenario` produced.

    Attributes
    ----------
    scenario : Scenario
    rows : list of dict
        One row per (query, combination of swept values); the public keys are ``columns``
        (``distance_m`` [m], ``energy_wh`` [Wh], times [s], ``soc_final`` [-], ...); keys
        starting with ``_`` hold the plan's inputs and answer (``_params``, ``_vehicle``,
        ``_battery``, ``_network_key``, ``_answer``) and are not written.
    columns : list of str
        Column order of the table: query fields, swept parameters, results.
    out_dir : pathlib.Path or None
        Where the files were written (None: nothing written).
    files : dict of str to pathlib.Path
        ``"csv"``, ``"json"`` and one entry per PNG plot.
    networks : dict
        The loaded networks by their network-axis values (one per distinct value).
    """

    scenario: Scenario
    rows: list[dict]
    columns: list[str]
    out_dir: Path | None = None
    files: dict[str, Path] = field(default_factory=dict)
    networks: dict = field(default_factory=dict, repr=False)

    @property
    def feasible_count(self) -> int:
        """Number of feasible plans."""
        return sum(1 for r in self.rows if r["feasible"])

    def public_rows(self) -> list[dict]:
        """The rows without their ``_`` keys (what ``results.json`` holds)."""
        return [{k: v for k, v in r.items() if not k.startswith("_")} for r in self.rows]

    def to_json(self) -> dict:
        """The table as a JSON-ready object (the content of ``results.json``)."""
        return {
            "scenario": self.scenario.name,
            "file": self.scenario.path.name,
            "description": self.scenario.description,
            "axes": {a.key: list(a.values) for a in self.scenario.axes},
            "columns": self.columns,
            "rows": self.public_rows(),
        }


def iter_combinations(scenario: Scenario):
    """Yield ``(query, params)`` for every plan the scenario makes.

    ``params`` maps each axis key that applies to the query to its value; network-level axes
    vary slowest, so consecutive plans share a network.
    """
    order = sorted(scenario.axes, key=lambda a: a.kind != "network")
    for q in scenario.queries:
        axes = [a for a in order if a.applies_to(q.name)]
        for values in itertools.product(*(a.values for a in axes)):
            yield q, dict(zip((a.key for a in axes), values, strict=False))


def _progress(total: int, enabled: bool):
    if not enabled or total < 2 or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, unit="plan", leave=False, dynamic_ncols=True)


def _path_length_m(network, path: list[str]) -> float | None:
    total = 0.0
    for a, b in zip(path, path[1:], strict=False):
        k = network.edge_index.get((str(a), str(b)))
        if k is None:
            return None
        total += float(network.length_m[k])
    return total


def _answer_row(answer, network) -> dict:
    stops = list(answer.charging_stops or [])
    path = list(answer.path or [])
    return {
        "feasible": bool(answer.feasible),
        "distance_m": _path_length_m(network, path) if answer.feasible and path else None,
        "energy_wh": answer.energy_wh,
        "drive_time_s": answer.drive_time_s,
        "charge_time_s": answer.charge_time_s,
        "total_time_s": answer.total_time_s,
        "soc_final": answer.soc_final,
        "charged_wh": float(sum(s.energy_wh for s in stops)),
        "n_charging_stops": len(stops),
        "charging_nodes": [s.node for s in stops],
        "path": path,
        "reason": answer.reason,
    }


def compute_scenario(
    scenario: Scenario, progress: bool = True, plan_fn=None, networks: dict | None = None
) -> ScenarioResult:
    """Plan every combination of a loaded scenario (no files written).

    Parameters
    ----------
    scenario : Scenario
        What :func:`~scenarios.loading.load_scenario` returned.
    progress : bool, optional
        Show a progress bar on standard error (only when it is a terminal).
    plan_fn : callable, optional
        Called as ``plan_fn(query, network=network)`` instead of :func:`planner.plan`, once
        per combination in order (:mod:`scenarios.distributed` answers from a cluster).
    networks : dict, optional
        Networks already loaded, by network key (``((axis, value), ...)``; the ``networks``
        of :func:`scenarios.distributed.cluster_plan_fn`'s answers), not loaded again.

    Returns
    -------
    ScenarioResult

    Raises
    ------
    ScenarioError
        A network cannot be loaded or a query is malformed under some swept values (the
        message names the file, line and key).
    """
    src = scenario.source or ScenarioText(scenario.path, "")
    networks = dict(networks or {})
    net_keys = [a.key for a in scenario.axes if a.kind == "network"]
    extra_cols = [a.key for a in scenario.axes if a.key not in RESULT_COLUMNS]
    columns = RESULT_COLUMNS[:4] + extra_cols + RESULT_COLUMNS[4:]
    rows: list[dict] = []
    bar = _progress(scenario.combinations, progress)
    try:
        for q, params in iter_combinations(scenario):
            nk = tuple((k, params[k]) for k in net_keys if k in params)
            network = networks.get(nk)
            if network is None:
                try:
                    network = load_network(scenario.network_for(dict(nk)))
                except PlannerError as exc:
                    field_txt = f"{exc.field}: " if exc.field else ""
                    raise src.error(("network",), f"{field_txt}{exc}") from None
                networks[nk] = network
            try:
                vehicle = scenario.vehicle_for(params)
                battery = scenario.battery_for(params)
            except VehicleError as exc:
                raise src.error(q.loc, f"query {q.name!r} with {params}: {exc}") from None
            payload = params.get("payload_kg", q.payload_kg)
            query = {
                "vehicle": vehicle,
                "battery": battery,
                "origin": q.origin,
                "destination": q.destination,
                "objective": q.objective,
                "payload_kg": payload,
                "via": list(q.via),
                "dwell_s": None if q.dwell_s is None else list(q.dwell_s),
            }
            try:
                answer = (plan_fn or plan)(query, network=network)
            except PlannerError as exc:
                field_txt = f" ({exc.field})" if exc.field else ""
                raise src.error(
                    q.loc, f"query {q.name!r} with {params}{field_txt}: {exc}"
                ) from None
            row = {
                "query": q.name,
                "origin": q.origin,
                "destination": q.destination,
                "objective": q.objective,
                **{k: params.get(k) for k in extra_cols},
                "payload_kg": payload,
                "capacity_wh": battery.capacity_wh,
                "soc_initial": battery.soc_initial,
            }
            row.update(_answer_row(answer, network))
            row["_params"] = params
            row["_vehicle"] = vehicle
            row["_battery"] = battery
            row["_network_key"] = nk
            row["_answer"] = answer
            rows.append(row)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return ScenarioResult(scenario=scenario, rows=rows, columns=columns, networks=networks)


def run_scenario(path, out_dir=None, progress: bool = True, client=None) -> ScenarioResult:
    """Run a scenario file: plan every query for every combination of swept values.

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML scenario file (format: the docstring of :mod:`scenarios`).
    out_dir : str or pathlib.Path, optional
        Directory for ``results.csv``, ``results.json`` and the PNG plots; created if
        needed. None: ``<scenario stem>_results`` in the current directory.
    progress : bool, optional
        Show a progress bar on standard error (only when it is a terminal).
    client : distributed.Client, optional
        Plan the combinations on this Dask cluster (:mod:`scenarios.distributed`); the rows
        equal the serial run's, in the same order.

    Returns
    -------
    ScenarioResult
        The table (one row per query and combination) and the files written.

    Raises
    ------
    ScenarioError
        When the scenario file is malformed (the message names the file, line and key).
    """
    scenario = load_scenario(path)
    if client is not None:
        from .distributed import cluster_plan_fn

        combos = iter_combinations(scenario)
        plan_fn = cluster_plan_fn(scenario, client, combos, progress=progress)
        result = compute_scenario(
            scenario, progress=False, plan_fn=plan_fn, networks=plan_fn.networks
        )
    else:
        result = compute_scenario(scenario, progress=progress)
    out = Path(out_dir) if out_dir is not None else Path.cwd() / f"{scenario.path.stem}_results"
    write_results(result, out)
    return result
