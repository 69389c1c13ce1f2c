"""Convex programs of the planner (cvxpy + Clarabel).

Three programs, each independent of the graph search in :mod:`planner.search`, so that they
can both finish and verify its answers:

* :func:`charge_schedule` -- the charge amounts along a fixed walk (an LP for constant-power
  chargers), minimising charging time or energy drawn;
* :func:`flow_lp` -- the min-cost-flow LP over the SoC-expanded network, an independent
  verifier of the search on small networks;
* :func:`eco_speed` -- per-edge speeds on a chosen route that minimise energy under an arrival
  deadline (a convex program: energy per metre of the tractive model is convex in speed).

State of charge is handled in watt-hours, ``C = capacity_wh``; the semantics are those of the
planner (the module docstring of ``planner/search.py``): along an edge
``s' = min(s - energy_wh, soc_max*C)``, at a charger any amount up to ``soc_max*C`` may be
added, and ``s >= soc_min*C`` at every node, arrival included.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

__all__ = [
    "ChargeSchedule",
    "FlowResult",
    "EcoSpeedResult",
    "charge_schedule",
    "flow_lp",
    "eco_speed",
    "edge_energy_per_m_wh",
    "edge_force_n",
    "eco_speed_route",
]

_OK = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
_INFEASIBLE = (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)
# Relative tolerance (of the capacity) under which an LP's tiny charge is treated as zero and
# a reserve violation as round-off.
_REL_TOL = 1e-7
# Cached problems share their Parameters: one solve at a time (the service is threaded).
_SOLVE_LOCK = threading.Lock()


def _solve(problem: cp.Problem, what: str) -> str:
    """Solve with Clarabel; return the status. A solver failure raises RuntimeError."""
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:  # a failure, not an answer
        raise RuntimeError(f"{what}: the Clarabel solver failed: {exc}") from exc
    status = problem.status
    if status not in _OK and status not in _INFEASIBLE:
        raise RuntimeError(f"{what}: unexpected solver status {status!r}")
    return status


# --------------------------------------------------------------------------------------------
# Battery arguments
# --------------------------------------------------------------------------------------------


def _battery_wh(capacity_wh, soc_initial, soc_min, soc_max):
    for name, value in (
        ("capacity_wh", capacity_wh),
        ("soc_initial", soc_initial),
        ("soc_min", soc_min),
        ("soc_max", soc_max),
    ):
        if not np.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
    if capacity_wh <= 0:
        raise ValueError(f"capacity_wh must be positive, got {capacity_wh!r}")
    for name, value in (("soc_initial", soc_initial), ("soc_min", soc_min), ("soc_max", soc_max)):
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
    if soc_min > soc_max:
        raise ValueError(f"soc_min ({soc_min}) must not exceed soc_max ({soc_max})")
    C = float(capacity_wh)
    return C, soc_initial * C, soc_min * C, soc_max * C


# --------------------------------------------------------------------------------------------
# (a) Charge amounts along a fixed walk
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ChargeSchedule:
    """Charging along a fixed walk.

    Attributes
    ----------
    feasible : bool
        Whether some charging keeps the battery within its limits along the walk.
    charge_wh : numpy.ndarray
        Energy added at each node of the walk, shape ``(K+1,)`` (zero where no charger) [Wh].
    soc_arrival_wh, soc_departure_wh : numpy.ndarray
        State of charge on arriving at / leaving each node of the walk, shape ``(K+1,)`` [Wh]
        (exact replay of ``charge_wh`` under ``s' = min(s - e, soc_max*C)``).
    drive_time_s, charge_time_s, total_time_s : float
        Driving, charging and total time [s].
    energy_wh : float
        Energy drawn, ``s_start - s_end + charged`` [Wh].
    status : str
        Solver status, or ``"no charging needed"`` when the walk is feasible without charging.
    reason : str or None
        Why the walk is infeasible.
    stops : list of dict
        ``node``, ``index`` (position in the walk), ``energy_wh``, ``duration_s``,
        ``soc_arrival``, ``soc_departure`` of each charging stop.
    lp_value : float or None
        Optimum of the relaxed LP in the objective's units: charging time [s] or energy drawn
        [Wh] (None when no LP was solved). Equal to the exact replay's value (exactness of the
        relaxation).
    """

    feasible: bool
    charge_wh: np.ndarray
    soc_arrival_wh: np.ndarray
    soc_departure_wh: np.ndarray
    drive_time_s: float
    charge_time_s: float
    total_time_s: float
    energy_wh: float
    status: str
    reason: str | None = None
    stops: list = field(default_factory=list)
    lp_value: float | None = None


def replay_walk(energy_wh, charge_wh, s0_wh, cap_wh):
    """Exact state of charge along a walk for given charge amounts.

    ``d_i = a_i + q_i`` (a requested charge above the cap is cut at ``cap``),
    ``a_{i+1} = min(d_i - e_{i+1}, cap)``.

    Parameters
    ----------
    energy_wh : array_like
        Edge energies, shape ``(K,)`` [Wh].
    charge_wh : array_like
        Requested charge at each node, shape ``(K+1,)`` [Wh].
    s0_wh, cap_wh : float
        Initial state of charge and charging cap ``soc_max*C`` [Wh].

    Returns
    -------
    arrival, departure, charged : numpy.ndarray
        Shape ``(K+1,)`` each [Wh]; ``charged`` is the amount actually added.
    """
    e = np.asarray(energy_wh, dtype=float)
    q = np.asarray(charge_wh, dtype=float)
    K = e.shape[0]
    arr = np.empty(K + 1)
    dep = np.empty(K + 1)
    got = np.zeros(K + 1)
    s = float(s0_wh)
    for i in range(K + 1):
        arr[i] = s
        if q[i] > 0 and s < cap_wh:
            d = min(s + q[i], cap_wh)
            got[i] = d - s
            s = d
        dep[i] = s
        if i < K:
            s = min(s - e[i], cap_wh)
    return arr, dep, got


@lru_cache(maxsize=256)
def _walk_problem(K: int, visits: tuple, objective: str):
    """The fixed-walk LP for a walk of K edges with charger visits at ``visits``, built once.

    Variables: ``q`` (charge at each charger visit, >= 0), ``a`` (arrival SoC at nodes 1..K).
    Parameters: edge energies ``E``, ``s0``, ``smin``, ``cap``, the headroom at the origin
    ``cap0 = max(cap - s0, 0)``, charging seconds per Wh ``w`` and an energy bound (for the
    tie-break by time of the energy objective).
    """
    m = len(visits)
    E = cp.Parameter(K, name="E")
    s0 = cp.Parameter(name="s0")
    smin = cp.Parameter(name="smin")
    cap = cp.Parameter(name="cap")
    cap0 = cp.Parameter(nonneg=True, name="cap0")
    w = cp.Parameter(max(m, 1), nonneg=True, name="w")
    ebound = cp.Parameter(name="ebound")
    a = cp.Variable(K, name="a")
    q = cp.Variable(max(m, 1), nonneg=True, name="q")
    S = np.zeros((K + 1, max(m, 1)))
    for j, i in enumerate(visits):
        S[i, j] = 1.0
    charge_at = S @ q  # (K+1,)
    arrivals = cp.hstack([cp.reshape(s0, (1,), order="C"), a])  # a_0 = s0
    cons = [
        a <= arrivals[:K] + charge_at[:K] - E,  # relaxation of a' = min(d - e, cap)
        a <= cap,
        a >= smin,
    ]
    if m == 0:
        cons.append(q == 0)
    for j, i in enumerate(visits):
        if i == 0:
            cons.append(q[j] <= cap0)
        else:
            cons.append(a[i - 1] + q[j] <= cap)
    drawn = cp.sum(q[:m]) - a[K - 1] if m else -a[K - 1]
    charge_time = w[:m] @ q[:m] if m else cp.Constant(0.0)
    if objective == "time":
        prob = cp.Problem(cp.Minimize(charge_time), cons)
        tie = None
    else:
        prob = cp.Problem(cp.Minimize(drawn), cons)
        tie = cp.Problem(cp.Minimize(charge_time), cons + [drawn <= ebound])
    params = dict(E=E, s0=s0, smin=smin, cap=cap, cap0=cap0, w=w, ebound=ebound)
    return prob, tie, q, params


def charge_schedule(
    walk: Sequence[str],
    energy_wh,
    time_s,
    charger_power_w: Mapping[str, float],
    *,
    capacity_wh: float,
    soc_initial: float,
    soc_min: float = 0.0,
    soc_max: float = 1.0,
    objective: str = "time",
) -> ChargeSchedule:
    """Optimal charge amounts along a fixed walk with constant-power chargers (an LP).

    The exact dynamics ``a_{i+1} = min(a_i + q_i - e_{i+1}, cap)`` (``cap = soc_max*C``) are
    concave in the charges because of the ``min``. The LP uses the relaxation

        a_{i+1} <= a_i + q_i - e_{i+1},   a_{i+1} <= cap,   a_i >= soc_min*C,
        a_i + q_i <= cap  (q_0 <= max(cap - s_0, 0)),   q_i >= 0,

    minimising ``sum_i 3600 q_i / P_i`` (time) or ``s_0 - a_K + sum_i q_i`` (energy drawn;
    ties broken by charging time with a second LP).

    **The relaxation is exact.** Take any relaxed-feasible ``(q, a)`` and replay the same
    charges under the exact dynamics, cutting a charge at the cap: ``d~_i = min(a~_i + q_i,
    cap)``, ``a~_{i+1} = min(d~_i - e_{i+1}, cap)``. By induction ``a~_i >= a_i``: both maps
    are non-decreasing in the state, and ``a_i + q_i <= cap`` gives ``d~_i >= a_i + q_i``. So
    the replay keeps every reserve constraint (a higher SoC is never worse), charges
    ``q~_i <= q_i`` (less charging time) and ends with ``a~_K >= a_K`` (no more energy drawn).
    Hence the LP optimum equals the optimum of the exact, non-convex problem, and the returned
    profile is the exact replay of the LP's charges.

    Parameters
    ----------
    walk : sequence of str
        Node ids ``n_0..n_K`` (revisits allowed).
    energy_wh : array_like
        Battery energy of each edge of the walk, shape ``(K,)`` (negative: regeneration) [Wh].
    time_s : array_like
        Drive time of each edge, shape ``(K,)`` [s].
    charger_power_w : mapping of str to float
        Constant charging power at charger nodes [W].
    capacity_wh : float
        Battery capacity ``C`` [Wh].
    soc_initial, soc_min, soc_max : float
        Initial SoC, reserve and charging limit, fractions of ``C`` [-].
    objective : {"time", "energy"}
        Minimise charging time (drive time is fixed by the walk) or energy drawn.

    Returns
    -------
    ChargeSchedule
        Infeasibility is an answer (``feasible=False`` with a reason); a solver failure raises
        RuntimeError.
    """
    walk = [str(n) for n in walk]
    e = np.asarray(energy_wh, dtype=float)
    t = np.asarray(time_s, dtype=float)
    K = len(walk) - 1
    if K < 0:
        raise ValueError("walk must contain at least one node")
    if e.shape != (K,) or t.shape != (K,):
        raise ValueError(f"energy_wh and time_s must have shape ({K},) for a walk of {K} edges")
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(t))):
        raise ValueError("energy_wh and time_s must be finite")
    if np.any(t < 0):
        raise ValueError("time_s must be non-negative")
    if objective not in ("time", "energy"):
        raise ValueError(f"objective must be 'time' or 'energy', got {objective!r}")
    for node, p in charger_power_w.items():
        if not (np.isfinite(p) and p > 0):
            raise ValueError(f"charger_power_w[{node!r}] must be positive, got {p!r}")
    C, s0, smin, cap = _battery_wh(capacity_wh, soc_initial, soc_min, soc_max)
    tol = _REL_TOL * C
    # an arrival this far under the reserve is round-off, not a crossing [Wh]
    floor = smin - (1e-12 * C + 1e-9)
    drive = float(t.sum())

    def result(q_full, status, reason=None, lp_value=None):
        arr, dep, got = replay_walk(e, q_full, s0, cap)
        ok = bool(np.all(arr >= floor))  # the reserve is never crossed beyond round-off
        ctime = float(sum(3600.0 * got[i] / charger_power_w[walk[i]] for i in np.nonzero(got)[0]))
        stops = [
            dict(
                node=walk[i],
                index=int(i),
                energy_wh=float(got[i]),
                duration_s=3600.0 * float(got[i]) / charger_power_w[walk[i]],
                soc_arrival=float(arr[i] / C),
                soc_departure=float(dep[i] / C),
            )
            for i in np.nonzero(got)[0]
        ]
        return ChargeSchedule(
            feasible=ok and reason is None,
            charge_wh=got,
            soc_arrival_wh=arr,
            soc_departure_wh=dep,
            drive_time_s=drive,
            charge_time_s=ctime,
            total_time_s=drive + ctime,
            energy_wh=float(s0 - dep[-1] + got.sum()),
            status=status,
            reason=reason if reason is not None else (None if ok else "reserve violated"),
            stops=stops,
            lp_value=lp_value,
        )

    zero = np.zeros(K + 1)
    if s0 < smin - tol:
        return result(zero, "infeasible", reason="initial state of charge is below the reserve")
    arr, _, _ = replay_walk(e, zero, s0, cap)
    if np.all(arr >= floor):
        # Feasible without charging: no charge lowers the time, and a charge q raises the final
        # SoC by at most q (the dynamics are 1-Lipschitz), so none lowers the energy drawn.
        return result(zero, "no charging needed")
    visits = tuple(i for i in range(K) if walk[i] in charger_power_w)
    if K == 0 or not visits:
        return result(zero, "infeasible", reason="reserve violated and no charger on the walk")
    with _SOLVE_LOCK:
        prob, tie, q, par = _walk_problem(K, visits, objective)
        par["E"].value = e
        par["s0"].value = s0
        par["smin"].value = smin
        par["cap"].value = cap
        par["cap0"].value = max(cap - s0, 0.0)
        par["w"].value = np.array([3600.0 / charger_power_w[walk[i]] for i in visits])
        status = _solve(prob, "charge_schedule")
        if status in _INFEASIBLE:
            return result(zero, status, reason="no charging keeps the battery above its reserve")
        lp_value = float(prob.value) if objective == "time" else s0 + float(prob.value)
        if tie is not None:
            par["ebound"].value = float(prob.value) + 1e-6 * max(1.0, abs(prob.value)) + tol
            status = _solve(tie, "charge_schedule (time tie-break)")
            if status in _INFEASIBLE:
                raise RuntimeError("charge_schedule: the time tie-break lost the energy optimum")
        qv = np.maximum(np.asarray(q.value, dtype=float)[: len(visits)], 0.0)
    q_full = np.zeros(K + 1)
    for j, i in enumerate(visits):
        q_full[i] = qv[j] if qv[j] > tol else 0.0
    res = result(q_full, status, lp_value=lp_value)
    for _ in range(2 * len(visits) + 2):
        if res.feasible:
            break
        # Round-off put an arrival a hair under the reserve: add the shortfall (and a
        # margin of 1e-10 C against round-off) at the last charger before the first
        # violation that is not already full (exactness argument above: more SoC never
        # hurts), until none is under it.
        arr, dep = res.soc_arrival_wh, res.soc_departure_wh
        bad = int(np.nonzero(arr < floor)[0][0])
        room = [i for i in visits if i < bad and dep[i] < cap]
        if not room:
            break
        q_full[room[-1]] += (smin - arr[bad]) + 1e-10 * C
        res = result(q_full, status, lp_value=lp_value)
    return res


# --------------------------------------------------------------------------------------------
# Charging time with a power curve (exact integral)
# --------------------------------------------------------------------------------------------


def curve_charge_time_s(curve, capacity_wh, soc_from, soc_to):
    """Time to charge from ``soc_from`` to ``soc_to`` with a piecewise-linear power curve.

    ``t = 3600 * C * integral_{soc_from}^{soc_to} dsoc / P(soc)``; on a linear piece
    ``P = p0 + k (x - x0)`` the integral is ``(C/k) ln(P(x_b)/P(x_a))`` (``C dx/p0`` when
    ``k = 0``). Outside the curve's SoC range the end powers hold.

    Parameters
    ----------
    curve : sequence of (soc, power_w)
        Breakpoints, SoC increasing [-], power [W].
    capacity_wh : float
        Battery capacity [Wh].
    soc_from, soc_to : float
        Start and end SoC, fractions [-].

    Returns
    -------
    float
        Charging time [s].
    """
    if soc_to <= soc_from:
        return 0.0
    xs = np.array([p[0] for p in curve], dtype=float)
    ps = np.array([p[1] for p in curve], dtype=float)
    pts = np.concatenate(([soc_from], xs[(xs > soc_from) & (xs < soc_to)], [soc_to]))
    total = 0.0
    for xa, xb in zip(pts[:-1], pts[1:], strict=True):
        pa, pb = np.interp(xa, xs, ps), np.interp(xb, xs, ps)
        if abs(pb - pa) <= 1e-12 * max(pa, pb):
            total += (xb - xa) / pa
        else:
            k = (pb - pa) / (xb - xa)
            total += math.log(pb / pa) / k
    return 3600.0 * capacity_wh * total


# --------------------------------------------------------------------------------------------
# (b) Min-cost flow over the SoC-expanded network
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FlowResult:
    """Optimum of the SoC-expanded min-cost-flow LP.

    Attributes
    ----------
    feasible : bool
        Whether the destination is reachable in the expanded network.
    cost : float or None
        Optimal total time [s] (objective ``time``) or energy drawn [Wh] (``energy``).
    path : list of str
        Node ids of the route read off the optimal flow.
    level_step_wh : float
        SoC grid step ``Delta = (soc_max - soc_min) C / n_levels`` [Wh].
    status : str
        Solver status.
    n_states, n_arcs : int
        Size of the expanded network.
    arcs : tuple
        ``(tails, heads, costs, source_state, sink_state)`` of the expanded network.
    flow : numpy.ndarray or None
        Optimal arc flows (integral up to solver tolerance, by total unimodularity).
    """

    feasible: bool
    cost: float | None
    path: list
    level_step_wh: float
    status: str
    n_states: int
    n_arcs: int
    arcs: tuple | None = field(default=None, repr=False)
    flow: np.ndarray | None = field(default=None, repr=False)

    def gap_bound(self, n_edges: int, n_stops: int, min_power_w: float | None, objective: str):
        """Upper bound on ``cost - OPT`` for an optimal walk with slack (see :func:`flow_lp`).

        Parameters
        ----------
        n_edges, n_stops : int
            Edges and charging stops of the exact optimal walk.
        min_power_w : float or None
            Lowest charging power of any charger [W] (None: no chargers).
        objective : {"time", "energy"}

        Returns
        -------
        float
            ``(K + S) Delta 3600 / P_min`` [s] (time) or ``(2K + S) Delta`` [Wh] (energy).
        """
        d = self.level_step_wh
        if objective == "time":
            if n_stops == 0 and n_edges == 0:
                return 0.0
            if min_power_w is None:
                return 0.0 if n_stops == 0 else math.inf
            return (n_edges + n_stops) * d * 3600.0 / min_power_w
        return (2 * n_edges + n_stops) * d


def flow_lp(
    node_ids: Sequence[str],
    edges: Sequence[tuple],
    chargers: Mapping[str, object],
    *,
    capacity_wh: float,
    soc_initial: float,
    soc_min: float = 0.0,
    soc_max: float = 1.0,
    origin: str,
    destination: str,
    objective: str = "time",
    n_levels: int = 50,
) -> FlowResult:
    """Min-cost-flow LP over the SoC-expanded network (an independent verifier).

    States are ``(node, level)`` with levels ``L_j = soc_min*C + j*Delta``, ``j = 0..n``,
    ``Delta = (soc_max - soc_min) C / n``, plus the exact initial state ``(origin, s_0)``.
    Arcs:

    * drive ``(u, j) -> (v, floor((min(L_j - e, cap) - soc_min*C)/Delta))`` when
      ``min(L_j - e, cap) >= soc_min*C``; rounding *down* is conservative, since the vehicle's
      true SoC stays at or above the level it is booked at (the dynamics are monotone), so
      every expanded path is a truly feasible walk and schedule. Cost: drive time, or the
      level drop ``L_j - L_j'`` (their sum along a path is ``s_0 - s_end + charged``);
    * charge ``(c, j) -> (c, j+1)`` at chargers, cost ``3600 Delta / P`` (constant power) or the
      exact integral of ``dE / P(soc)`` over the step (curve); energy cost 0;
    * from every destination state to a sink, cost 0.

    One unit of flow from ``(origin, s_0)`` to the sink; the node-arc incidence matrix is
    totally unimodular, so the LP optimum is attained at an integral flow and equals the
    shortest path in the expanded graph. Every cycle has non-negative cost (a cycle returns to
    its level, so its level drops sum to the energy charged on it), so the LP is bounded.

    **Discretisation gap.** Conservative rounding gives ``cost >= OPT`` (exact optimum). If an
    exact optimal walk with ``K`` edges and ``S`` charging stops keeps every arrival at least
    ``K*Delta`` above the reserve, replaying it on the grid (charging to the level at or above
    each true departure) is an expanded path, so ``cost - OPT <= (K + S) Delta 3600 / P_min``
    for time and ``(2K + S) Delta`` for energy (:meth:`FlowResult.gap_bound`). Without that
    slack the grid may need a different walk or find none: the gap is then not bounded by a
    grid term, only ``cost >= OPT`` holds.

    Parameters
    ----------
    node_ids : sequence of str
        Node ids.
    edges : sequence of (source, target, energy_wh, time_s)
        Directed edges with battery energy [Wh] and drive time [s].
    chargers : mapping of str to float or sequence of (soc, power_w)
        Constant power [W] or a piecewise-linear power curve per charger node.
    capacity_wh, soc_initial, soc_min, soc_max : float
        Battery (capacity [Wh], fractions [-]).
    origin, destination : str
        Node ids.
    objective : {"time", "energy"}
    n_levels : int
        Number of SoC grid steps ``n``.

    Returns
    -------
    FlowResult
    """
    if objective not in ("time", "energy"):
        raise ValueError(f"objective must be 'time' or 'energy', got {objective!r}")
    if isinstance(n_levels, bool) or not isinstance(n_levels, (int, np.integer)) or n_levels < 1:
        raise ValueError(f"n_levels must be a positive integer, got {n_levels!r}")
    nodes = [str(n) for n in node_ids]
    index = {n: i for i, n in enumerate(nodes)}
    for name, n in (("origin", origin), ("destination", destination)):
        if n not in index:
            raise ValueError(f"{name} {n!r} is not a node")
    C, s0, smin, cap = _battery_wh(capacity_wh, soc_initial, soc_min, soc_max)
    n = int(n_levels)
    delta = (cap - smin) / n
    levels = smin + delta * np.arange(n + 1)
    if delta == 0:
        levels = levels[:1]
        n = 0
    nl = n + 1
    N = len(nodes)
    init = N * nl  # the exact initial state
    sink = init + 1
    n_states = sink + 1

    def sid(node_i, j):
        return node_i * nl + j

    def floor_level(s):
        if s < smin - _REL_TOL * C:
            return None
        if delta == 0:
            return 0
        return int(min(n, max(0, math.floor((s - smin) / delta + 1e-9))))

    tails, heads, costs = [], [], []

    def arc(a, b, c):
        tails.append(a)
        heads.append(b)
        costs.append(c)

    def charge_step_time(spec, lo, hi):
        if isinstance(spec, (int, float, np.floating)):
            return 3600.0 * (hi - lo) / float(spec)
        return curve_charge_time_s(spec, C, lo / C, hi / C)

    out_edges = {}
    for k, (u, v, e, t) in enumerate(edges):
        u, v = str(u), str(v)
        if u not in index or v not in index:
            raise ValueError(f"edges[{k}] names an unknown node ({u!r} -> {v!r})")
        out_edges.setdefault(u, []).append((v, float(e), float(t)))

    def drive_arcs(tail_state, s, u):
        for v, e, t in out_edges.get(u, []):
            j2 = floor_level(min(s - e, cap))
            if j2 is None:
                continue
            cost = t if objective == "time" else s - levels[j2]
            arc(tail_state, sid(index[v], j2), cost)

    for u in nodes:
        ui = index[u]
        for j in range(nl):
            drive_arcs(sid(ui, j), levels[j], u)
        if u in chargers:
            for j in range(nl - 1):
                c = (
                    charge_step_time(chargers[u], levels[j], levels[j + 1])
                    if objective == "time"
                    else 0.0
                )
                arc(sid(ui, j), sid(ui, j + 1), c)
    # initial state: drive, or (at a charger) charge up to the first level at or above s0
    feasible_start = s0 >= smin - _REL_TOL * C
    if feasible_start:
        drive_arcs(init, s0, origin)
        if origin in chargers and s0 < cap and delta > 0:
            j = min(n, math.ceil((s0 - smin) / delta - 1e-9))
            c = charge_step_time(chargers[origin], s0, levels[j]) if objective == "time" else 0.0
            arc(init, sid(index[origin], j), c)
        if origin == destination:
            arc(init, sink, 0.0)
    di = index[destination]
    for j in range(nl):
        arc(sid(di, j), sink, 0.0)
    m = len(tails)
    arcs = (np.asarray(tails), np.asarray(heads), np.asarray(costs), init, sink)
    if not feasible_start or m == 0:
        return FlowResult(False, None, [], delta, "infeasible", n_states, m, arcs)
    cols = np.arange(m)
    A = sp.csr_matrix(
        (
            np.concatenate([-np.ones(m), np.ones(m)]),
            (np.concatenate([tails, heads]), np.concatenate([cols, cols])),
        ),
        shape=(n_states, m),
    )
    b = np.zeros(n_states)
    b[init] = -1.0
    b[sink] = 1.0
    x = cp.Variable(m, nonneg=True)
    prob = cp.Problem(cp.Minimize(np.asarray(costs) @ x), [A @ x == b, x <= 1])
    status = _solve(prob, "flow_lp")
    if status in _INFEASIBLE:
        return FlowResult(False, None, [], delta, status, n_states, m, arcs)
    flow = np.asarray(x.value)
    # read the path off the flow: from the initial state follow the largest outgoing flow
    out = {}
    for k in np.nonzero(flow > 1e-6)[0]:
        out.setdefault(tails[k], []).append((flow[k], heads[k]))
    path = [origin]
    state, seen = init, set()
    while state != sink and state in out and state not in seen:
        seen.add(state)
        state = max(out[state])[1]
        if state < init and nodes[state // nl] != path[-1]:  # a drive arc (charging stays put)
            path.append(nodes[state // nl])
    return FlowResult(True, float(prob.value), path, delta, status, n_states, m, arcs, flow)


# --------------------------------------------------------------------------------------------
# (c) Eco-speed
# --------------------------------------------------------------------------------------------


def edge_energy_per_m_wh(speed_mps, kt_n, *, Km, Kv, regen_efficiency, auxiliary_power_w):
    """Battery energy per metre at constant speed [Wh/m].

    ``e(v) = (r P + (1 - r) max(P, 0) + P_aux) / v / 3600`` with
    ``P = Km (Kv v^2 + Kt)^2 + (Kv v^2 + Kt) v`` (Eq. 3.2 of the thesis; Kt includes grade and
    payload).

    Parameters
    ----------
    speed_mps : array_like
        Speed [m/s], positive.
    kt_n : array_like
        Edge force term ``Kt_edge`` [N].
    Km, Kv : float
        Tractive coefficients [W/N^2], [N s^2/m^2].
    regen_efficiency : float
        Share of negative power recovered [-].
    auxiliary_power_w : float
        Auxiliary load [W].

    Returns
    -------
    numpy.ndarray
        Energy per metre [Wh/m].
    """
    v = np.asarray(speed_mps, dtype=float)
    kt = np.asarray(kt_n, dtype=float)
    f = Kv * v * v + kt
    p = Km * f * f + f * v
    pb = np.where(p < 0, regen_efficiency * p, p) + auxiliary_power_w
    return pb / v / 3600.0


@dataclass(frozen=True)
class EcoSpeedResult:
    """Eco-speed on a route.

    Attributes
    ----------
    feasible : bool
        Whether the deadline can be met within the speed bounds.
    speed_mps : numpy.ndarray or None
        Optimal speed per edge [m/s].
    energy_wh, time_s : float or None
        Energy and drive time at the optimal speeds [Wh], [s].
    baseline_energy_wh, baseline_time_s : float
        Energy and time at the baseline speeds [Wh], [s].
    energy_saved_wh : float or None
        ``baseline_energy_wh - energy_wh`` [Wh].
    status : str
    reason : str or None
    """

    feasible: bool
    speed_mps: np.ndarray | None
    energy_wh: float | None
    time_s: float | None
    baseline_energy_wh: float
    baseline_time_s: float
    energy_saved_wh: float | None
    status: str
    reason: str | None = None


def eco_speed(
    length_m,
    kt_n,
    *,
    Km: float,
    Kv: float,
    regen_efficiency: float = 0.0,
    auxiliary_power_w: float = 0.0,
    speed_min_mps,
    speed_max_mps,
    deadline_s: float,
    baseline_speed_mps,
) -> EcoSpeedResult:
    """Per-edge speeds that minimise battery energy under an arrival deadline.

    minimise  sum_i L_i e_i(v_i)   s.t.  sum_i L_i / v_i <= T,  vmin_i <= v_i <= vmax_i,

    with the energy per metre (``P/v``, divided by 3600 for Wh)

        P/v = Km Kv^2 v^3 + Kv v^2 + 2 Km Kv Kt v + Kt + Km Kt^2 / v,
        e(v) = r (P/v) + (1 - r) max(P/v, 0) + P_aux / v.

    **Convexity.** For ``v > 0``: ``v^3``, ``v^2`` and ``1/v`` are convex and their
    coefficients ``Km Kv^2``, ``Kv``, ``Km Kt^2`` are non-negative; ``2 Km Kv Kt v + Kt`` is
    affine whatever the sign of ``Kt``. So ``P/v`` is convex, ``max(P/v, 0)`` is convex (max of
    convex functions), and with ``0 <= r <= 1`` and ``P_aux >= 0`` the sum
    ``r (P/v) + (1 - r) max(P/v, 0) + P_aux/v`` is a non-negative combination of convex
    functions. (``max(P, 0)/v = max(P/v, 0)`` because ``v > 0``.) The deadline
    ``sum L_i / v_i`` is convex, so the program is convex and DCP: it is written with
    ``power(v, 3)``, ``square``, ``inv_pos`` and ``maximum``; the deadline is a
    ``cp.Parameter`` so a deadline sweep re-solves one compiled problem.

    Parameters
    ----------
    length_m : array_like
        Edge lengths, shape ``(K,)`` [m].
    kt_n : array_like
        Edge force term ``Kt_edge`` (terrain, payload and grade) [N].
    Km, Kv : float
        Tractive coefficients [W/N^2], [N s^2/m^2].
    regen_efficiency, auxiliary_power_w : float
        Share of negative power recovered [-]; auxiliary load [W].
    speed_min_mps, speed_max_mps : array_like or float
        Speed bounds per edge [m/s], ``0 < min <= max``.
    deadline_s : float
        Largest admissible drive time [s].
    baseline_speed_mps : array_like or float
        Speeds to compare with (the network's edge speeds) [m/s].

    Returns
    -------
    EcoSpeedResult
        An unreachable deadline is an answer (``feasible=False`` with the least drive time in
        the reason).
    """
    L = np.atleast_1d(np.asarray(length_m, dtype=float))
    K = L.shape[0]
    kt = np.broadcast_to(np.asarray(kt_n, dtype=float), (K,)).astype(float)
    vmin = np.broadcast_to(np.asarray(speed_min_mps, dtype=float), (K,)).astype(float)
    vmax = np.broadcast_to(np.asarray(speed_max_mps, dtype=float), (K,)).astype(float)
    vb = np.broadcast_to(np.asarray(baseline_speed_mps, dtype=float), (K,)).astype(float)
    if K == 0:
        raise ValueError("length_m must name at least one edge")
    for name, arr in (("length_m", L), ("kt_n", kt), ("speed_min_mps", vmin)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
    if np.any(L <= 0):
        raise ValueError("length_m must be positive")
    if np.any(vmin <= 0) or np.any(~np.isfinite(vmax)) or np.any(vmax < vmin):
        raise ValueError("speed bounds must satisfy 0 < speed_min_mps <= speed_max_mps < inf")
    if np.any(~np.isfinite(vb)) or np.any(vb <= 0):
        raise ValueError("baseline_speed_mps must be positive and finite")
    if not (np.isfinite(deadline_s) and deadline_s > 0):
        raise ValueError(f"deadline_s must be positive and finite, got {deadline_s!r}")
    if not (0 <= regen_efficiency <= 1):
        raise ValueError(f"regen_efficiency must lie in [0, 1], got {regen_efficiency!r}")
    if Km < 0 or Kv < 0 or auxiliary_power_w < 0:
        raise ValueError("Km, Kv and auxiliary_power_w must be non-negative")
    kw = dict(Km=Km, Kv=Kv, regen_efficiency=regen_efficiency, auxiliary_power_w=auxiliary_power_w)
    base_e = float(np.sum(L * edge_energy_per_m_wh(vb, kt, **kw)))
    base_t = float(np.sum(L / vb))
    t_min = float(np.sum(L / vmax))
    if t_min > deadline_s * (1 + 1e-12):
        return EcoSpeedResult(
            False, None, None, None, base_e, base_t, None, "infeasible",
            reason=f"deadline {deadline_s:.6g} s is shorter than the least drive time "
            f"{t_min:.6g} s at the upper speed bounds",
        )  # fmt: skip
    with _SOLVE_LOCK:
        prob, v, T = _eco_problem(
            tuple(L),
            tuple(kt),
            tuple(vmin),
            tuple(vmax),
            Km,
            Kv,
            regen_efficiency,
            auxiliary_power_w,
        )
        T.value = float(deadline_s)
        status = _solve(prob, "eco_speed")
        if status in _INFEASIBLE:
            return EcoSpeedResult(
                False, None, None, None, base_e, base_t, None, status,
                reason="the solver found no speeds within the bounds that meet the deadline",
            )  # fmt: skip
        speeds = np.clip(np.asarray(v.value, dtype=float), vmin, vmax)
    # The interior-point solution meets the deadline to solver tolerance (~1e-5 relative);
    # speed up the edges below their bound until it holds exactly.
    for _ in range(20):
        excess = float(np.sum(L / speeds)) / deadline_s
        if excess <= 1.0:
            break
        free = speeds < vmax
        speeds = np.where(free, np.minimum(speeds * excess * (1 + 1e-12), vmax), speeds)
    energy = float(np.sum(L * edge_energy_per_m_wh(speeds, kt, **kw)))
    return EcoSpeedResult(
        True, speeds, energy, float(np.sum(L / speeds)), base_e, base_t, base_e - energy, status
    )


@lru_cache(maxsize=32)
def _eco_problem(L, kt, vmin, vmax, Km, Kv, r, aux):
    L = np.asarray(L)
    kt = np.asarray(kt)
    v = cp.Variable(len(L), name="speed_mps")
    T = cp.Parameter(nonneg=True, name="deadline_s")
    # energy per metre [J/m]: P/v
    p_over_v = (
        Km * Kv**2 * cp.power(v, 3)
        + Kv * cp.square(v)
        + cp.multiply(2 * Km * Kv * kt, v)
        + kt
        + cp.multiply(Km * kt**2, cp.inv_pos(v))
    )
    per_m = r * p_over_v + (1 - r) * cp.maximum(p_over_v, 0) + aux * cp.inv_pos(v)
    objective = cp.Minimize(L @ per_m / 3600.0)
    cons = [v >= np.asarray(vmin), v <= np.asarray(vmax), L @ cp.inv_pos(v) <= T]
    return cp.Problem(objective, cons), v, T


def edge_force_n(length_m, dz_m, kt_terrain_n, *, mass_kg, payload_kg, drivetrain_efficiency):
    """Edge force term of the planner's edge energy (``planner/energy.py``) [N].

    ``Kt_edge = Kt[terrain] (m / mass_kg) cos(theta) + m g sin(theta) / eta``,
    ``sin(theta) = dz / length_m``, ``m = mass_kg + payload_kg``, ``g = 9.80665``.

    Parameters
    ----------
    length_m, dz_m : array_like
        Edge length and elevation change [m].
    kt_terrain_n : array_like
        Flat-ground ``Kt`` of each edge's terrain [N].
    mass_kg, payload_kg : float
        Vehicle mass and payload [kg].
    drivetrain_efficiency : float
        ``eta`` [-].

    Returns
    -------
    numpy.ndarray
        ``Kt_edge`` [N].
    """
    from energy_model.tractive import GRAVITY_MPS2

    L = np.asarray(length_m, dtype=float)
    sin_t = np.asarray(dz_m, dtype=float) / L
    cos_t = np.sqrt(np.clip(1.0 - sin_t * sin_t, 0.0, 1.0))
    m = mass_kg + payload_kg
    return (
        np.asarray(kt_terrain_n, dtype=float) * (m / mass_kg) * cos_t
        + m * GRAVITY_MPS2 * sin_t / drivetrain_efficiency
    )


def eco_speed_route(
    network,
    vehicle,
    path: Sequence[str],
    *,
    deadline_s: float,
    payload_kg: float = 0.0,
    speed_min_mps=1.0,
    speed_max_mps=None,
) -> EcoSpeedResult:
    """Eco-speed on a route of a network (see :func:`eco_speed`).

    Parameters
    ----------
    network : planner.network.Network or anything ``load_network`` accepts
        The network.
    vehicle : dict or planner.models.Vehicle
        Vehicle in the planner's JSON form.
    path : sequence of str
        Node ids of the route (at least two).
    deadline_s : float
        Largest admissible drive time [s].
    payload_kg : float
        Payload [kg].
    speed_min_mps : float or array_like
        Lower speed bound per edge [m/s].
    speed_max_mps : float or array_like, optional
        Upper bound per edge [m/s]; by default each edge's own speed (its speed limit), or
        the vehicle's cruise speed where the edge has none.

    Returns
    -------
    EcoSpeedResult
        The baseline is the network's edge speeds (the planner's drive time and energy).
    """
    from .errors import NetworkFormatError, UnknownTerrain
    from .models import Vehicle
    from .network import load_network

    net = load_network(network)
    veh = vehicle if isinstance(vehicle, Vehicle) else Vehicle.model_validate(vehicle)
    path = [str(p) for p in path]
    if len(path) < 2:
        raise ValueError("path must name at least two nodes")
    for i, node in enumerate(path):
        net.index_of(node, f"path[{i}]")
    ks = []
    for i, (u, v) in enumerate(zip(path[:-1], path[1:], strict=True)):
        k = net.edge_index.get((u, v))
        if k is None:
            raise NetworkFormatError(f"path[{i}:{i + 2}]: no edge {u!r} -> {v!r}", field="path")
        ks.append(k)
    ks = np.asarray(ks)
    terr = [net.terrain_names[c] for c in np.asarray(net.terrain_code)[ks]]
    for name in terr:
        if name not in veh.Kt:
            raise UnknownTerrain(name, field="vehicle.Kt", known=veh.Kt)
    base = np.asarray(net.speed_mps, dtype=float)[ks]
    if np.any(np.isnan(base)):
        if veh.cruise_speed_mps is None:
            raise NetworkFormatError(
                "vehicle.cruise_speed_mps: needed for edges without speed_mps",
                field="vehicle.cruise_speed_mps",
            )
        base = np.where(np.isnan(base), veh.cruise_speed_mps, base)
    kt = edge_force_n(
        np.asarray(net.length_m)[ks],
        np.asarray(net.dz_m)[ks],
        [veh.Kt[t] for t in terr],
        mass_kg=veh.mass_kg,
        payload_kg=float(payload_kg),
        drivetrain_efficiency=veh.drivetrain_efficiency,
    )
    return eco_speed(
        np.asarray(net.length_m)[ks],
        kt,
        Km=veh.Km,
        Kv=veh.Kv,
        regen_efficiency=veh.regen_efficiency,
        auxiliary_power_w=veh.auxiliary_power_w,
        speed_min_mps=speed_min_mps,
        speed_max_mps=base if speed_max_mps is None else speed_max_mps,
        deadline_s=deadline_s,
        baseline_speed_mps=base,
    )
