"""Independent reference for the planner: edge costs from the planner's semantics, brute force
over walks, and a recomputation of an answer's figures.

Nothing here uses the planner's energy or search code; only the pydantic request models parse
the input. Edge energy follows the formula of the module docstring of ``planner/energy.py``
literally (``P`` is Eq. 3.2 of the thesis):

    sin(theta) = dz / length_m,  m = mass_kg + payload_kg,
    Kt_edge = Kt[terrain] (m / mass_kg) cos(theta) + m g sin(theta) / drivetrain_efficiency,
    P = Km (Kv v^2 + Kt_edge)^2 + (Kv v^2 + Kt_edge) v,
    P_battery = (regen_efficiency P if P < 0 else P) + auxiliary_power_w,
    energy_wh = P_battery (length_m / v) / 3600.

The state-of-charge rules are those of the module docstring of ``planner/search.py``.

**Which walks the brute force enumerates, and why that suffices.** Every cycle of the network
has positive battery energy (gravity cancels around a cycle, ``r <= 1`` only shrinks negative
parts, and the rolling, drag and copper terms are positive for ``Kt >= 0``) and positive time.
Call a *charging event* a node visit where energy is added. Then (i) a piece of the walk between
consecutive charging events (or the start and end) that contains a cycle can be shortcut: the
cycle strictly lowers the SoC (``s -> min(s - e, cap)`` composed around a cycle of positive
energy maps ``s`` below ``s``) and the dynamics are monotone, so the shortened walk with the same
charges (cut at the cap) stays feasible, charges no more, ends with no less SoC and drives less
time; (ii) two consecutive charging events at the same charger merge into one (charge from the
first arrival straight to the second departure: less energy, and less time for a constant power
and for a non-increasing curve alike, since the merged SoC range lies inside the union);
(iii) the walk ends at its first arrival at the destination (the rest would be a cycle).
So some optimal walk is ``origin -> w_1 -> ... -> w_k -> destination`` with simple-path
pieces, the ``w`` chargers (not the destination), consecutive ones distinct. With at most one
usable charger this gives ``k <= 1``: the enumeration is complete. With two chargers the
alternation ``c1 c2 c1 ...`` is bounded by ``k_max`` (3 by default): the enumeration is complete
among walks with at most ``k_max`` charging events; the test reports any planner answer that
beats it (and verifies that answer independently).

Each candidate walk is finished exactly: without charging when it is feasible so; with a tiny LP
(``scipy.optimize.linprog``, HiGHS; the relaxation of ``min(., cap)`` is exact, see
``planner.convex.charge_schedule``) when its charger visits are at constant chargers; by the
lazy rule when every charger visit of the walk is at one and the same charger (constant or
curved): charge at each visit just enough to reach the next visit (or the end). Lazy is optimal
there: moving a small amount of charge from a visit's top SoC range to the next visit's bottom
(which lies lower, the piece between being a cycle) never lengthens the charging time for a
power non-increasing in SoC, and does not increase the energy drawn.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
from scipy.integrate import quad
from scipy.optimize import linprog

from planner.models import Battery, NetworkSpec, Vehicle

G = 9.80665  # [m/s^2], energy_model.tractive.GRAVITY_MPS2, written out


# --------------------------------------------------------------------------------------------
# Edge costs
# --------------------------------------------------------------------------------------------


def edge_energy_wh(length_m, dz_m, terrain_kt_n, v_mps, vehicle: Vehicle, payload_kg):
    """Battery energy of one edge, the formula of ``planner/energy.py`` written out [Wh]."""
    sin_t = dz_m / length_m
    cos_t = math.sqrt(max(0.0, 1.0 - sin_t * sin_t))
    m = vehicle.mass_kg + payload_kg
    kt = (
        terrain_kt_n * (m / vehicle.mass_kg) * cos_t + m * G * sin_t / vehicle.drivetrain_efficiency
    )
    f = vehicle.Kv * v_mps**2 + kt
    p = vehicle.Km * f**2 + f * v_mps
    if p < 0:
        p = vehicle.regen_efficiency * p
    p += vehicle.auxiliary_power_w
    return p * (length_m / v_mps) / 3600.0


@dataclass
class RefNetwork:
    """Edge table and chargers of a network for one vehicle and payload."""

    nodes: list
    edges: dict  # (u, v) -> (energy_wh, time_s)
    chargers: dict  # node -> float power_w, or list of (soc, power_w)
    graph: nx.DiGraph


def ref_network(network, vehicle, payload_kg=0.0) -> RefNetwork:
    """Edge energies and times of a network from that formula (local x_m/y_m nodes only)."""
    spec = network if isinstance(network, NetworkSpec) else NetworkSpec.model_validate(network)
    veh = vehicle if isinstance(vehicle, Vehicle) else Vehicle.model_validate(vehicle)
    z = {n.id: n.elevation_m for n in spec.nodes}
    edges = {}
    g = nx.DiGraph()
    g.add_nodes_from(z)
    for e in spec.edges:
        if e.length_m is None:
            raise ValueError("the reference needs length_m on every edge")
        v = e.speed_mps if e.speed_mps is not None else veh.cruise_speed_mps
        ewh = edge_energy_wh(e.length_m, z[e.target] - z[e.source], veh.Kt[e.terrain], v, veh,
                             payload_kg)  # fmt: skip
        edges[(e.source, e.target)] = (ewh, e.length_m / v)
        g.add_edge(e.source, e.target)
    chargers = {}
    for c in spec.chargers:
        chargers[c.node] = [tuple(p) for p in c.curve] if c.curve else float(c.power_w)
    return RefNetwork(list(z), edges, chargers, g)


def charge_time_s(spec, capacity_wh, a_wh, d_wh):
    """Charging time from ``a_wh`` to ``d_wh``: ``3600 * integral dE / P(E/C)`` [s].

    A curve is integrated numerically (scipy.integrate.quad, breakpoints given), independently
    of the closed form used in the library.
    """
    if d_wh <= a_wh:
        return 0.0
    if isinstance(spec, float):
        return 3600.0 * (d_wh - a_wh) / spec
    xs = [p[0] for p in spec]
    ps = [p[1] for p in spec]
    pts = [x * capacity_wh for x in xs if a_wh < x * capacity_wh < d_wh]
    val, _ = quad(
        lambda e: 1.0 / float(np.interp(e / capacity_wh, xs, ps)),
        a_wh,
        d_wh,
        points=pts or None,
        epsabs=1e-12,
        epsrel=1e-11,
        limit=200,
    )
    return 3600.0 * val


# --------------------------------------------------------------------------------------------
# Fixed walk
# --------------------------------------------------------------------------------------------


@dataclass
class WalkResult:
    feasible: bool
    walk: list
    charge_wh: np.ndarray | None = None
    arrival_wh: np.ndarray | None = None
    departure_wh: np.ndarray | None = None
    drive_time_s: float = math.inf
    charge_time_s: float = math.inf
    energy_wh: float = math.inf

    @property
    def total_time_s(self):
        return self.drive_time_s + self.charge_time_s

    def stops(self):
        return [int(i) for i in np.nonzero(self.charge_wh > 0)[0]] if self.feasible else []


def _replay(e, q, s0, cap):
    K = len(e)
    arr, dep, got = np.empty(K + 1), np.empty(K + 1), np.zeros(K + 1)
    s = s0
    for i in range(K + 1):
        arr[i] = s
        if q[i] > 0 and s < cap:
            d = min(s + q[i], cap)
            got[i], s = d - s, d
        dep[i] = s
        if i < K:
            s = min(s - e[i], cap)
    return arr, dep, got


def _finish(walk, e, t, q, net, C, s0, smin, cap, tol):
    arr, dep, got = _replay(e, q, s0, cap)
    if np.any(arr < smin - tol):
        return WalkResult(False, walk)
    ct = sum(charge_time_s(net.chargers[walk[i]], C, arr[i], dep[i]) for i in np.nonzero(got)[0])
    return WalkResult(
        True, walk, got, arr, dep, float(np.sum(t)), ct, float(s0 - dep[-1] + got.sum())
    )


def _lp(walk, e, t, visits, net, C, s0, smin, cap, objective, tol):
    """The fixed-walk LP with scipy/HiGHS. x = [q_visits (m), a_1..a_K]."""
    K, m = len(e), len(visits)
    nv = m + K
    rows, rhs = [], []
    col = {i: j for j, i in enumerate(visits)}
    for k in range(K):  # a_{k+1} - a_k - q_k <= -e_k
        r = np.zeros(nv)
        r[m + k] = 1.0
        const = -e[k]
        if k == 0:
            const += s0
        else:
            r[m + k - 1] = -1.0
        if k in col:
            r[col[k]] = -1.0
        rows.append(r)
        rhs.append(const)
    bounds = []
    for i in visits:  # q bounds / departure cap
        if i == 0:
            bounds.append((0.0, max(cap - s0, 0.0)))
        else:
            bounds.append((0.0, None))
            r = np.zeros(nv)
            r[col[i]] = 1.0
            r[m + i - 1] = 1.0
            rows.append(r)
            rhs.append(cap)
    bounds += [(smin, cap)] * K
    A, b = np.array(rows), np.array(rhs)
    w = np.zeros(nv)
    for i in visits:
        w[col[i]] = 3600.0 / net.chargers[walk[i]]
    if objective == "time":
        c = w
    else:
        c = np.zeros(nv)
        c[:m] = 1.0
        c[m + K - 1] = -1.0
    res = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
    if res.status == 2:
        return WalkResult(False, walk)
    if res.status != 0:
        raise RuntimeError(f"linprog failed: {res.message}")
    if objective == "energy" and m:
        res2 = linprog(
            w,
            A_ub=np.vstack([A, c]),
            b_ub=np.append(b, res.fun + 1e-9 * max(1.0, abs(res.fun)) + tol),
            bounds=bounds,
            method="highs",
        )
        if res2.status == 0:
            res = res2
    q = np.zeros(K + 1)
    for i in visits:
        q[i] = max(res.x[col[i]], 0.0)
    out = _finish(walk, e, t, q, net, C, s0, smin, cap, tol)
    if not out.feasible:  # HiGHS round-off: top up at the last charger before the violation
        arr, _, _ = _replay(e, q, s0, cap)
        bad = int(np.nonzero(arr < smin - tol)[0][0])
        q[max(i for i in visits if i < bad)] += smin - arr[bad] + tol
        out = _finish(walk, e, t, q, net, C, s0, smin, cap, tol)
    return out


def _lazy(walk, e, t, visits, net, C, s0, smin, cap, tol):
    """Charge at each visit just enough to reach the next visit or the end (one charger)."""
    K = len(e)
    need = np.full(K + 1, smin)  # SoC needed on leaving node i to reach the next visit
    r = smin
    vset = set(visits)
    for k in range(K, 0, -1):
        if k in vset or k == K:
            r = smin
        if r > cap + tol:
            return WalkResult(False, walk)
        r = max(smin, r + e[k - 1])
        need[k - 1] = r
    q = np.zeros(K + 1)
    s = s0
    for i in range(K + 1):
        if i in vset and s < need[i]:
            if need[i] > cap + tol:
                return WalkResult(False, walk)
            q[i] = need[i] - s
            s = need[i]
        if i < K:
            s = min(s - e[i], cap)
    return _finish(walk, e, t, q, net, C, s0, smin, cap, tol)


def evaluate_walk(walk, net: RefNetwork, battery: Battery, objective: str, method: str = "auto"):
    """Optimal charging along a fixed walk; ``method`` "auto", "lp" or "lazy"."""
    C = battery.capacity_wh
    s0, smin, cap = battery.soc_initial * C, battery.soc_min * C, battery.soc_max * C
    tol = 1e-9 * C
    e = np.array([net.edges[(a, b)][0] for a, b in itertools.pairwise(walk)])
    t = np.array([net.edges[(a, b)][1] for a, b in itertools.pairwise(walk)])
    K = len(e)
    if s0 < smin - tol:
        return WalkResult(False, walk)
    zero = np.zeros(K + 1)
    arr, _, _ = _replay(e, zero, s0, cap)
    if np.all(arr >= smin - tol):
        return _finish(walk, e, t, zero, net, C, s0, smin, cap, tol)
    visits = [i for i in range(K) if walk[i] in net.chargers]
    if not visits:
        return WalkResult(False, walk)
    curved = any(not isinstance(net.chargers[walk[i]], float) for i in visits)
    one = len({walk[i] for i in visits}) == 1
    if method == "lazy" or (method == "auto" and (curved or one)):
        if not one:
            raise NotImplementedError("lazy charging is exact for one charger only")
        return _lazy(walk, e, t, visits, net, C, s0, smin, cap, tol)
    if curved:
        raise NotImplementedError("the LP covers constant-power chargers only")
    return _lp(walk, e, t, visits, net, C, s0, smin, cap, objective, tol)


# --------------------------------------------------------------------------------------------
# Brute force over walks
# --------------------------------------------------------------------------------------------


@dataclass
class RefAnswer:
    feasible: bool
    unreachable: bool
    best: WalkResult | None = None
    n_walks: int = 0
    n_evaluated: int = 0
    complete: bool = True
    notes: list = field(default_factory=list)

    def cost(self, objective):
        if not self.feasible:
            return None
        return self.best.total_time_s if objective == "time" else self.best.energy_wh


def candidate_walks(net: RefNetwork, origin, destination, k_max=3, max_walks=4000):
    """The candidate walks of the module docstring (a set of node tuples), and the chargers."""
    g = net.graph
    chargers = [c for c in net.chargers if c != destination]
    g_nodest = g.subgraph([n for n in g if n != destination])
    cache = {}

    def pieces(a, b):
        if (a, b) not in cache:
            if a == b:
                cache[(a, b)] = [[a]]
            elif b == destination:
                sub = g.subgraph([n for n in g if n != destination or n == b])
                cache[(a, b)] = list(nx.all_simple_paths(sub, a, b))
            else:
                cache[(a, b)] = list(nx.all_simple_paths(g_nodest, a, b))
        return cache[(a, b)]

    k_cap = 1 if len(chargers) <= 1 else k_max
    seqs = [()]
    for k in range(1, k_cap + 1):
        for s in itertools.product(chargers, repeat=k):
            if all(x != y for x, y in itertools.pairwise(s)):
                seqs.append(s)
    n_total = 0
    plans = []
    for s in seqs:
        pts = (origin, *s, destination)
        parts = [pieces(a, b) for a, b in itertools.pairwise(pts)]
        count = math.prod(len(p) for p in parts)
        if count:
            plans.append(parts)
            n_total += count
    if n_total > max_walks:
        raise TooManyWalks(f"{n_total} candidate walks exceed max_walks={max_walks}")
    walks = set()
    for parts in plans:
        for combo in itertools.product(*parts):
            w = list(combo[0])
            for p in combo[1:]:
                w += p[1:]
            walks.add(tuple(w))

    return walks, chargers


def least_start_wh(net: RefNetwork, battery: Battery, origin, destination, k_max=3):
    """Least start SoC [Wh] with which some candidate walk is feasible (inf: none).

    Backwards along a walk: the arrival requirement at the destination is the reserve; an
    edge adds its energy (``min(s - e, cap) >= r`` needs ``s >= r + e`` and ``r <= cap``); at
    a charger the vehicle can fill to the cap, so the requirement drops to the reserve when
    the departure requirement is at most the cap.
    """
    C = battery.capacity_wh
    smin, cap = battery.soc_min * C, battery.soc_max * C
    tol = 1e-9 * C
    if origin == destination:
        return smin
    walks, _ = candidate_walks(net, origin, destination, k_max)
    best = math.inf
    for w in walks:
        r = smin
        for k in range(len(w) - 1, 0, -1):
            if r > cap + tol:
                r = math.inf
                break
            d = r + net.edges[(w[k - 1], w[k])][0]
            r = max(smin, d)
            if w[k - 1] in net.chargers and d <= cap + tol:
                r = smin
        best = min(best, r)
    return best


def brute_force(
    net: RefNetwork, battery: Battery, origin, destination, objective, k_max=3, max_walks=4000
):
    """Optimum over walks origin -> w_1..w_k -> destination (see module docstring)."""
    g = net.graph
    if not nx.has_path(g, origin, destination):
        return RefAnswer(False, True)
    if origin == destination:
        w = evaluate_walk([origin], net, battery, objective)
        return RefAnswer(w.feasible, False, w if w.feasible else None, 1, 1)
    walks, chargers = candidate_walks(net, origin, destination, k_max, max_walks)

    # lower bounds: drive time (time objective), sum of edge energies (energy objective)
    def lb(w):
        pairs = list(itertools.pairwise(w))
        if objective == "time":
            return sum(net.edges[p][1] for p in pairs)
        return sum(net.edges[p][0] for p in pairs)

    order = sorted(walks, key=lambda w: (lb(w), len(w)))
    best = None
    n_eval = 0
    for w in order:
        bound = lb(w)
        if best is not None:
            cur = best.total_time_s if objective == "time" else best.energy_wh
            if bound > cur + 1e-9 * max(1.0, abs(cur)):
                break
        if not walk_feasible(list(w), net, battery):
            continue
        r = evaluate_walk(list(w), net, battery, objective)
        n_eval += 1
        if not r.feasible:
            raise AssertionError(f"walk {w} is feasible when filling up but its optimum is not")
        if best is None or _better(r, best, objective, battery.capacity_wh):
            best = r
    ans = RefAnswer(best is not None, False, best, len(walks), n_eval)
    ans.complete = len(chargers) <= 1
    return ans


class TooManyWalks(RuntimeError):
    """The candidate set is too large for a quick brute force."""


def walk_feasible(walk, net: RefNetwork, battery: Battery) -> bool:
    """Exact feasibility of a walk: fill up to the cap at every charger visit.

    The dynamics are monotone in the SoC, so the walk is feasible iff this (the highest SoC
    profile any schedule can reach) keeps every arrival at or above the reserve.
    """
    C = battery.capacity_wh
    s, smin, cap = battery.soc_initial * C, battery.soc_min * C, battery.soc_max * C
    tol = 1e-9 * C
    if s < smin - tol:
        return False
    for a, b in itertools.pairwise(walk):
        if a in net.chargers and s < cap:
            s = cap
        s = min(s - net.edges[(a, b)][0], cap)
        if s < smin - tol:
            return False
    return True


def _better(r, best, objective, C):
    if objective == "time":
        return r.total_time_s < best.total_time_s - 1e-9 * max(1.0, best.total_time_s)
    tol = 1e-9 * max(C, 1.0)
    if r.energy_wh < best.energy_wh - tol:
        return True
    return abs(r.energy_wh - best.energy_wh) <= tol and r.total_time_s < best.total_time_s


# --------------------------------------------------------------------------------------------
# Recomputing an answer
# --------------------------------------------------------------------------------------------


def recompute_answer(answer: dict, net: RefNetwork, battery: Battery, origin, destination):
    """Replay an answer's path and stops exactly; return the recomputed figures.

    Raises AssertionError naming the first inconsistency (invalid walk, a stop not on the path,
    an SoC below the reserve or above the cap).
    """
    C = battery.capacity_wh
    s0, smin, cap = battery.soc_initial * C, battery.soc_min * C, battery.soc_max * C
    tol = 1e-6 * C
    path = list(answer["path"])
    assert path and path[0] == origin, f"path does not start at the origin: {path}"
    assert path[-1] == destination, f"path does not end at the destination: {path}"
    for a, b in itertools.pairwise(path):
        assert (a, b) in net.edges, f"path uses a missing edge {a!r} -> {b!r}"
    stops = list(answer.get("charging_stops") or [])
    s = s0
    si = 0
    drive = charge = charged = 0.0
    min_soc = s0
    arrivals = []
    for i, node in enumerate(path):
        if i > 0:
            ewh, t = net.edges[(path[i - 1], node)]
            s = min(s - ewh, cap)
            drive += t
            min_soc = min(min_soc, s)
            assert s >= smin - tol, f"SoC {s / C:.6f} below the reserve on arriving at {node!r}"
        arrivals.append(s)
        while si < len(stops) and stops[si]["node"] == node:
            st = stops[si]
            # a stop belongs to this visit when its arrival SoC matches; else a later visit
            if abs(st["soc_arrival"] * C - s) > tol and node in path[i + 1 :]:
                break
            assert node in net.chargers, f"charging stop at {node!r}, which has no charger"
            assert abs(st["soc_arrival"] * C - s) <= tol, (
                f"stop at {node!r}: stated soc_arrival {st['soc_arrival']} but replay gives {s / C}"
            )
            q = st["energy_wh"]
            assert q >= -tol and s + q <= max(cap, s) + tol, f"stop at {node!r} exceeds the cap"
            charge += charge_time_s(net.chargers[node], C, s, s + q)
            charged += q
            s += q
            assert abs(st["soc_departure"] * C - s) <= tol, f"stop at {node!r}: soc_departure off"
            si += 1
    assert si == len(stops), f"charging stops not matched to the path: {stops[si:]}"
    return dict(
        drive_time_s=drive,
        charge_time_s=charge,
        total_time_s=drive + charge,
        energy_wh=s0 - s + charged,
        soc_final=s / C,
        min_soc=min_soc / C,
    )


# --------------------------------------------------------------------------------------------
# Random small networks
# --------------------------------------------------------------------------------------------


def unit_vehicle(**fields) -> dict:
    """A vehicle whose energy is exactly 1 Wh per metre on terrain ``t`` (``Kt`` 3600 N, no
    speed or copper losses, ideal drivetrain) at 10 m/s, for hand-checked cases."""
    return {
        "Km": 0.0,
        "Kv": 0.0,
        "Kt": {"t": 3600.0},
        "mass_kg": 1000.0,
        "drivetrain_efficiency": 1.0,
        "cruise_speed_mps": 10.0,
        **fields,
    }


TERRAIN_KT = {"road": 300.0, "track": 520.0}


def random_query(
    rng: np.random.Generator,
    *,
    charger_counts=(0, 1, 1, 1, 2, 2),
    usable_range=(0.9, 2.5),
    p_curved=0.4,
    curve_any=False,
) -> dict:
    """A random small query: up to 8 nodes, hills, regeneration, chargers, tight batteries.

    ``charger_counts`` is drawn from for the number of chargers, ``usable_range`` scales the
    usable battery window to the least route energy, ``p_curved`` is the chance that a
    one-charger network's charger has a power curve (with ``curve_any``, the chance that
    every charger of the network has one).
    """
    n = int(rng.integers(2, 9))
    xy = rng.uniform(0, 2500.0, size=(n, 2))
    z = rng.uniform(0, 120.0, size=n) * (rng.random() < 0.8)
    nodes = [
        {"id": f"n{i}", "x_m": float(xy[i, 0]), "y_m": float(xy[i, 1]), "elevation_m": float(z[i])}
        for i in range(n)
    ]
    links = set()
    for i in range(1, n):  # a random spanning tree plus up to three extra links
        links.add((int(rng.integers(0, i)), i))
    for _ in range(int(rng.integers(0, 4))):
        i, j = sorted(int(x) for x in rng.choice(n, size=2, replace=False)) if n > 1 else (0, 0)
        if i != j:
            links.add((i, j))
    edges = []
    for i, j in sorted(links):
        d = float(np.hypot(*(xy[i] - xy[j])))
        length = max(d * rng.uniform(1.0, 1.3), abs(z[i] - z[j]) * 8.0, 50.0)
        terrain = "road" if rng.random() < 0.6 else "track"
        speed = float(rng.uniform(6.0, 18.0)) if rng.random() < 0.7 else None
        if rng.random() < 0.85:
            pairs = [(i, j), (j, i)]
        else:
            pairs = [(i, j)] if rng.random() < 0.5 else [(j, i)]
        for a, b in pairs:
            edge = {"source": f"n{a}", "target": f"n{b}", "length_m": length}
            edge["terrain"] = terrain
            if speed is not None:
                edge["speed_mps"] = speed
            edges.append(edge)
    n_ch = int(rng.choice(list(charger_counts))) if n > 1 else 0
    ch_nodes = rng.choice(n, size=min(n_ch, n), replace=False)
    curved = (n_ch == 1 or curve_any) and rng.random() < p_curved
    chargers = []
    for c in ch_nodes:
        p = float(rng.uniform(5e3, 60e3))
        ch = {"node": f"n{int(c)}", "power_w": p}
        if curved:
            knee = float(rng.uniform(0.4, 0.8))
            ch["curve"] = [[0.0, p], [knee, p], [min(1.0, knee + 0.15), 0.5 * p], [1.0, 0.2 * p]]
            if ch["curve"][2][0] >= 1.0:
                ch["curve"] = ch["curve"][:2] + [[1.0, 0.3 * p]]
        chargers.append(ch)
    mass = float(rng.uniform(1500, 6000))
    vehicle = {
        "Km": float(rng.uniform(0.0, 3e-4)),
        "Kv": float(rng.uniform(0.3, 1.2)),
        "Kt": {t: kt * mass / 2000.0 for t, kt in TERRAIN_KT.items()},
        "mass_kg": mass,
        "drivetrain_efficiency": float(rng.uniform(0.8, 0.95)),
        "regen_efficiency": float(rng.choice([0.0, rng.uniform(0.3, 0.9)])),
        "auxiliary_power_w": float(rng.uniform(0, 800)),
        "cruise_speed_mps": float(rng.uniform(8, 15)),
    }
    soc_min = float(rng.uniform(0.0, 0.2))
    soc_max = float(rng.uniform(max(soc_min + 0.3, 0.6), 1.0))
    o, d = rng.choice(n, size=2, replace=n < 2)
    query = {
        "network": {"nodes": nodes, "edges": edges, "chargers": chargers},
        "vehicle": vehicle,
        "origin": f"n{int(o)}",
        "destination": f"n{int(d)}",
        "objective": str(rng.choice(["time", "energy"])),
        "payload_kg": float(rng.choice([0.0, rng.uniform(0, 0.5 * mass)])),
    }
    # a tight battery: usable energy and initial charge of the order of the least route energy
    net = ref_network(query["network"], vehicle, query["payload_kg"])
    for (a, b), (ewh, _) in net.edges.items():
        net.graph.edges[a, b]["e"] = ewh
    try:
        need = nx.bellman_ford_path_length(net.graph, query["origin"], query["destination"], "e")
    except nx.NetworkXNoPath:
        need = 200.0
    need = max(need, 20.0)
    usable = float(rng.uniform(*usable_range)) * need
    capacity = usable / (soc_max - soc_min)
    # a start above soc_max is refused by the battery model: at most a full window
    soc_initial = min(soc_max, soc_min + float(rng.uniform(0.4, 1.4)) * need / capacity)
    query["battery"] = {
        "capacity_wh": capacity,
        "soc_initial": soc_initial,
        "soc_min": soc_min,
        "soc_max": soc_max,
    }
    return query
