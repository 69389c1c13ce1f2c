"""Scenario studies: what-if range studies described by scenario files (TOML).

A scenario file (TOML) names a vehicle, a battery, a route network, a set of route queries
and sweeps over parameters. :func:`run_scenario` plans every query for every combination of
the swept values (the cartesian product of the sweeps that apply to the query) on a network
loaded once, and writes a table (``results.csv``, ``results.json``) and PNG plots.

Schema
------
Top level: ``name`` (str), ``description`` (str), and the tables below. Unknown keys are
errors. Paths are relative to the scenario file.

``[vehicle]``
    The fields of :class:`energy_model.vehicle.Vehicle` (``Km`` [W/N^2], ``Kv``
    [N s^2/m^2], ``Kt`` {terrain: [N]}, ``mass_kg``, ``drivetrain_efficiency``,
    ``regen_efficiency``, ``auxiliary_power_w``, ``rotating_mass_factor``,
    ``cruise_speed_mps``, ``name``, ``battery``), or ``file = "truck.json"`` (a JSON vehicle
    object, or a calibration result holding one) with any of those fields as overrides
    (``Kt`` merges per terrain). Without ``[vehicle]``, the vehicle that the network carries
    (the grid generator's reference vehicle, or a ``"vehicle"`` object in the network JSON)
    is used. The merged vehicle is validated by ``Vehicle``: its bounds and defaults apply.
``[battery]``
    The fields of :class:`energy_model.vehicle.Battery`: ``capacity_wh``, ``soc_initial``,
    ``soc_min``, ``soc_max`` (SoC as fractions 0-1); merged over the vehicle's own
    ``battery``.
``[network]``
    ``file = "mine_network.json"`` (the planner's network JSON; GeoJSON and GraphML too when
    nothing network-related is swept), or ``generator = "grid"`` with ``n`` and
    ``spacing_m`` (the standard benchmark grid, :func:`planner.grid.grid_network`).
``[[queries]]``
    ``name`` (default ``q1``, ``q2``...), ``origin``, ``destination``, ``objective``
    (``"time"`` or ``"energy"``), ``payload_kg``; optionally ``via`` (node ids visited in
    order, a job such as load -> dump -> return) and ``dwell_s`` (standing time per via stop).
``[grid_queries]``
    With the grid generator only: ``count`` pairs from :func:`planner.grid.grid_queries`,
    with ``objective`` and ``payload_kg`` for all of them (named ``grid1``, ``grid2``...).
``[sweep]``
    Each key is one axis, given as a list of values or as a table ``{values = [...],
    queries = ["name", ...]}`` that limits the axis to some queries (default: all):

    ===========================  ===================================================
    ``payload_kg``               payload [kg], replaces the query's own
    ``capacity_wh``              battery capacity [Wh]
    ``soc_initial``, ``soc_min``  initial SoC, reserve [-]
    ``Kt_scale``                 factor on every terrain's ``Kt`` [-]
    ``Kt.<terrain>``             ``Kt`` of one terrain [N] (``[sweep.Kt]`` table; times
                                 ``Kt_scale`` when both are swept)
    ``charger_power_w``          rated power of every charger [W] (curves scaled alike)
    ``charger_power_scale``      factor on every charger's power [-]
    ``speed_scale``              factor on every edge speed and the cruise speed [-]
    ``cruise_speed_mps``         vehicle cruise speed [m/s] (edges without a speed)
    ===========================  ===================================================

    Charger and speed-scale axes rebuild the network (once per distinct value); the others
    reuse it. Every value must also keep the vehicle and battery within their bounds.
``[plots]``
    ``soc_query``: the query whose state of charge along the route is drawn (default: the
    first).

Example::

    name = "Haul truck, payload study"

    [vehicle]
    file = "truck.json"
    auxiliary_power_w = 30000.0

    [battery]
    capacity_wh = 600000.0
    soc_initial = 0.5
    soc_min = 0.2
    soc_max = 0.9

    [network]
    file = "mine_network.json"

    [[queries]]
    name = "haul"
    origin = "pit"
    destination = "crusher"
    objective = "energy"

    [sweep]
    soc_initial = [0.3, 0.9]

    [sweep.payload_kg]
    values = [0.0, 30000.0, 60000.0]
    queries = ["haul"]

A malformed file raises :class:`ScenarioError` naming the file, line and key, for example
``mine.toml:14: sweep.payload_kg: values must be non-negative numbers``.

Modules
-------
:mod:`scenarios.toml_lines`
    Line of every key of a TOML document (for the line-numbered errors).
:mod:`scenarios.errors`
    :class:`ScenarioError` and the located-error helper.
:mod:`scenarios.schema`
    The file schema (``[vehicle]`` and ``[battery]`` generated from the vehicle).
:mod:`scenarios.loading`
    :func:`load_scenario`, :func:`check_scenario`: file -> :class:`Scenario`.
:mod:`scenarios.sweep`
    :func:`compute_scenario`, :func:`run_scenario`: the sweep engine.
:mod:`scenarios.replay`
    :func:`soc_profile`: SoC along a route by :func:`planner.simulate_walk`.
:mod:`scenarios.output`, :mod:`scenarios.plots`
    ``results.csv``, ``results.json`` and the PNG figures.

The example studies of ``scenarios/examples/`` (``mine_haul.toml``, ``farm.toml``,
``benchmark_grid.toml``) run with ``evplan scenario run scenarios/examples/mine_haul.toml``;
``scenarios/examples/make_networks.py`` writes their network files.
"""

from .errors import ScenarioError
from .loading import Scenario, ScenarioQuery, SweepAxis, check_scenario, load_scenario
from .output import write_results
from .replay import replay_answer, soc_profile
from .schema import SWEEP_AXES, ScenarioFile
from .sweep import RESULT_COLUMNS, ScenarioResult, compute_scenario, iter_combinations, run_scenario
from .toml_lines import locate_key

__all__ = [
    "ScenarioError",
    "Scenario",
    "ScenarioQuery",
    "SweepAxis",
    "ScenarioFile",
    "ScenarioResult",
    "load_scenario",
    "check_scenario",
    "compute_scenario",
    "run_scenario",
    "iter_combinations",
    "write_results",
    "replay_answer",
    "soc_profile",
    "locate_key",
    "SWEEP_AXES",
    "RESULT_COLUMNS",
]
