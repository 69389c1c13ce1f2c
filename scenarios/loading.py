"""Reading a scenario file: parse, validate, merge the vehicle, resolve network and queries.

:func:`load_scenario` turns a TOML file (schema: :mod:`scenarios.schema`) into a
:class:`Scenario`: the :class:`~energy_model.vehicle.Vehicle` (a JSON vehicle file merged with
the ``[vehicle]`` overrides, or the vehicle the network carries), the
:class:`~energy_model.vehicle.Battery`, the network (a file or the benchmark grid of
:func:`planner.grid.grid_network`), the queries and the sweep axes. Every problem raises a
:class:`~scenarios.errors.ScenarioError` naming the file, line and key
(``mine.toml:39: sweep.payload_kg: values must be non-negative numbers``).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from energy_model.checks import format_location
from energy_model.vehicle import Battery, Vehicle, VehicleError, parse_battery, parse_vehicle
from planner.grid import grid_network, grid_queries
from planner.models import NetworkSpec

from .errors import ScenarioError, ScenarioText
from .schema import AXIS_UNITS, SWEEP_AXES, Axis, NetworkSection, ScenarioFile, error_message

try:  # Python >= 3.11
    from tomllib import TOMLDecodeError, loads
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    from tomli import TOMLDecodeError, loads

__all__ = [
    "Scenario",
    "ScenarioQuery",
    "SweepAxis",
    "load_scenario",
    "check_scenario",
    "apply_network",
]


@dataclass(frozen=True)
class SweepAxis:
    """A resolved sweep axis.

    Attributes
    ----------
    key : str
        ``"payload_kg"``, ``"Kt.paddock"``, ... (see :data:`scenarios.schema.SWEEP_AXES`).
    values : tuple of float
        The values, in SI units.
    queries : frozenset of str or None
        Names of the queries it applies to (None: all).
    kind : str
        What it changes: ``"query"``, ``"battery"``, ``"vehicle"`` or ``"network"``.
    """

    key: str
    values: tuple[float, ...]
    queries: frozenset[str] | None
    kind: str

    def applies_to(self, query_name: str) -> bool:
        """Whether the axis varies for the query of that name."""
        return self.queries is None or query_name in self.queries

    @property
    def label(self) -> str:
        """Axis label with the display unit (``"payload [t]"``)."""
        if self.key.startswith("Kt."):
            return f"Kt {self.key[3:]} [kN]"
        what, unit, _ = AXIS_UNITS[self.key]
        return f"{what} [{unit}]" if unit != "-" else what

    def describe(self, value: float) -> str:
        """``"payload 60 t"``: the value in display units, for legends."""
        if self.key.startswith("Kt."):
            return f"Kt {self.key[3:]} {self.display(value):.3g} kN"
        what, unit, _ = AXIS_UNITS[self.key]
        unit = "" if unit == "-" else (" %" if unit == "%" else f" {unit}")
        return f"{what} {self.display(value):.4g}{unit}"

    def display(self, value: float) -> float:
        """The value in the display unit (t, kWh, %, kN, km/h)."""
        if self.key.startswith("Kt."):
            return value * 1e-3
        return value * AXIS_UNITS[self.key][2]


@dataclass(frozen=True)
class ScenarioQuery:
    """One route query of a scenario (``payload_kg`` [kg]; ``loc``: its key path)."""

    name: str
    origin: str
    destination: str
    objective: str
    payload_kg: float
    loc: tuple = ()
    via: tuple = ()
    dwell_s: tuple | None = None


def apply_network(data: dict, params: dict) -> dict:
    """A copy of a network (planner JSON) with the network-level sweep values applied.

    Parameters
    ----------
    data : dict
        The network in the planner's JSON format.
    params : dict
        Sweep values: ``speed_scale`` [-] multiplies every edge speed, ``charger_power_w``
        [W] sets every charger's rated power and ``charger_power_scale`` [-] multiplies it
        (curves scaled alike).

    Returns
    -------
    dict
        The network, without the ``vehicle`` it may carry.
    """
    out = dict(data)
    if "speed_scale" in params:
        k = params["speed_scale"]
        out["edges"] = [
            {**e, "speed_mps": e["speed_mps"] * k} if e.get("speed_mps") else e
            for e in data.get("edges", [])
        ]
    chargers = []
    for c in data.get("chargers", []):
        c = dict(c)
        factor = 1.0
        if "charger_power_w" in params:
            factor = params["charger_power_w"] / c["power_w"]
        if "charger_power_scale" in params:
            factor *= params["charger_power_scale"]
        if factor != 1.0:
            c["power_w"] = c["power_w"] * factor
            if c.get("curve"):
                c["curve"] = [[s, p * factor] for s, p in c["curve"]]
        chargers.append(c)
    out["chargers"] = chargers
    out.pop("vehicle", None)
    return out


@dataclass
class Scenario:
    """A validated scenario: everything needed to run it.

    Attributes
    ----------
    path : pathlib.Path
        The scenario file.
    name : str
        Title (the file's ``name``, else its stem).
    description : str or None
    vehicle : energy_model.vehicle.Vehicle
        The vehicle, without battery.
    battery : energy_model.vehicle.Battery
        The battery of every query (before sweeps).
    network_data : dict or None
        The network in the planner's JSON format, when available as a dict.
    network_source : dict or pathlib.Path
        What :func:`planner.load_network` is given when nothing network-related is swept.
    queries : list of ScenarioQuery
    axes : list of SweepAxis
    soc_query : str
        The query drawn in the SoC-along-route plot.
    source : ScenarioText or None
        The file's text, to locate errors found while running.
    """

    path: Path
    name: str
    description: str | None
    vehicle: Vehicle
    battery: Battery
    network_data: dict | None
    network_source: Any
    queries: list[ScenarioQuery]
    axes: list[SweepAxis]
    soc_query: str
    source: ScenarioText | None = field(repr=False, default=None)

    @property
    def combinations(self) -> int:
        """Number of plans the scenario makes."""
        total = 0
        for q in self.queries:
            k = 1
            for a in self.axes:
                if a.applies_to(q.name):
                    k *= len(a.values)
            total += k
        return total

    def summary(self) -> dict:
        """What the scenario computes: ``scenario`` (name), ``queries`` (names), ``axes``
        (key -> values) and ``combinations`` (number of plans)."""
        return {
            "scenario": self.name,
            "queries": [q.name for q in self.queries],
            "axes": {a.key: list(a.values) for a in self.axes},
            "combinations": self.combinations,
        }

    def vehicle_for(self, params: dict) -> Vehicle:
        """The vehicle under sweep values ``params`` (``Kt_scale``, ``Kt.<terrain>`` [N],
        ``cruise_speed_mps`` [m/s], ``speed_scale``), validated by the vehicle.

        Raises
        ------
        energy_model.vehicle.VehicleError
            A swept value takes a field out of the vehicle's bounds.
        """
        keys = ("Kt_scale", "cruise_speed_mps", "speed_scale")
        if not any(k in keys or k.startswith("Kt.") for k in params):
            return self.vehicle
        v = self.vehicle.model_dump()
        if "Kt_scale" in params:
            v["Kt"] = {t: kt * params["Kt_scale"] for t, kt in v["Kt"].items()}
        for key, val in params.items():
            if key.startswith("Kt."):
                v["Kt"][key[3:]] = val * params.get("Kt_scale", 1.0)
        if "cruise_speed_mps" in params:
            v["cruise_speed_mps"] = params["cruise_speed_mps"]
        if "speed_scale" in params and v.get("cruise_speed_mps"):
            v["cruise_speed_mps"] = v["cruise_speed_mps"] * params["speed_scale"]
        return parse_vehicle(v)

    def battery_for(self, params: dict) -> Battery:
        """The battery under sweep values ``params`` (``capacity_wh`` [Wh], ``soc_initial``,
        ``soc_min`` [-]; a reserve above ``soc_max`` is lowered to it).

        Raises
        ------
        energy_model.vehicle.VehicleError
            A swept value takes a field out of the battery's bounds.
        """
        keys = [k for k in ("capacity_wh", "soc_initial", "soc_min") if k in params]
        if not keys:
            return self.battery
        b = self.battery.model_dump()
        for key in keys:
            b[key] = params[key]
        if b["soc_min"] > b["soc_max"]:
            b["soc_min"] = b["soc_max"]
        return parse_battery(b)

    def network_for(self, params: dict):
        """What :func:`planner.load_network` is given under the network-level sweep values."""
        if self.network_data is None:
            return self.network_source
        return apply_network(self.network_data, params)


# ---------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------


def _raise_validation(src: ScenarioText, exc: ValidationError) -> None:
    err = exc.errors()[0]
    loc = tuple(err["loc"])
    if "values" in loc:
        k = loc.index("values")
        if loc[: k + 1] not in src.lines and loc[:k] in src.lines:
            loc = loc[:k] + loc[k + 1 :]  # the list shorthand ``axis = [...]``
    msg = error_message(err)
    line_loc = None
    if msg.startswith("values") and src.line(loc + ("values",)) != src.line(loc):
        line_loc = loc + ("values",)  # a sweep axis written as a table: point at its values
    raise src.error(loc, msg, line_loc) from None


def _read_json(src: ScenarioText, loc: tuple, rel: str) -> tuple[Path, Any]:
    p = Path(rel)
    if not p.is_absolute():
        p = src.path.parent / p
    if not p.is_file():
        raise src.error(loc, f"file not found: {rel}")
    try:
        return p, json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise src.error(loc, f"{rel}:{exc.lineno}: invalid JSON: {exc.msg}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise src.error(loc, f"cannot read {rel}: {exc}") from None


def _read_toml(path: Path) -> tuple[ScenarioText, dict]:
    if not path.is_file():
        raise ScenarioError(f"{path}: scenario file not found", path=path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read scenario file: {exc}", path=path) from None
    try:
        raw = loads(text)
    except TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        line = getattr(exc, "lineno", None) or (int(m.group(1)) if m else None)
        msg = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", msg)
        col = f" (column {m.group(2)})" if m else ""
        where = f"{path.name}:{line}" if line else path.name
        raise ScenarioError(
            f"{where}: TOML syntax error: {msg}{col}", path=path, line=line
        ) from None
    return ScenarioText(path, text), raw


def _network(src: ScenarioText, net: NetworkSection) -> tuple[dict | None, Any]:
    """``(network_data, network_source)`` of the ``[network]`` table."""
    if net.generator == "grid":
        data = grid_network(net.n, spacing_m=net.spacing_m)
        return data, data
    if Path(net.file).suffix.lower() == ".json":
        _, data = _read_json(src, ("network", "file"), net.file)
        if not isinstance(data, dict) or "nodes" not in data:
            raise src.error(("network", "file"), f"{net.file}: not a network (no 'nodes')")
        try:
            NetworkSpec.model_validate(data)
        except ValidationError as exc:
            err = exc.errors()[0]
            raise src.error(
                ("network", "file"),
                f"{net.file}: {format_location(err['loc'])}: {error_message(err)}",
            ) from None
        return data, data
    npath = Path(net.file)
    if not npath.is_absolute():
        npath = src.path.parent / npath
    if not npath.is_file():
        raise src.error(("network", "file"), f"file not found: {net.file}")
    return None, npath


def _vehicle(src: ScenarioText, spec: ScenarioFile, network_data) -> tuple[Vehicle, tuple]:
    """The merged vehicle (with the battery it carries) and the key path it came from."""
    vsec = spec.vehicle
    base: dict = {}
    vloc: tuple = ("vehicle",)
    if vsec is not None and vsec.file is not None:
        _, base = _read_json(src, ("vehicle", "file"), vsec.file)
        if not isinstance(base, dict):
            raise src.error(("vehicle", "file"), f"{vsec.file}: not a JSON object")
        if "vehicle" in base and isinstance(base["vehicle"], dict) and "Km" not in base:
            base = base["vehicle"]  # a calibration result holding the vehicle
        vloc = ("vehicle", "file")
    elif network_data is not None and isinstance(network_data.get("vehicle"), dict):
        base = network_data["vehicle"]
        vloc = ("network",)
    elif vsec is None:
        raise src.error((), "no [vehicle] table, and the network carries no vehicle")
    merged = dict(base)
    inline = {} if vsec is None else vsec.model_dump(exclude_none=True, exclude={"file"})
    if "Kt" in inline and isinstance(merged.get("Kt"), dict):
        merged["Kt"] = {**merged["Kt"], **inline.pop("Kt")}
    merged.update(inline)
    try:
        vehicle = Vehicle.model_validate(merged)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        first = loc[0] if loc else None
        if first in inline or vsec is not None and first == "Kt" and vsec.Kt is not None:
            raise src.error(("vehicle",) + loc, error_message(err)) from None
        raise src.error(vloc, f"{format_location(loc, 'vehicle')}: {error_message(err)}") from None
    return vehicle, vloc


def _battery(src: ScenarioText, spec: ScenarioFile, vehicle: Vehicle, vloc: tuple) -> Battery:
    battery = {} if vehicle.battery is None else vehicle.battery.model_dump()
    if spec.battery is not None:
        battery.update(spec.battery.model_dump(exclude_none=True))
    if not battery:
        raise src.error((), "no [battery] table, and the vehicle has no battery")
    try:
        return Battery.model_validate(battery)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        if spec.battery is not None:
            raise src.error(("battery",) + loc, error_message(err)) from None
        raise src.error(
            vloc, f"{format_location(loc, 'vehicle.battery')}: {error_message(err)}"
        ) from None


def _net_name(net: NetworkSection) -> str:
    return net.file if net.file else f"the {net.generator} network"


def _queries(src: ScenarioText, spec: ScenarioFile) -> list[ScenarioQuery]:
    queries = [
        ScenarioQuery(
            name=q.name or f"q{i + 1}",
            origin=q.origin,
            destination=q.destination,
            objective=q.objective,
            payload_kg=q.payload_kg,
            loc=("queries", i),
            via=tuple(q.via),
            dwell_s=None if q.dwell_s is None else tuple(q.dwell_s),
        )
        for i, q in enumerate(spec.queries)
    ]
    if spec.grid_queries is not None:
        if spec.network.generator != "grid":
            raise src.error(("grid_queries",), 'needs [network] generator = "grid"')
        gq = spec.grid_queries
        for k, (o, d) in enumerate(grid_queries(spec.network.n, gq.count)):
            queries.append(
                ScenarioQuery(
                    f"grid{k + 1}", o, d, gq.objective, gq.payload_kg, loc=("grid_queries",)
                )
            )
    if not queries:
        raise src.error((), "no queries: add [[queries]] (or [grid_queries] with the grid)")
    names = [q.name for q in queries]
    for i, q in enumerate(queries):
        if names.index(q.name) != i:
            raise src.error(("queries", i, "name"), f"duplicate query name {q.name!r}")
    return queries


def _check_network_use(src, spec, network_data, vehicle: Vehicle, vloc) -> None:
    """Query nodes and edge terrains against the network, so that errors point at the file."""
    if network_data is None:
        return
    net = spec.network
    node_ids = {str(n.get("id")) for n in network_data.get("nodes", [])}
    for i, q in enumerate(spec.queries):
        for key in ("origin", "destination"):
            node = getattr(q, key)
            if node not in node_ids:
                raise src.error(("queries", i, key), f"unknown node {node!r} in {_net_name(net)}")
    terrains = sorted({str(e.get("terrain")) for e in network_data.get("edges", [])})
    missing = [t for t in terrains if t not in vehicle.Kt]
    if missing:
        vsec = spec.vehicle
        loc = ("vehicle", "Kt") if vsec is not None and vsec.Kt is not None else vloc
        raise src.error(
            loc,
            f"no Kt for terrain(s) {', '.join(map(repr, missing))} used by "
            f"{_net_name(net)} (vehicle.Kt has: {', '.join(sorted(vehicle.Kt))})",
        )


def _axis(src: ScenarioText, key: str, loc: tuple, axis: Axis, names: list[str]) -> SweepAxis:
    if axis.queries is not None:
        for j, qn in enumerate(axis.queries):
            if qn not in names:
                raise src.error(loc + ("queries", j), f"unknown query {qn!r}")
    return SweepAxis(
        key=key,
        values=tuple(float(v) for v in axis.values),
        queries=None if axis.queries is None else frozenset(axis.queries),
        kind=SWEEP_AXES["Kt.*" if key.startswith("Kt.") else key],
    )


def _axes(src: ScenarioText, spec: ScenarioFile, vehicle: Vehicle, names) -> list[tuple]:
    """``(SweepAxis, key path)`` of every ``[sweep]`` entry, in schema order."""
    out = []
    sw = spec.sweep
    for key in type(sw).model_fields:
        if key == "Kt":
            for terrain, axis in (sw.Kt or {}).items():
                loc = ("sweep", "Kt", terrain)
                if terrain not in vehicle.Kt:
                    raise src.error(
                        loc,
                        f"terrain {terrain!r} has no Kt in the vehicle "
                        f"(has: {', '.join(sorted(vehicle.Kt))})",
                    )
                out.append((_axis(src, f"Kt.{terrain}", loc, axis, names), loc))
            continue
        axis = getattr(sw, key)
        if axis is not None:
            out.append((_axis(src, key, ("sweep", key), axis, names), ("sweep", key)))
    return out


def _check_axis_values(src: ScenarioText, scenario: Scenario, axis: SweepAxis, loc) -> None:
    """Every value of a vehicle or battery axis within the vehicle's and battery's bounds."""
    for j, value in enumerate(axis.values):
        params = {axis.key: value}
        try:
            if axis.kind == "battery":
                scenario.battery_for(params)
            elif axis.kind == "vehicle" or axis.key == "speed_scale":
                scenario.vehicle_for(params)
        except VehicleError as err:
            line_loc = next((p for p in (loc + ("values", j), loc + (j,)) if p in src.lines), loc)
            raise src.error(loc, f"value {value:g}: {err}", line_loc) from None


def load_scenario(path) -> Scenario:
    """Read and validate a scenario file.

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML scenario file (format: the docstring of :mod:`scenarios`).

    Returns
    -------
    Scenario
        The resolved scenario (vehicle, battery, network, queries, sweep axes).

    Raises
    ------
    ScenarioError
        On a missing or unreadable file, a TOML syntax error, an unknown key, a wrong type or
        a bad value; the message gives ``file:line: key: problem``.
    """
    path = Path(path)
    src, raw = _read_toml(path)
    try:
        spec = ScenarioFile.model_validate(raw)
    except ValidationError as exc:
        _raise_validation(src, exc)
    network_data, network_source = _network(src, spec.network)
    vehicle, vloc = _vehicle(src, spec, network_data)
    battery = _battery(src, spec, vehicle, vloc)
    vehicle = vehicle.with_battery(None)
    queries = _queries(src, spec)
    names = [q.name for q in queries]
    _check_network_use(src, spec, network_data, vehicle, vloc)
    located = _axes(src, spec, vehicle, names)
    axes = [a for a, _ in located]
    if any(a.kind == "network" for a in axes) and network_data is None:
        raise src.error(
            ("network", "file"),
            "charger and speed sweeps need the network as JSON (nodes/edges/chargers)",
        )
    soc_query = spec.plots.soc_query or queries[0].name
    if soc_query not in names:
        raise src.error(("plots", "soc_query"), f"unknown query {soc_query!r}")
    scenario = Scenario(
        path=path,
        name=spec.name or path.stem,
        description=spec.description,
        vehicle=vehicle,
        battery=battery,
        network_data=network_data,
        network_source=network_source,
        queries=queries,
        axes=axes,
        soc_query=soc_query,
        source=src,
    )
    for axis, loc in located:
        _check_axis_values(src, scenario, axis, loc)
    return scenario


def check_scenario(path) -> dict:
    """Validate a scenario file and summarise what it would compute (nothing is planned).

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML scenario file.

    Returns
    -------
    dict
        :meth:`Scenario.summary`: ``scenario`` (its name), ``queries`` (names), ``axes``
        (key -> values) and ``combinations`` (number of plans).

    Raises
    ------
    ScenarioError
        As :func:`load_scenario`.
    """
    return load_scenario(path).summary()
