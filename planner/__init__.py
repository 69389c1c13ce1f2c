"""Battery-feasible, energy-optimal route planning with charging stops on terrain-labelled networks.

Public names are imported lazily from their modules.
"""

from __future__ import annotations

import importlib

# name -> module (relative to this package). Each module owns its own lines.
_EXPORTS = {
    # errors
    "PlannerError": "errors",
    "PlannerFault": "errors",
    "UnknownNode": "errors",
    "UnknownTerrain": "errors",
    "NetworkFormatError": "errors",
    "RouteInfeasible": "errors",
    "BudgetExceeded": "errors",
    # request / answer models
    "Query": "models",
    "Answer": "models",
    "Vehicle": "models",
    "Battery": "models",
    "ChargingStop": "models",
    "Leg": "models",
    # network loading and planning
    "load_network": "network",
    "Network": "network",
    "plan": "search",
    "plan_many": "batch",
    "simulate_walk": "search",
    "charger_table": "search",
    "warm_up": "search",
    "edge_energy_wh": "energy",
    "edge_time_s": "energy",
    "charge_time_s": "energy",
    "ChargeCurve": "energy",
    "ChargerInfo": "network",
    # benchmark grid generator
    "grid_network": "grid",
    "grid_queries": "grid",
    "grid_elevation_m": "grid",
    # convex programs
    "charge_schedule": "convex",
    "flow_lp": "convex",
    "eco_speed": "convex",
    "ChargeSchedule": "convex",
    "FlowResult": "convex",
    "EcoSpeedResult": "convex",
    # GNSS-derived per-edge consumption
    "ObservationStore": "observations",
    "observations_from_trace": "observations",
}


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = sorted(_EXPORTS)
