"""Scenario files for what-if range studies.

A scenario file (TOML) names a vehicle, a battery, a route network, a set of route queries
and sweeps over parameters. :func:`run_scenario` plans every query for every combination of
the swept values (the cartesian product of the sweeps that apply to the query) on a network
loaded once, and writes a table (``results.csv``, ``results.json``) and PNG plots.

Schema
------
Top level: ``name`` (str), ``description`` (str), and the tables below. Unknown keys are
errors. Paths are relative to the scenario file.

``[vehicle]``
    The planner's vehicle fields (``Km`` [W/N^2], ``Kv`` [N s^2/m^2], ``Kt`` {terrain: [N]},
    ``mass_kg``, ``drivetrain_efficiency``, ``regen_efficiency``, ``auxiliary_power_w``,
    ``cruise_speed_mps``, ``name``, ``battery``), or ``file = "truck.json"`` (a JSON vehicle
    object) with any of those fields as overrides (``Kt`` merges per terrain). Without
    ``[vehicle]``, the vehicle that the network carries (the grid generator's reference
    vehicle, or a ``"vehicle"`` object in the network JSON) is used.
``[battery]``
    ``capacity_wh``, ``soc_initial``, ``soc_min``, ``soc_max`` (SoC as fractions 0-1); merged
    over the vehicle's own ``battery``.
``[network]``
    ``file = "mine_network.json"`` (the planner's network JSON; GeoJSON and GraphML too when
    nothing network-related is swept), or ``generator = "grid"`` with ``n`` and
    ``spacing_m`` (the standard benchmark grid, :func:`planner.grid.grid_network`).
``[[queries]]``
    ``name`` (default ``q1``, ``q2``...), ``origin``, ``destination``, ``objective``
    (``"time"`` or ``"energy"``), ``payload_kg``.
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
    reuse it.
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
"""

from __future__ import annotations

import copy
import csv
import itertools
import json
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "ScenarioError",
    "Scenario",
    "ScenarioFile",
    "ScenarioResult",
    "load_scenario",
    "run_scenario",
    "locate_key",
    "SWEEP_AXES",
]


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file, line and key.

    Attributes
    ----------
    path : str
        The scenario file.
    line : int or None
        1-based line of the offending key, when known.
    key : str or None
        Dotted key path (``"sweep.payload_kg"``, ``"queries[1].origin"``).
    """

    def __init__(self, message: str, *, path=None, line=None, key=None):
        super().__init__(message)
        self.path = None if path is None else str(path)
        self.line = line
        self.key = key


# ---------------------------------------------------------------------------------------------
# Locating a dotted key in TOML text
# ---------------------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


class _TomlScanner:
    """Structural scan of (syntactically valid) TOML text: the line of every key path.

    Paths are tuples of keys and array indices, as in the parsed document: the second
    ``[[queries]]`` table is ``("queries", 1)``, an element of an inline array is
    ``("sweep", "payload_kg", 2)``.
    """

    def __init__(self, text: str):
        self.s = text
        self.i = 0
        self.line = 1
        self.lines: dict[tuple, int] = {}
        self._aot_count: dict[tuple, int] = {}
        self._scan()

    # -- low-level ------------------------------------------------------------------------
    def _peek(self, k: int = 0) -> str:
        j = self.i + k
        return self.s[j] if j < len(self.s) else ""

    def _advance(self, k: int = 1) -> None:
        for _ in range(k):
            if self.i < len(self.s):
                if self.s[self.i] == "\n":
                    self.line += 1
                self.i += 1

    def _skip_ws(self, newlines: bool = False) -> None:
        while True:
            c = self._peek()
            if c in (" ", "\t", "\r") or (newlines and c == "\n"):
                self._advance()
            elif c == "#":
                while self._peek() not in ("\n", ""):
                    self._advance()
            else:
                return

    def _skip_string(self) -> str:
        q = self._peek()
        triple = self.s.startswith(q * 3, self.i)
        start = self.i
        if triple:
            self._advance(3)
            while self.i < len(self.s) and not self.s.startswith(q * 3, self.i):
                if q == '"' and self._peek() == "\\":
                    self._advance()
                self._advance()
            self._advance(3)
            while self._peek() == q:  # up to two extra quotes close a triple string
                self._advance()
        else:
            self._advance()
            while self._peek() not in (q, "\n", ""):
                if q == '"' and self._peek() == "\\":
                    self._advance()
                self._advance()
            self._advance()
        return self.s[start : self.i]

    def _key_part(self) -> str:
        c = self._peek()
        if c in ('"', "'"):
            raw = self._skip_string()
            if c == '"':
                try:
                    return json.loads(raw)
                except ValueError:
                    return raw[1:-1]
            return raw[1:-1]
        m = _BARE_KEY.match(self.s, self.i)
        if not m:
            self._advance()
            return ""
        self._advance(m.end() - self.i)
        return m.group(0)

    def _dotted_key(self) -> tuple:
        parts = []
        while True:
            self._skip_ws()
            parts.append(self._key_part())
            self._skip_ws()
            if self._peek() == ".":
                self._advance()
                continue
            return tuple(parts)

    def _resolve(self, keys: tuple) -> tuple:
        """Insert the current index after every array-of-tables prefix."""
        out: tuple = ()
        for k in keys:
            out = out + (k,)
            if out in self._aot_count:
                out = out + (self._aot_count[out] - 1,)
        return out

    def _record(self, path: tuple, line: int) -> None:
        self.lines.setdefault(path, line)

    # -- grammar ------------------------------------------------------------------------
    def _scan(self) -> None:
        table: tuple = ()
        while True:
            self._skip_ws(newlines=True)
            c = self._peek()
            if c == "":
                return
            line = self.line
            if c == "[":
                aot = self._peek(1) == "["
                self._advance(2 if aot else 1)
                keys = self._dotted_key()
                self._advance(2 if aot else 1)
                if aot:
                    parent = self._resolve(keys[:-1]) + (keys[-1],)
                    self._aot_count[parent] = self._aot_count.get(parent, 0) + 1
                    self._record(parent, line)
                    table = parent + (self._aot_count[parent] - 1,)
                else:
                    table = self._resolve(keys)
                self._record(table, line)
                continue
            keys = self._dotted_key()
            path = table + keys
            self._record(path, line)
            self._skip_ws()
            if self._peek() == "=":
                self._advance()
            self._value(path)

    def _value(self, path: tuple) -> None:
        self._skip_ws()
        c = self._peek()
        if c in ('"', "'"):
            self._skip_string()
        elif c == "[":
            self._advance()
            idx = 0
            while True:
                self._skip_ws(newlines=True)
                if self._peek() in ("]", ""):
                    self._advance()
                    return
                self._record(path + (idx,), self.line)
                self._value(path + (idx,))
                idx += 1
                self._skip_ws(newlines=True)
                if self._peek() == ",":
                    self._advance()
        elif c == "{":
            self._advance()
            while True:
                self._skip_ws()
                if self._peek() in ("}", ""):
                    self._advance()
                    return
                line = self.line
                keys = self._dotted_key()
                self._record(path + keys, line)
                self._skip_ws()
                if self._peek() == "=":
                    self._advance()
                self._value(path + keys)
                self._skip_ws()
                if self._peek() == ",":
                    self._advance()
        else:
            while self._peek() not in (",", "]", "}", "\n", "#", ""):
                self._advance()


def locate_key(text: str, path) -> int | None:
    """Line (1-based) where a key path is defined in TOML text.

    Parameters
    ----------
    text : str
        TOML document (syntactically valid).
    path : sequence of str or int
        Keys and array indices, e.g. ``("queries", 1, "origin")``; a dotted string
        ``"sweep.payload_kg"`` is split on dots.

    Returns
    -------
    int or None
        The line of the longest prefix of ``path`` found in the text, None if none is.
    """
    if isinstance(path, str):
        path = tuple(path.split("."))
    lines = _TomlScanner(text).lines
    path = tuple(path)
    for k in range(len(path), 0, -1):
        if path[:k] in lines:
            return lines[path[:k]]
    return None


def _dotted(path) -> str:
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


# ---------------------------------------------------------------------------------------------
# The file schema
# ---------------------------------------------------------------------------------------------


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


_FINITE = {"allow_inf_nan": False}


class VehicleSection(_Section):
    """``[vehicle]``: a JSON vehicle file and/or the planner's vehicle fields (overrides)."""

    file: str | None = Field(None, description="JSON vehicle file, relative to the scenario")
    name: str | None = None
    Km: float | None = Field(None, ge=0, description="Copper-loss coefficient [W/N^2]", **_FINITE)
    Kv: float | None = Field(
        None, ge=0, description="Aerodynamic coefficient [N s^2/m^2]", **_FINITE
    )
    Kt: dict[str, float] | None = Field(None, description="Flat-ground force per terrain [N]")
    mass_kg: float | None = Field(None, gt=0, description="Unladen mass [kg]", **_FINITE)
    drivetrain_efficiency: float | None = Field(None, gt=0, le=1)
    regen_efficiency: float | None = Field(None, ge=0, le=1)
    auxiliary_power_w: float | None = Field(None, ge=0, **_FINITE)
    cruise_speed_mps: float | None = Field(None, gt=0, **_FINITE)
    battery: dict[str, Any] | None = None

    @field_validator("Kt")
    @classmethod
    def _kt_finite(cls, value):
        if value is not None:
            for terrain, kt in value.items():
                if not math.isfinite(kt) or kt < 0:
                    raise ValueError(f"Kt[{terrain!r}] must be a non-negative finite force [N]")
        return value


class BatterySection(_Section):
    """``[battery]``: overrides of the vehicle's battery."""

    capacity_wh: float | None = Field(None, gt=0, description="Usable capacity [Wh]", **_FINITE)
    soc_initial: float | None = Field(None, ge=0, le=1, description="Initial SoC [-]")
    soc_min: float | None = Field(None, ge=0, le=1, description="Reserve SoC [-]")
    soc_max: float | None = Field(None, ge=0, le=1, description="Charging limit SoC [-]")


class NetworkSection(_Section):
    """``[network]``: a network file, or the benchmark grid generator."""

    file: str | None = Field(None, description="Network file, relative to the scenario")
    generator: Literal["grid"] | None = Field(None, description="Built-in generator")
    n: int | None = Field(None, ge=2, le=400, description="Grid nodes per side")
    spacing_m: float = Field(500.0, gt=0, description="Grid spacing [m]", **_FINITE)

    @model_validator(mode="after")
    def _one_source(self):
        if (self.file is None) == (self.generator is None):
            raise ValueError("give either file or generator")
        if self.generator == "grid" and self.n is None:
            raise ValueError("the grid generator needs n (nodes per side)")
        if self.generator is None and self.n is not None:
            raise ValueError("n applies to the grid generator only")
        return self


class QuerySection(_Section):
    """One ``[[queries]]`` entry."""

    name: str | None = Field(None, min_length=1)
    origin: str = Field(min_length=1)
    destination: str = Field(min_length=1)
    objective: Literal["time", "energy"] = "time"
    payload_kg: float = Field(0.0, ge=0, description="Payload [kg]", **_FINITE)

    @field_validator("origin", "destination", mode="before")
    @classmethod
    def _node_id(cls, value):
        # Node ids are strings; the grid's are integers written as strings.
        if isinstance(value, int) and not isinstance(value, bool):
            return str(value)
        return value


class GridQueriesSection(_Section):
    """``[grid_queries]``: the benchmark query set of the grid generator."""

    count: int = Field(ge=1, le=10000, description="Pairs drawn (o == d pairs dropped)")
    objective: Literal["time", "energy"] = "time"
    payload_kg: float = Field(0.0, ge=0, **_FINITE)


class Axis(_Section):
    """One sweep axis: its values, and the queries it applies to (default: all)."""

    values: list[float] = Field(min_length=1, description="Values of the parameter")
    queries: list[str] | None = Field(None, min_length=1, description="Query names")

    @field_validator("values", mode="before")
    @classmethod
    def _numbers(cls, value):
        if isinstance(value, list) and any(
            isinstance(v, bool) or not isinstance(v, (int, float)) for v in value
        ):
            raise ValueError("values must be numbers")
        return value

    @field_validator("values")
    @classmethod
    def _finite(cls, value):
        if any(not math.isfinite(v) for v in value):
            raise ValueError("values must be finite numbers")
        if len(set(value)) != len(value):
            raise ValueError("values must not repeat")
        return value


def _axis_before(value):
    if isinstance(value, list):
        return {"values": value}
    return value


def _check_bounds(name: str, axis: Axis | None, lo: float, hi: float | None, strict: bool):
    if axis is None:
        return axis
    bad = [v for v in axis.values if (v <= lo if strict else v < lo) or (hi is not None and v > hi)]
    if bad:
        if hi is not None:
            raise ValueError(f"values must lie in [{lo:g}, {hi:g}]")
        raise ValueError(
            "values must be positive numbers" if strict else "values must be non-negative numbers"
        )
    return axis


class SweepSection(_Section):
    """``[sweep]``: one axis per key (list of values or ``{values, queries}``)."""

    payload_kg: Axis | None = Field(None, description="Payload [kg]")
    capacity_wh: Axis | None = Field(None, description="Battery capacity [Wh]")
    soc_initial: Axis | None = Field(None, description="Initial SoC [-]")
    soc_min: Axis | None = Field(None, description="Reserve SoC [-]")
    Kt_scale: Axis | None = Field(None, description="Factor on every terrain's Kt [-]")
    Kt: dict[str, Axis] | None = Field(None, description="Kt of one terrain [N]")
    charger_power_w: Axis | None = Field(None, description="Rated power of every charger [W]")
    charger_power_scale: Axis | None = Field(None, description="Factor on charger power [-]")
    speed_scale: Axis | None = Field(None, description="Factor on every speed [-]")
    cruise_speed_mps: Axis | None = Field(None, description="Vehicle cruise speed [m/s]")

    @field_validator(
        "payload_kg",
        "capacity_wh",
        "soc_initial",
        "soc_min",
        "Kt_scale",
        "charger_power_w",
        "charger_power_scale",
        "speed_scale",
        "cruise_speed_mps",
        mode="before",
    )
    @classmethod
    def _shorthand(cls, value):
        return _axis_before(value)

    @field_validator("Kt", mode="before")
    @classmethod
    def _kt_shorthand(cls, value):
        if isinstance(value, dict):
            return {k: _axis_before(v) for k, v in value.items()}
        return value

    @field_validator("payload_kg")
    @classmethod
    def _payload(cls, v):
        return _check_bounds("payload_kg", v, 0.0, None, strict=False)

    @field_validator("capacity_wh", "charger_power_w", "cruise_speed_mps")
    @classmethod
    def _positive(cls, v):
        return _check_bounds("", v, 0.0, None, strict=True)

    @field_validator("Kt_scale", "charger_power_scale", "speed_scale")
    @classmethod
    def _scale(cls, v):
        return _check_bounds("", v, 0.0, None, strict=True)

    @field_validator("soc_initial", "soc_min")
    @classmethod
    def _soc(cls, v):
        return _check_bounds("", v, 0.0, 1.0, strict=False)

    @field_validator("Kt")
    @classmethod
    def _kt(cls, value):
        if value:
            for terrain, axis in value.items():
                if any(x < 0 for x in axis.values):
                    raise ValueError(f"Kt.{terrain}: values must be non-negative forces [N]")
        return value


class PlotsSection(_Section):
    """``[plots]``: options of the figures."""

    soc_query: str | None = Field(None, description="Query drawn in the SoC-along-route plot")


class ScenarioFile(_Section):
    """The whole scenario file (TOML), as parsed; see the module docstring."""

    name: str | None = None
    description: str | None = None
    vehicle: VehicleSection | None = None
    battery: BatterySection | None = None
    network: NetworkSection
    queries: list[QuerySection] = Field(default_factory=list)
    grid_queries: GridQueriesSection | None = None
    sweep: SweepSection = Field(default_factory=SweepSection)
    plots: PlotsSection = Field(default_factory=PlotsSection)


# name -> (sweep field, kind); kind says what the axis changes.
SWEEP_AXES = {
    "payload_kg": "query",
    "capacity_wh": "battery",
    "soc_initial": "battery",
    "soc_min": "battery",
    "Kt_scale": "vehicle",
    "Kt.*": "vehicle",
    "charger_power_w": "network",
    "charger_power_scale": "network",
    "speed_scale": "network",
    "cruise_speed_mps": "vehicle",
}
_AXIS_UNITS = {
    "payload_kg": ("payload", "t", 1e-3),
    "capacity_wh": ("battery capacity", "kWh", 1e-3),
    "soc_initial": ("initial SoC", "%", 100.0),
    "soc_min": ("reserve SoC", "%", 100.0),
    "Kt_scale": ("Kt scale", "-", 1.0),
    "charger_power_w": ("charger power", "kW", 1e-3),
    "charger_power_scale": ("charger power scale", "-", 1.0),
    "speed_scale": ("speed scale", "-", 1.0),
    "cruise_speed_mps": ("cruise speed", "km/h", 3.6),
}


# ---------------------------------------------------------------------------------------------
# Resolved scenario
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepAxis:
    """A resolved sweep axis: ``key`` (``"payload_kg"``, ``"Kt.paddock"``), its values and
    the names of the queries it applies to (None: all)."""

    key: str
    values: tuple[float, ...]
    queries: frozenset[str] | None
    kind: str

    def applies_to(self, query_name: str) -> bool:
        return self.queries is None or query_name in self.queries

    @property
    def label(self) -> str:
        if self.key.startswith("Kt."):
            return f"Kt {self.key[3:]} [kN]"
        what, unit, _ = _AXIS_UNITS[self.key]
        return f"{what} [{unit}]" if unit != "-" else what

    def describe(self, value: float) -> str:
        """``"payload 60 t"``: the value in display units, for legends."""
        if self.key.startswith("Kt."):
            return f"Kt {self.key[3:]} {self.display(value):.3g} kN"
        what, unit, _ = _AXIS_UNITS[self.key]
        unit = "" if unit == "-" else (" %" if unit == "%" else f" {unit}")
        return f"{what} {self.display(value):.4g}{unit}"

    def display(self, value: float) -> float:
        if self.key.startswith("Kt."):
            return value * 1e-3
        return value * _AXIS_UNITS[self.key][2]


@dataclass(frozen=True)
class ScenarioQuery:
    name: str
    origin: str
    destination: str
    objective: str
    payload_kg: float
    loc: tuple = ()


@dataclass
class Scenario:
    """A validated scenario: everything needed to run it.

    Attributes
    ----------
    path : pathlib.Path
        The scenario file.
    name : str
        Title (the file's ``name``, else its stem).
    vehicle : dict
        Planner vehicle (validated by :class:`planner.models.Vehicle`), without battery.
    battery : dict
        Planner battery (validated by :class:`planner.models.Battery`).
    network_data : dict or None
        The network in the planner's JSON format, when available as a dict.
    network_source : dict or pathlib.Path
        What :func:`planner.load_network` is given.
    queries : list of ScenarioQuery
    axes : list of SweepAxis
    soc_query : str
        The query drawn in the SoC-along-route plot.
    """

    path: Path
    name: str
    description: str | None
    vehicle: dict
    battery: dict
    network_data: dict | None
    network_source: Any
    queries: list[ScenarioQuery]
    axes: list[SweepAxis]
    soc_query: str
    text: str = field(repr=False, default="")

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


class _Ctx:
    """Raises ScenarioErrors that name the file, line and key."""

    def __init__(self, path: Path, text: str):
        self.path = path
        self.text = text
        self._lines = None

    def line(self, loc) -> int | None:
        if self._lines is None:
            self._lines = _TomlScanner(self.text).lines
        loc = tuple(loc)
        if not loc:
            return None
        for k in range(len(loc), 0, -1):
            if loc[:k] in self._lines:
                return self._lines[loc[:k]]
        return None

    def error(self, loc, message: str, line_loc=None) -> ScenarioError:
        loc = tuple(loc)
        line = self.line(line_loc or loc) if loc else None
        key = _dotted(loc) if loc else None
        where = f"{self.path.name}:{line}" if line else f"{self.path.name}"
        text = f"{where}: {key}: {message}" if key else f"{where}: {message}"
        return ScenarioError(text, path=self.path, line=line, key=key)


def _allowed_keys(loc: tuple) -> list[str] | None:
    """Field names of the schema model at ``loc`` (for 'unknown key' messages)."""
    import typing

    model: Any = ScenarioFile
    for part in loc:
        if isinstance(part, int):
            continue
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return None
        info = model.model_fields.get(part)
        if info is None:
            return sorted(model.model_fields)
        ann = info.annotation
        # unwrap Optional / list / dict to the model inside
        for _ in range(4):
            args = [a for a in typing.get_args(ann) if a is not type(None)]
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                break
            if not args:
                break
            ann = args[-1]
        model = ann
    if isinstance(model, type) and issubclass(model, BaseModel):
        return sorted(model.model_fields)
    return None


def _pydantic_message(err: dict) -> str:
    kind = err.get("type", "")
    msg = err.get("msg", "invalid value")
    if kind == "extra_forbidden":
        allowed = _allowed_keys(tuple(err["loc"][:-1]))
        extra = f" (allowed: {', '.join(allowed)})" if allowed else ""
        return "unknown key" + extra
    if kind == "missing":
        return "required key is missing"
    for prefix in ("Value error, ", "Assertion failed, "):
        if msg.startswith(prefix):
            msg = msg[len(prefix) :]
    inp = err.get("input")
    if kind not in ("value_error",) and not isinstance(inp, (dict, list)):
        msg = f"{msg}, got {inp!r}"
    return msg


def _raise_validation(ctx: _Ctx, exc: ValidationError, prefix: tuple = ()) -> None:
    err = exc.errors()[0]
    loc = prefix + tuple(err["loc"])
    if "values" in loc:
        k = loc.index("values")
        ctx.line(())
        if loc[: k + 1] not in ctx._lines and loc[:k] in ctx._lines:
            loc = loc[:k] + loc[k + 1 :]  # the list shorthand ``axis = [...]``
    msg = _pydantic_message(err)
    line_loc = None
    if msg.startswith("values") and ctx.line(loc + ("values",)) != ctx.line(loc):
        line_loc = loc + ("values",)  # a sweep axis written as a table: point at its values
    raise ctx.error(loc, msg, line_loc) from None


def _read_json(ctx: _Ctx, loc: tuple, rel: str) -> tuple[Path, Any]:
    p = Path(rel)
    if not p.is_absolute():
        p = ctx.path.parent / p
    if not p.is_file():
        raise ctx.error(loc, f"file not found: {rel}")
    try:
        return p, json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ctx.error(loc, f"{rel}:{exc.lineno}: invalid JSON: {exc.msg}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ctx.error(loc, f"cannot read {rel}: {exc}") from None


def load_scenario(path) -> Scenario:
    """Read and validate a scenario file.

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML scenario file.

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
    from planner.grid import grid_network, grid_queries
    from planner.models import Battery, NetworkSpec, Vehicle

    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: scenario file not found", path=path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read scenario file: {exc}", path=path) from None
    ctx = _Ctx(path, text)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        line = getattr(exc, "lineno", None) or (int(m.group(1)) if m else None)
        msg = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", msg)
        col = f" (column {m.group(2)})" if m else ""
        where = f"{path.name}:{line}" if line else path.name
        raise ScenarioError(
            f"{where}: TOML syntax error: {msg}{col}", path=path, line=line
        ) from None
    try:
        spec = ScenarioFile.model_validate(raw)
    except ValidationError as exc:
        _raise_validation(ctx, exc)

    # -- network -----------------------------------------------------------------------
    net = spec.network
    network_data = None
    if net.generator == "grid":
        network_data = grid_network(net.n, spacing_m=net.spacing_m)
        network_source = network_data
    else:
        suffix = Path(net.file).suffix.lower()
        if suffix == ".json":
            npath, network_data = _read_json(ctx, ("network", "file"), net.file)
            if not isinstance(network_data, dict) or "nodes" not in network_data:
                raise ctx.error(("network", "file"), f"{net.file}: not a network (no 'nodes')")
            try:
                NetworkSpec.model_validate(network_data)
            except ValidationError as exc:
                err = exc.errors()[0]
                raise ctx.error(
                    ("network", "file"),
                    f"{net.file}: {_dotted(err['loc'])}: {_pydantic_message(err)}",
                ) from None
            network_source = network_data
        else:
            npath = Path(net.file)
            if not npath.is_absolute():
                npath = path.parent / npath
            if not npath.is_file():
                raise ctx.error(("network", "file"), f"file not found: {net.file}")
            network_source = npath

    # -- vehicle -----------------------------------------------------------------------
    vsec = spec.vehicle
    base: dict = {}
    vloc: tuple = ("vehicle",)
    if vsec is not None and vsec.file is not None:
        _, base = _read_json(ctx, ("vehicle", "file"), vsec.file)
        if not isinstance(base, dict):
            raise ctx.error(("vehicle", "file"), f"{vsec.file}: not a JSON object")
        if "vehicle" in base and isinstance(base["vehicle"], dict) and "Km" not in base:
            base = base["vehicle"]
        vloc = ("vehicle", "file")
    elif network_data is not None and isinstance(network_data.get("vehicle"), dict):
        base = network_data["vehicle"]
        vloc = ("network",)
    elif vsec is None:
        raise ctx.error((), "no [vehicle] table, and the network carries no vehicle")
    vehicle = copy.deepcopy(base)
    inline = {} if vsec is None else vsec.model_dump(exclude_none=True, exclude={"file"})
    if "Kt" in inline and isinstance(vehicle.get("Kt"), dict):
        vehicle["Kt"] = {**vehicle["Kt"], **inline.pop("Kt")}
    vehicle.update(inline)
    try:
        vmodel = Vehicle.model_validate(vehicle)
    except ValidationError as exc:
        err = exc.errors()[0]
        first = err["loc"][0] if err["loc"] else None
        if first in inline or vsec is not None and first == "Kt" and vsec.Kt is not None:
            raise ctx.error(("vehicle",) + tuple(err["loc"]), _pydantic_message(err)) from None
        raise ctx.error(vloc, f"vehicle.{_dotted(err['loc'])}: {_pydantic_message(err)}") from None
    vehicle = vmodel.model_dump(exclude_none=True)
    vehicle_battery = vehicle.pop("battery", None) or {}

    # -- battery -----------------------------------------------------------------------
    battery = dict(vehicle_battery)
    if spec.battery is not None:
        battery.update(spec.battery.model_dump(exclude_none=True))
    if not battery:
        raise ctx.error((), "no [battery] table, and the vehicle has no battery")
    try:
        battery = Battery.model_validate(battery).model_dump()
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ("battery",) + tuple(err["loc"]) if spec.battery is not None else vloc
        raise ctx.error(loc, _pydantic_message(err)) from None

    # -- queries -----------------------------------------------------------------------
    queries: list[ScenarioQuery] = []
    for i, q in enumerate(spec.queries):
        queries.append(
            ScenarioQuery(
                name=q.name or f"q{i + 1}",
                origin=q.origin,
                destination=q.destination,
                objective=q.objective,
                payload_kg=q.payload_kg,
                loc=("queries", i),
            )
        )
    if spec.grid_queries is not None:
        if net.generator != "grid":
            raise ctx.error(("grid_queries",), 'needs [network] generator = "grid"')
        gq = spec.grid_queries
        for k, (o, d) in enumerate(grid_queries(net.n, gq.count)):
            queries.append(
                ScenarioQuery(
                    f"grid{k + 1}", o, d, gq.objective, gq.payload_kg, loc=("grid_queries",)
                )
            )
    if not queries:
        raise ctx.error((), "no queries: add [[queries]] (or [grid_queries] with the grid)")
    names = [q.name for q in queries]
    for i, q in enumerate(queries):
        if names.index(q.name) != i:
            raise ctx.error(("queries", i, "name"), f"duplicate query name {q.name!r}")

    # nodes and terrains, checked here so that errors point at the file
    if network_data is not None:
        node_ids = {str(n.get("id")) for n in network_data.get("nodes", [])}
        for i, q in enumerate(spec.queries):
            for key in ("origin", "destination"):
                node = getattr(q, key)
                if node not in node_ids:
                    raise ctx.error(
                        ("queries", i, key), f"unknown node {node!r} in {_net_name(net)}"
                    )
        terrains = sorted({str(e.get("terrain")) for e in network_data.get("edges", [])})
        missing = [t for t in terrains if t not in vehicle["Kt"]]
        if missing:
            loc = ("vehicle", "Kt") if vsec is not None and vsec.Kt is not None else vloc
            raise ctx.error(
                loc,
                f"no Kt for terrain(s) {', '.join(map(repr, missing))} used by "
                f"{_net_name(net)} (vehicle.Kt has: {', '.join(sorted(vehicle['Kt']))})",
            )

    # -- sweep axes ----------------------------------------------------------------------
    axes: list[SweepAxis] = []
    sw = spec.sweep
    for key in SweepSection.model_fields:
        if key == "Kt":
            for terrain, axis in (sw.Kt or {}).items():
                if terrain not in vehicle["Kt"]:
                    raise ctx.error(
                        ("sweep", "Kt", terrain),
                        f"terrain {terrain!r} has no Kt in the vehicle "
                        f"(has: {', '.join(sorted(vehicle['Kt']))})",
                    )
                axes.append(_axis(ctx, f"Kt.{terrain}", ("sweep", "Kt", terrain), axis, names))
            continue
        axis = getattr(sw, key)
        if axis is not None:
            axes.append(_axis(ctx, key, ("sweep", key), axis, names))
    if any(a.kind == "network" for a in axes) and network_data is None:
        raise ctx.error(
            ("network", "file"),
            "charger and speed sweeps need the network as JSON (nodes/edges/chargers)",
        )
    soc_query = spec.plots.soc_query or queries[0].name
    if soc_query not in names:
        raise ctx.error(("plots", "soc_query"), f"unknown query {soc_query!r}")
    return Scenario(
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
        text=text,
    )


def _net_name(net: NetworkSection) -> str:
    return net.file if net.file else f"the {net.generator} network"


def _axis(ctx: _Ctx, key: str, loc: tuple, axis: Axis, names: list[str]) -> SweepAxis:
    if axis.queries is not None:
        for j, qn in enumerate(axis.queries):
            if qn not in names:
                raise ctx.error(loc + ("queries", j), f"unknown query {qn!r}")
    kind = SWEEP_AXES["Kt.*" if key.startswith("Kt.") else key]
    return SweepAxis(
        key=key,
        values=tuple(float(v) for v in axis.values),
        queries=None if axis.queries is None else frozenset(axis.queries),
        kind=kind,
    )


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------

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


@dataclass
class ScenarioResult:
    """What :func:`run_scenario` produced.

    Attributes
    ----------
    scenario : Scenario
    rows : list of dict
        One row per (query, combination of swept values); keys are ``columns``.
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
        return sum(1 for r in self.rows if r["feasible"])

    def to_json(self) -> dict:
        """The table as a JSON-ready object (the content of ``results.json``)."""
        return {
            "scenario": self.scenario.name,
            "file": self.scenario.path.name,
            "description": self.scenario.description,
            "axes": {a.key: list(a.values) for a in self.scenario.axes},
            "columns": self.columns,
            "rows": self.rows,
        }


def _apply_network(data: dict, params: dict) -> dict:
    """A copy of the network dict with the network-level sweep values applied."""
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


def _apply_vehicle(vehicle: dict, params: dict) -> dict:
    v = copy.deepcopy(vehicle)
    if "Kt_scale" in params:
        v["Kt"] = {t: kt * params["Kt_scale"] for t, kt in v["Kt"].items()}
    for key, val in params.items():
        if key.startswith("Kt."):
            v["Kt"][key[3:]] = val * params.get("Kt_scale", 1.0)
    if "cruise_speed_mps" in params:
        v["cruise_speed_mps"] = params["cruise_speed_mps"]
    if "speed_scale" in params and v.get("cruise_speed_mps"):
        v["cruise_speed_mps"] = v["cruise_speed_mps"] * params["speed_scale"]
    return v


def _apply_battery(battery: dict, params: dict) -> dict:
    b = dict(battery)
    for key in ("capacity_wh", "soc_initial", "soc_min"):
        if key in params:
            b[key] = params[key]
    if b["soc_min"] > b["soc_max"]:
        b["soc_min"] = b["soc_max"]
    return b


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


def run_scenario(path, out_dir=None, progress: bool = True) -> ScenarioResult:
    """Run a scenario file: plan every query for every combination of swept values.

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML scenario file (see the module docstring for the schema).
    out_dir : str or pathlib.Path, optional
        Directory for ``results.csv``, ``results.json`` and the PNG plots; created if
        needed. None: ``<scenario stem>_results`` in the current directory.
    progress : bool, optional
        Show a progress bar on standard error (only when it is a terminal).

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
    result = compute_scenario(scenario, progress=progress)
    out = Path(out_dir) if out_dir is not None else Path.cwd() / f"{scenario.path.stem}_results"
    write_results(result, out)
    return result


def compute_scenario(scenario: Scenario, progress: bool = True) -> ScenarioResult:
    """Plan every combination of a loaded scenario (no files written)."""
    from planner import load_network, plan
    from planner.errors import PlannerError, RouteInfeasible

    ctx = _Ctx(scenario.path, scenario.text)
    networks: dict[tuple, Any] = {}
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
                source = (
                    _apply_network(scenario.network_data, dict(nk))
                    if scenario.network_data is not None
                    else scenario.network_source
                )
                try:
                    network = load_network(source)
                except PlannerError as exc:
                    field_txt = f"{exc.field}: " if getattr(exc, "field", None) else ""
                    raise ctx.error(("network",), f"{field_txt}{exc}") from None
                networks[nk] = network
            vehicle = _apply_vehicle(scenario.vehicle, params)
            battery = _apply_battery(scenario.battery, params)
            payload = params.get("payload_kg", q.payload_kg)
            query = {
                "vehicle": vehicle,
                "battery": battery,
                "origin": q.origin,
                "destination": q.destination,
                "objective": q.objective,
                "payload_kg": payload,
            }
            try:
                answer = plan(query, network=network)
            except RouteInfeasible as exc:
                answer = None
                reason = exc.reason
            except PlannerError as exc:
                field_txt = f" ({exc.field})" if getattr(exc, "field", None) else ""
                raise ctx.error(
                    q.loc, f"query {q.name!r} with {params}{field_txt}: {exc}"
                ) from None
            row = {
                "query": q.name,
                "origin": q.origin,
                "destination": q.destination,
                "objective": q.objective,
                **{k: params.get(k) for k in extra_cols},
                "payload_kg": payload,
                "capacity_wh": battery["capacity_wh"],
                "soc_initial": battery["soc_initial"],
            }
            if answer is None:
                row.update(_empty_result(reason))
            else:
                row.update(_answer_row(answer, network, battery))
            row["_params"] = params
            row["_vehicle"] = vehicle
            row["_battery"] = battery
            row["_network_key"] = nk
            rows.append(row)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return ScenarioResult(scenario=scenario, rows=rows, columns=columns, networks=networks)


def _empty_result(reason) -> dict:
    return {
        "feasible": False,
        "distance_m": None,
        "energy_wh": None,
        "drive_time_s": None,
        "charge_time_s": None,
        "total_time_s": None,
        "soc_final": None,
        "charged_wh": 0.0,
        "n_charging_stops": 0,
        "charging_nodes": [],
        "path": [],
        "reason": reason,
    }


def _answer_row(answer, network, battery) -> dict:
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
        "_stops": [s.model_dump() for s in stops],
    }


# ---------------------------------------------------------------------------------------------
# Network access (edge lengths and energies along a path)
# ---------------------------------------------------------------------------------------------


def _edge_table(network) -> dict:
    """``(source, target) -> edge attributes`` of a loaded network (cached on it)."""
    cached = getattr(network, "_scenario_edge_table", None)
    if cached is not None:
        return cached
    graph = getattr(network, "graph", network)
    table = {}
    for s, t, data in graph.edges(data=True):
        table.setdefault((str(s), str(t)), []).append(data)
    try:
        network._scenario_edge_table = table
    except AttributeError:
        pass
    return table


def _path_length_m(network, path: list[str]) -> float | None:
    try:
        table = _edge_table(network)
        total = 0.0
        for a, b in zip(path, path[1:], strict=False):
            total += min(float(d["length_m"]) for d in table[(str(a), str(b))])
        return total
    except (KeyError, TypeError, AttributeError, ValueError):
        return None


def soc_profile(network, vehicle: dict, battery: dict, payload_kg: float, answer) -> dict:
    """State of charge at every node of an answer's path, from the per-edge energies.

    The walk is replayed under the planner's rule: along an edge ``s' = min(s - e, soc_max*C)``;
    at a charging stop the SoC rises from ``soc_arrival`` to ``soc_departure``.

    Parameters
    ----------
    network : planner.Network
        The loaded network the answer was planned on.
    vehicle, battery : dict
        The planner vehicle and battery of the query.
    payload_kg : float
        Payload of the query [kg].
    answer : planner.Answer
        A feasible answer.

    Returns
    -------
    dict
        ``distance_km`` and ``soc`` (lists, one entry per point: a charging stop adds a second
        point at the same distance) and ``soc_final`` (the replayed final SoC [-]).
    """
    from planner.models import Vehicle

    energy = _edge_energies(network, Vehicle.model_validate(vehicle), payload_kg)
    table = _edge_table(network)
    cap = battery["capacity_wh"]
    s = battery["soc_initial"] * cap
    smax = battery["soc_max"] * cap
    stops = list(answer.charging_stops or [])
    path = list(answer.path)
    dist = 0.0
    xs, ys = [0.0], [s / cap]
    stop_i = 0

    def charge_here(node):
        nonlocal s, stop_i
        while stop_i < len(stops) and str(stops[stop_i].node) == str(node):
            # a walk may pass a charger node more than once: charge where the SoC matches
            if abs(s / cap - stops[stop_i].soc_arrival) > 0.02 and _later_visit(path, idx, node):
                return
            s = stops[stop_i].soc_departure * cap
            xs.append(dist / 1000.0)
            ys.append(s / cap)
            stop_i += 1

    idx = 0
    charge_here(path[0])
    for idx in range(1, len(path)):
        a, b = str(path[idx - 1]), str(path[idx])
        options = [(energy[(a, b, k)], d) for k, d in enumerate(table[(a, b)])]
        e, d = min(options, key=lambda x: x[0])
        dist += float(d["length_m"])
        s = min(s - e, smax)
        xs.append(dist / 1000.0)
        ys.append(s / cap)
        charge_here(b)
    return {"distance_km": xs, "soc": ys, "soc_final": s / cap}


def _later_visit(path, idx, node) -> bool:
    return any(str(n) == str(node) for n in path[idx + 1 :])


def _edge_energies(network, vehicle, payload_kg) -> dict:
    """``(source, target, 0) -> energy_wh`` for every edge of the network."""
    from planner.energy import edge_energy_wh

    values = edge_energy_wh(network, vehicle, payload_kg)
    keys = getattr(network, "edge_keys", None)
    if keys is None:
        keys = [(s, t) for s, t in network.graph.edges()]
    if isinstance(values, dict):
        items = values.items()
    else:
        items = zip(keys, values, strict=True)
    return {(str(k[0]), str(k[1]), 0): float(v) for k, v in items}


# ---------------------------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------------------------


def _public(row: dict) -> dict:
    return {k: v for k, v in row.items() if not k.startswith("_")}


def write_results(result: ScenarioResult, out_dir) -> dict[str, Path]:
    """Write ``results.csv``, ``results.json`` and the PNG plots into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    csv_path = out / "results.csv"
    with csv_path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=result.columns)
        writer.writeheader()
        for row in result.rows:
            flat = {}
            for k in result.columns:
                v = row.get(k)
                if isinstance(v, list):
                    v = ";".join(map(str, v))
                elif v is None:
                    v = ""
                flat[k] = v
            writer.writerow(flat)
    files["csv"] = csv_path
    json_path = out / "results.json"
    payload = result.to_json()
    payload["rows"] = [_public(r) for r in result.rows]
    json_path.write_text(json.dumps(payload, indent=1, allow_nan=False))
    files["json"] = json_path
    files.update(_plots(result, out))
    result.out_dir = out
    result.files = files
    return files


def _plots(result: ScenarioResult, out: Path) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    files: dict[str, Path] = {}
    scenario = result.scenario
    axes = [a for a in scenario.axes if len(a.values) > 1]
    for axis in axes:
        fig = _axis_figure(plt, result, axis, [a for a in axes if a is not axis])
        if fig is None:
            continue
        name = f"sweep_{axis.key.replace('.', '_')}"
        p = out / f"{name}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        files[name] = p
    fig = _soc_figure(plt, result)
    if fig is not None:
        p = out / "soc_along_route.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        files["soc_along_route"] = p
    return files


def _fmt(axis: SweepAxis, value) -> str:
    return axis.describe(value)


def _axis_figure(plt, result: ScenarioResult, axis: SweepAxis, others: list[SweepAxis]):
    rows = [r for r in result.rows if axis.key in r["_params"]]
    if not rows:
        return None
    queries = list(dict.fromkeys(r["query"] for r in rows))
    others = [o for o in others if any(o.key in r["_params"] for r in rows)]

    def other_key(r):
        return tuple(r["_params"].get(o.key) for o in others)

    def other_label(k):
        return ", ".join(_fmt(o, v) for o, v in zip(others, k, strict=False) if v is not None)

    per_series = len({(r["query"], other_key(r)) for r in rows}) <= 12

    def group_label(k, rs):
        return other_label(k) or ", ".join(dict.fromkeys(r["query"] for r in rs))

    fig, ax = plt.subplots(2, 2, figsize=(13, 7.5))
    (a_e, a_t), (a_s, a_f) = ax
    xs_all = sorted(axis.values)
    if per_series:
        series: dict = {}
        for r in rows:
            series.setdefault((r["query"], other_key(r)), []).append(r)
        others_seen: dict = {}
        for (qn, ok), rs in series.items():
            rs = sorted(rs, key=lambda r: r["_params"][axis.key])
            x = [axis.display(r["_params"][axis.key]) for r in rs]
            label = qn + (f" ({other_label(ok)})" if other_label(ok) else "")

            def col(name, scale, rs=rs):
                return [
                    r[name] * scale if r["feasible"] and r[name] is not None else math.nan
                    for r in rs
                ]

            color = f"C{queries.index(qn) % 10}"
            k = others_seen.setdefault(ok, len(others_seen))
            style = {
                "color": color,
                "ls": ("-", "--", ":", "-.")[k % 4],
                "marker": ("o", "s", "^", "D", "v")[k % 5],
            }
            a_e.plot(x, col("energy_wh", 1e-3), label=label, **style)
            a_t.plot(x, col("total_time_s", 1 / 60), **style)
            a_s.plot(x, col("soc_final", 100), **style)
            infeasible = [xi for xi, r in zip(x, rs, strict=True) if not r["feasible"]]
            if infeasible:
                a_e.plot(infeasible, [0] * len(infeasible), "x", color=color, ms=9)
        a_e.set_title("energy drawn (x: infeasible)")
        a_t.set_title("total time (drive + charge)")
        a_s.set_title("final state of charge")
    else:
        groups: dict = {}
        for r in rows:
            groups.setdefault(other_key(r), []).append(r)
        common_counts = []
        for ok, rs in groups.items():
            # medians over the queries feasible at every value where any is feasible, so
            # that the curves compare the same trips
            by_v = {v: [r for r in rs if r["_params"][axis.key] == v] for v in xs_all}
            live = [v for v in xs_all if any(r["feasible"] for r in by_v[v])]
            common = set(r["query"] for r in rs)
            for v in live:
                common &= {r["query"] for r in by_v[v] if r["feasible"]}
            common_counts.append(len(common))
            x, e, t, st = [], [], [], []
            for v in xs_all:
                sel = [r for r in by_v[v] if r["feasible"] and r["query"] in common]
                x.append(axis.display(v))
                e.append(_median([r["energy_wh"] * 1e-3 for r in sel]))
                t.append(_median([r["total_time_s"] / 60 for r in sel]))
                st.append(_median([r["n_charging_stops"] for r in sel]))
            label = group_label(ok, rs)
            line = a_e.plot(x, e, marker="o", label=label)[0]
            a_t.plot(x, t, marker="o", color=line.get_color())
            a_s.plot(x, st, marker="o", color=line.get_color())
        n_c = min(common_counts) if common_counts else 0
        what = f"median over the {n_c} queries feasible at each value shown"
        a_e.set_title(f"energy drawn\n{what}", fontsize=10)
        a_t.set_title(f"total time (drive + charge)\n{what}", fontsize=10)
        a_s.set_title(f"charging stops\n{what}", fontsize=10)
    # feasible share over queries
    groups2: dict = {}
    for r in rows:
        groups2.setdefault(other_key(r), []).append(r)
    for ok, rs in groups2.items():
        x, f = [], []
        for v in xs_all:
            sel = [r for r in rs if r["_params"][axis.key] == v]
            if sel:
                x.append(axis.display(v))
                f.append(100.0 * sum(r["feasible"] for r in sel) / len(sel))
        a_f.plot(x, f, marker="o", label=group_label(ok, rs))
    a_f.set_title(f"feasible share of {len(queries)} queries")
    a_f.set_ylim(-5, 105)
    a_e.set_ylabel("energy [kWh]")
    a_t.set_ylabel("time [min]")
    a_s.set_ylabel("final SoC [%]" if per_series else "stops")
    a_f.set_ylabel("feasible [%]")
    for a in (a_e, a_t, a_s, a_f):
        a.set_xlabel(axis.label)
        a.grid(True, alpha=0.3)
    handles, labels = a_e.get_legend_handles_labels()
    if len(groups2) > 1 and per_series:
        a_f.legend(fontsize=8)
    fig.suptitle(f"{result.scenario.name}: sweep of {axis.label}")
    if labels:
        fig.legend(handles, labels, loc="center right", fontsize=8, frameon=False)
    # fixed margins: tight_layout costs more than drawing the figure
    fig.subplots_adjust(
        left=0.06, right=0.78 if labels else 0.98, bottom=0.08, top=0.88, hspace=0.45, wspace=0.22
    )
    return fig


def _median(values):
    values = sorted(v for v in values if v is not None)
    if not values:
        return math.nan
    m = len(values) // 2
    return values[m] if len(values) % 2 else 0.5 * (values[m - 1] + values[m])


def _soc_figure(plt, result: ScenarioResult):
    from planner.models import Answer, ChargingStop

    scenario = result.scenario
    rows = [r for r in result.rows if r["query"] == scenario.soc_query]
    if not rows:
        return None
    swept = [a for a in scenario.axes if a.key in rows[0]["_params"] and len(a.values) > 1]
    lead = swept[0] if swept else None
    fixed = {}
    for a in swept[1:]:  # other axes at the value with the most feasible routes
        counts = [
            sum(r["feasible"] for r in rows if r["_params"].get(a.key) == v) for v in a.values
        ]
        fixed[a.key] = a.values[counts.index(max(counts))]
    chosen = [r for r in rows if all(r["_params"].get(k) == v for k, v in fixed.items())]
    chosen = chosen[:8]
    networks = result.networks
    fig, ax = plt.subplots(figsize=(9, 5))
    drawn = 0
    soc_min = None
    for r in chosen:
        if not r["feasible"] or not r["path"]:
            continue
        ans = Answer(
            feasible=True,
            path=r["path"],
            charging_stops=[ChargingStop(**s) for s in r.get("_stops", [])],
        )
        network = networks.get(r["_network_key"])
        prof = soc_profile(network, r["_vehicle"], r["_battery"], r["payload_kg"], ans)
        label = _fmt(lead, r["_params"][lead.key]) if lead else r["query"]
        ax.plot(prof["distance_km"], [100 * s for s in prof["soc"]], marker=".", label=label)
        soc_min = r["_battery"]["soc_min"]
        drawn += 1
    if not drawn:
        plt.close(fig)
        return None
    if soc_min is not None:
        ax.axhline(100 * soc_min, color="k", ls="--", lw=1, label="reserve (soc_min)")
    q = next(q for q in scenario.queries if q.name == scenario.soc_query)
    by_key = {a.key: a for a in swept}
    extra = ", ".join(by_key[k].describe(v) for k, v in fixed.items())
    ax.set_title(
        f"{scenario.name}: SoC along route {q.name} ({q.origin} \u2192 {q.destination})"
        + (f"\n{extra}" if extra else "")
    )
    ax.set_xlabel("distance along route [km]")
    ax.set_ylabel("state of charge [%]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.subplots_adjust(left=0.09, right=0.97, bottom=0.11, top=0.86)
    return fig
