"""Optimal battery-feasible routes with charging stops.

Semantics (also those of ``planner/convex.py`` and ``tests/planner/reference.py``; the edge
energies and times are those of ``planner/energy.py``, with the tractive power of Eq. 3.2 of
the thesis): SoC ``s`` in Wh, start ``soc_initial*C``; along an edge
``s' = min(s - energy_wh, soc_max*C)``; ``s >= soc_min*C`` at every node, the origin and the
arrival included; at a charger node any amount may be added up to ``soc_max*C``; a route is a
walk. ``time`` minimises drive plus charging time; ``energy`` minimises the energy drawn,
``s_start - s_end + charged``, ties broken by time.

Algorithm
---------
A best-first label-setting search over walks. A label at a node holds the time, the energy
drawn, the SoC and, for the last charger passed, a *deferred* charge: the departure SoC planned
there and the slack, the most that could still be added there without meeting the regeneration
cap on the way since. When an edge would take the SoC below the reserve, the missing amount is
charged retroactively at that charger (exactly, at its power or along its curve), so "charge just
enough" is decided by the road ahead, not guessed. At a charger node the label branches:

* constant powers, the new charger slower than the deferred one: keep deferring to the faster
  one (skip the new one), or fill the faster one up to its slack and defer to the new one (an
  exchange argument shows the optimum charges the slower of two consecutive stops only once the
  faster one is full);
* the new charger at least as fast: commit the old deferred charge as it is and defer to the new
  one (charge moved later to a faster charger never costs time);
* a curved charger on either side: all of the above plus fills of the deferred charger that
  bring the SoC to each level of a fixed grid of ``CURVE_SPLITS`` steps over the usable window
  (a finite set, so searches that revisit curved chargers terminate).

Labels are pruned by a dominance test that is valid for every continuation (a dominating label
can follow the dominated one's continuation, charging to the same departure SoCs, at no more time
and -- for the energy objective -- no more drawn energy, counting the cap losses its higher SoC
may cost). Keys are lower bounds: reverse Dijkstra on time (through some charger when a label
lacks energy beyond its deferred slack), the exact regeneration-aware energy to go (Dijkstra on
costs reduced by an elevation potential ``beta*z`` that makes every edge non-negative, or
queue-based Bellman-Ford when none exists), and the charge a label still lacks, at the fastest
charger's power. The search stops when no open label can beat the best complete route; a label
whose SoC already suffices for the best no-charge completion is completed at once. Before any
search, the fastest path (reverse A*) or the least-energy path is returned at once when the
battery carries it without charging: it then meets the lower bound, so it is optimal.

The compiled search (``planner/_kernels_search.py``, numba) and the Python reference
(``engine="python"``) implement the same algorithm and are tested equal; the layout of the
compiled label table is named in ``planner/label_table.py``.

Exactness
---------
SoC is never discretised: every number is exact floating-point arithmetic on the chosen walk,
re-simulated from the start after the search. With constant-power chargers the answer of this
search is the exact optimum. A least-time query on a network with a curved charger is answered
by charging function propagation instead (``planner/profile_search.py``): exact with any mix
of constant and curved chargers, no SoC grid and no gap bound, and its ``reason`` says so.
Only if that search met its label limit would the label search of this module answer, with curved
stops split on a grid of ``CURVE_SPLITS`` steps of the usable window (the time then within
``n_switch * (soc_max - soc_min) * C / CURVE_SPLITS * (3600/P_low - 3600/P_high)`` of the
optimum, ``n_switch`` the optimum's number of consecutive curved stop pairs), and its
``reason`` says that. The energy objective is exact with any chargers in its energy (charging
draws no energy). With curved chargers its tie-break on time is exact too: least energy, then
least time over every walk of that energy, by the same charging function propagation with the
energy drawn carried on each label (``ProfileSearch.run_energy``), and the ``reason`` says so.
Only if that search met its label limit would this module's label search answer; the charging
on its walk is then replaced by that walk's least-time charging
(``planner.profile_search.walk_charging``) when that draws no more energy, and the ``reason``
names the grid, because the choice between walks of equal energy compared grid splits.

Jobs
----
A query with ``via`` stops is one search over the layered network of ``planner/jobs.py``
(states ``(node, next via index)``), so paths and charging are chosen over the whole job; the
answer's ``legs`` split the replayed walk at the via stops.
"""

from __future__ import annotations

import bisect
import heapq
import math

import numpy as np
from pydantic import ValidationError

from ._kernels import (
    least_start_requirement,
    reverse_astar,
    reverse_dijkstra,
    reverse_dijkstra_multi,
    reverse_lex_dijkstra,
    reverse_lex_spfa,
    tree_requirements,
)
from ._kernels_search import label_search
from .energy import ChargeCurve, edge_energy_wh, edge_time_s
from .errors import NetworkFormatError, PlannerError, PlannerFault
from .jobs import layered_network
from .label_table import (
    COMPLETION_ENERGY_TREE,
    COMPLETION_LABEL,
    COMPLETION_NONE,
    COMPLETION_TIME_TREE,
    LABEL_CHARGER,
    LABEL_CHARGER_ARRIVAL,
    LABEL_CHARGER_DEPARTURE,
    LABEL_CHARGER_POS,
    LABEL_DRAWN,
    LABEL_EDGE,
    LABEL_NODE,
    LABEL_PARENT,
    LABEL_SOC,
    LABEL_STOP_HEAD,
    LABEL_TIME,
    STOP_DEPARTURE,
    STOP_PARENT,
    STOP_POS,
)
from .models import Answer, Battery, ChargingStop, Leg, Query
from .network import Network, load_network
from .profile_search import ProfileSearch, walk_charging

__all__ = ["plan", "CURVE_SPLITS", "simulate_walk"]

CURVE_SPLITS = 16
MAX_LABELS = 4_000_000
_INF = math.inf


def _parse_query(query, network) -> Query:
    if isinstance(query, Query):
        q = query
    else:
        if not isinstance(query, dict):
            raise NetworkFormatError(
                f"query: expected an object, got {type(query).__name__}", field="query"
            )
        data = query
        if network is not None and data.get("network") is not None:
            data = {k: v for k, v in data.items() if k != "network"}
        try:
            q = Query.model_validate(data)
        except ValidationError as err:
            first = err.errors()[0]
            loc = first.get("loc", ())
            field = ""
            for p in loc:
                field += f"[{p}]" if isinstance(p, int) else ("." if field else "") + str(p)
            n = len(err.errors())
            more = f" (and {n - 1} more)" if n > 1 else ""
            raise NetworkFormatError(
                f"{field or 'query'}: {first.get('msg')}{more}", field=field or None
            ) from None
    return q


def charger_table(net: Network, capacity_wh: float) -> list:
    """The charging curve of every node, None where there is no charger (cached per capacity).

    Parameters
    ----------
    net : Network
        The loaded network.
    capacity_wh : float
        Battery capacity [Wh] (curves are given against SoC fractions).

    Returns
    -------
    list of planner.energy.ChargeCurve or None
        In node order, as :func:`simulate_walk` takes them.
    """
    key = ("chargers", capacity_wh)
    cache = net.cache()
    table = cache.get(key)
    if table is None:
        table = [None] * net.n_nodes
        for c in net.chargers.values():
            table[net.node_index[c.node]] = ChargeCurve(c.power_w, c.curve, capacity_wh)
        cache[key] = table
    return table


def _charger_arrays(net: Network, chargers: list, capacity_wh: float):
    """Flat charger tables for the compiled search (cached per capacity)."""
    key = ("charger_arrays", capacity_wh)
    cache = net.cache()
    hit = cache.get(key)
    if hit is None:
        node_cid = np.full(net.n_nodes, -1, dtype=np.int64)
        const, pw, ptr, ss, pp, phi = [], [], [0], [], [], []
        for v, cc in enumerate(chargers):
            if cc is None:
                continue
            node_cid[v] = len(const)
            const.append(cc.constant)
            pw.append(cc.power_w)
            if not cc.constant:
                ss.extend(cc.breakpoints_wh)
                pp.extend(cc.breakpoint_power_w)
                phi.extend(cc.breakpoint_time_s)
            ptr.append(len(ss))
        hit = cache[key] = (
            node_cid,
            np.array(const, dtype=np.bool_),
            np.array(pw, dtype=float),
            np.array(ptr, dtype=np.int64),
            np.array(ss, dtype=float),
            np.array(pp, dtype=float),
            np.array(phi, dtype=float),
        )
    return hit


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _energy_potential(net: Network, e: np.ndarray):
    """A ``beta`` [Wh/m] with ``e - beta*dz >= 0`` on every edge, or None.

    ``beta*z`` is then a feasible potential for the energy costs: Dijkstra on the reduced
    costs gives the exact (regeneration-aware) energy distances."""
    key = ("energy_potential", id(e))
    cache = net.cache()
    hit = cache.get(key)
    if hit is not None and hit[0] is e:
        return hit[1]
    dz = net.dz_m
    flat = dz == 0
    beta = None
    if not np.any(e[flat] < 0):
        up, down = dz > 0, dz < 0
        hi = float(np.min(e[up] / dz[up])) if np.any(up) else np.inf
        lo = float(np.max(e[down] / dz[down])) if np.any(down) else -np.inf
        if lo <= hi:
            beta = (
                0.5 * (lo + hi)
                if np.isfinite(lo) and np.isfinite(hi)
                else (lo if np.isfinite(lo) else (hi if np.isfinite(hi) else 0.0))
            )
            beta = min(max(beta, lo), hi)
            if np.any(e - beta * dz < -1e-9 * (np.abs(e) + 1.0)):
                beta = None
    if len(cache) < 10_000:
        cache[key] = (e, beta)
    return beta


def _astar_scale(net: Network, tau: np.ndarray) -> float:
    """Largest ``c`` [s/m] with ``c * straight_line_m <= time_s`` on every edge: ``c`` times
    the straight-line distance is then a consistent lower bound on travel time."""
    key = ("astar_scale", id(tau))
    cache = net.cache()
    hit = cache.get(key)
    if hit is None or hit[0] is not tau:
        src, dst = net.edge_source, net.edge_target
        dist = np.hypot(net.x_m[dst] - net.x_m[src], net.y_m[dst] - net.y_m[src])
        pos = dist > 0
        scale = float(np.min(tau[pos] / dist[pos])) if np.any(pos) else 0.0
        hit = cache[key] = (tau, max(0.0, scale * (1.0 - 1e-12)))
    return hit[1]


def _reverse_time(net: Network, tau: np.ndarray, d: int):
    return reverse_dijkstra(net.in_indptr, net.in_edges, net.edge_source, tau, d, net.n_nodes)


def simulate_walk(net: Network, energy_wh, time_s, chargers, battery: Battery, edges, stops):
    """Re-simulate a walk exactly.

    Parameters
    ----------
    net : Network
    energy_wh, time_s : numpy.ndarray
        Per-edge energy [Wh] and time [s].
    chargers : list
        Per-node :class:`~planner.energy.ChargeCurve` or None.
    battery : Battery
    edges : sequence of int
        Edge indices of the walk.
    stops : dict of int -> float
        Walk position (0 = origin) -> departure SoC [Wh].

    Returns
    -------
    dict
        ``feasible``, ``min_margin_wh`` (least ``s - soc_min*C`` over the nodes), ``soc_wh``
        per node, ``stops`` (position, node, arrival, departure, duration), ``drive_time_s``,
        ``charge_time_s``, ``charged_wh``, ``energy_wh``, ``s_end``.
    """
    C = battery.capacity_wh
    cap = battery.soc_max * C
    smin = battery.soc_min * C
    s = battery.soc_initial * C
    socs = [s]
    margin = s - smin
    drive = 0.0
    charge_t = 0.0
    charged = 0.0
    out_stops = []
    nodes = [int(net.edge_source[edges[0]])] if len(edges) else []
    for i, k in enumerate(edges):
        node = int(net.edge_source[k])
        if i in stops:
            y = min(stops[i], cap)
            if y > s:
                cc = chargers[node]
                if cc is None:
                    raise PlannerFault(f"internal: charging at non-charger node {node}")
                dt = cc.time(s, y)
                out_stops.append((i, node, s, y, dt))
                charge_t += dt
                charged += y - s
                s = y
        s = min(s - float(energy_wh[k]), cap)
        drive += float(time_s[k])
        socs.append(s)
        margin = min(margin, s - smin)
        nodes.append(int(net.edge_target[k]))
    return {
        "feasible": margin >= 0.0,
        "min_margin_wh": margin,
        "soc_wh": socs,
        "nodes": nodes,
        "stops": out_stops,
        "drive_time_s": drive,
        "charge_time_s": charge_t,
        "charged_wh": charged,
        "energy_wh": battery.soc_initial * C - s + charged,
        "s_end": s,
        "edges": edges,
    }


class LabelSearch:
    """One query's label search (the algorithm of the module docstring).

    Built by :func:`plan`; :meth:`prepare` and :meth:`prepare_energy` compute the bounds,
    :meth:`run` searches (compiled or Python, after ``engine``) and :meth:`walk_of` reads the
    chosen walk back. Node and edge indices are the network's internal ones.

    Attributes
    ----------
    net : Network
    energy_wh, time_s : numpy.ndarray
        Per-edge energy [Wh] and drive time [s].
    chargers : list
        Per-node :class:`~planner.energy.ChargeCurve` or None.
    origin, destination : int
        Node indices of the query.
    energy_obj : bool
        The objective is energy (else time).
    capacity_wh, soc_start_wh, soc_min_wh, soc_max_wh : float
        Battery capacity ``C`` and the start, reserve and charging cap SoC [Wh].
    eps : float
        Margin added to a just-enough charge so that the re-simulation stays above the
        reserve, ``1e-9 C`` [Wh].
    energy_tol_wh : float
        Tolerance of energy comparisons, ``1e-9 C`` [Wh].
    fastest_charge_s_per_wh : float
        Charging seconds per Wh at the highest power of any charger (inf without chargers).
    time_to_go, next_edge_time : numpy.ndarray
        Reverse Dijkstra on time (:meth:`prepare`): least drive time to the destination [s]
        and the first edge of such a path per node.
    energy_to_go, energy_path_time_s, next_edge_energy : numpy.ndarray
        Energy bound (:meth:`prepare_energy`): least energy to go [Wh] (regeneration-aware),
        the drive time along that path [s] and its first edge per node.
    energy_tree_need, energy_tree_top, energy_tree_total : numpy.ndarray
        Along the least-energy tree: least SoC to follow it without charging, most SoC at
        which it never meets the cap, and its summed energy [Wh]
        (:func:`planner._kernels.tree_requirements`).
    energy_bounds_partial : bool
        The energy bound was settled only up to the origin (the no-charge fast path).
    neg_cycle : bool
        Bellman-Ford met a cycle of negative energy (no elevation potential exists): the
        energy distances are not valid and the energy bound is the trivial
        ``soc_min - soc_max`` [Wh].
    labels : list
        Labels of the Python search (:data:`planner.label_table.LABEL_NODE` ... columns).
    compiled_labels, compiled_stops : numpy.ndarray
        Label and stop tables of the compiled search (columns in :mod:`planner.label_table`).
    n_labels, n_pop : int
        Labels created and labels expanded by the last :meth:`run`.
    """

    def __init__(self, net, e, tau, chargers, battery, o, d, objective, engine="compiled"):
        self.engine = engine
        self.energy_to_go = None
        self.energy_bounds_partial = False
        self.neg_cycle = False
        self.net, self.energy_wh, self.time_s, self.chargers = net, e, tau, chargers
        self.origin, self.destination = o, d
        self.energy_obj = objective == "energy"
        C = battery.capacity_wh
        self.capacity_wh = C
        self.soc_max_wh = battery.soc_max * C
        self.soc_min_wh = battery.soc_min * C
        self.soc_start_wh = battery.soc_initial * C
        self.eps = 1e-9 * C
        self.energy_tol_wh = 1e-9 * C
        pmax = 0.0
        for node in net.chargers:
            pmax = max(pmax, chargers[net.node_index[node]].p_max)
        self.fastest_charge_s_per_wh = 3600.0 / pmax if pmax > 0 else _INF  # [s/Wh]

    # -------------------------------------------------------------- bounds
    def prepare(self):
        """Reverse Dijkstra on time; False if the origin cannot reach the destination."""
        net = self.net
        self.time_to_go, self.next_edge_time, _ = _reverse_time(net, self.time_s, self.destination)
        return self.time_to_go[self.origin] < _INF

    def prepare_energy(self, stop_at=-1):
        """Energy cost to go (valid with regeneration): Dijkstra on costs reduced by the
        elevation potential ``beta * z`` when one makes every edge non-negative (Johnson),
        else queue-based Bellman-Ford. ``stop_at`` settles only up to that node (the
        no-charge fast path); the search then calls this again in full."""
        net = self.net
        n = net.n_nodes
        beta = _energy_potential(net, self.energy_wh)
        if beta is not None:
            phi = beta * net.elevation_m
            w1 = self.energy_wh - beta * net.dz_m
            w1 = _readonly(np.maximum(w1, 0.0))  # rounding only: w1 >= 0 by choice of beta
            d1, d2, nxt = reverse_lex_dijkstra(
                net.in_indptr,
                net.in_edges,
                net.edge_source,
                w1,
                self.time_s,
                self.destination,
                n,
                self.energy_tol_wh,
                stop_at,
            )
            # reduced cost to go d1 = dist + phi(v) - phi(d)  =>  dist = d1 - phi(v) + phi(d)
            d1 = d1 - phi + phi[self.destination]
            # a valid lower bound regardless of rounding in the potential
            d1 -= 1e-9 * (np.abs(phi) + abs(phi[self.destination]) + 1.0)
            ok = True
        else:
            d1, d2, nxt, ok = reverse_lex_spfa(
                net.in_indptr,
                net.in_edges,
                net.edge_source,
                net.edge_target,
                self.energy_wh,
                self.time_s,
                self.destination,
                n,
                self.energy_tol_wh,
            )
        self.energy_bounds_partial = stop_at >= 0
        if ok:
            self.energy_to_go = d1
            self.energy_path_time_s = d2
            self.next_edge_energy = nxt
            self.energy_tree_need, self.energy_tree_top, self.energy_tree_total = tree_requirements(
                nxt,
                net.edge_target,
                self.energy_wh,
                self.destination,
                self.soc_min_wh,
                self.soc_max_wh,
                n,
            )
        else:
            self.neg_cycle = True
            # future drawn energy >= s - cap >= soc_min*C - cap
            self.energy_to_go = np.full(n, self.soc_min_wh - self.soc_max_wh)
            self.energy_path_time_s = np.zeros(n)
            self.next_edge_energy = None

    # -------------------------------------------------------------- charge cost
    def ccost(self, u, uy, x):
        if x <= 0.0:
            return 0.0
        return self.chargers[u].time(uy, uy + x)

    def rates(self, u, uy, r):
        cc = self.chargers[u]
        if cc.constant:
            rate = 3600.0 / cc.power_w
            return rate, rate
        return 3600.0 / cc.power(uy), 3600.0 / cc.power(uy + r)

    # -------------------------------------------------------------- dominance
    def dominates(self, a, b):
        """Label ``a`` dominates label ``b`` (same node) for every continuation."""
        L = self.labels
        ta, Da, sa, ua, uya, ra = L[a][1], L[a][2], L[a][3], L[a][4], L[a][7], L[a][8]
        tb, Db, sb, ub, uyb, rb = L[b][1], L[b][2], L[b][3], L[b][4], L[b][7], L[b][8]
        tol = 1e-9
        if sa + ra < sb + rb - tol:
            return False
        d0 = sb - sa
        if d0 > 0.0:
            if ua < 0 or d0 > ra + tol:
                return False
            c0 = self.ccost(ua, uya, min(d0, ra))
        else:
            c0 = 0.0
        if self.energy_obj:
            excess = max(0.0, sa - sb)
            if Da + excess < Db - self.energy_tol_wh:
                return True
            if Da + excess > Db + self.energy_tol_wh:
                return False
        if ta + c0 > tb + tol:
            return False
        if rb <= tol:
            return True
        # b can raise its SoC by x in [0, rb] at cost cb(x); a must match at no more time
        if ua == ub and ua >= 0 and sa >= sb and uya <= uyb + tol:
            # same charger, a starts no higher on its (convex) charging-time curve and needs
            # no more: its cost never exceeds b's
            return True
        ia, sa_ = self.rates(ua, uya, ra) if ua >= 0 else (_INF, _INF)
        ib, _ = self.rates(ub, uyb, rb)
        if sa_ <= ib or ua < 0:
            # a's marginal charge cost never exceeds b's (or a already holds b's best SoC)
            return True
        cca, ccb = self.chargers[ua], self.chargers[ub]
        xa = max(0.0, sb + rb - sa)
        if xa > ra + tol:
            return False
        if cca.constant and ccb.constant:
            return ta + self.ccost(ua, uya, min(xa, ra)) <= tb + self.ccost(ub, uyb, rb) + tol
        return ta + c0 + (sa_ - ib) * rb <= tb + tol

    # -------------------------------------------------------------- search
    def via_charger(self):
        net = self.net
        init = np.full(net.n_nodes, _INF)
        for c in net.charger_nodes:
            init[c] = self.time_to_go[c]
        return reverse_dijkstra_multi(
            net.in_indptr, net.in_edges, net.edge_source, self.time_s, init, net.n_nodes
        )

    def run(self):
        if self.engine == "compiled":
            return self.run_compiled()
        return self.run_python()

    def run_compiled(self):
        net = self.net
        n = net.n_nodes
        empty = np.zeros(n)
        if self.energy_obj:
            reqT = empty
            if self.neg_cycle:
                reqE = topE = totE = empty
            else:
                reqE, topE, totE = (
                    self.energy_tree_need,
                    self.energy_tree_top,
                    self.energy_tree_total,
                )
        else:
            reqT, _, _ = tree_requirements(
                self.next_edge_time,
                net.edge_target,
                self.energy_wh,
                self.destination,
                self.soc_min_wh,
                self.soc_max_wh,
                n,
            )
            reqE = topE = totE = empty
        viaT = self.via_charger()
        arrs = _charger_arrays(net, self.chargers, self.capacity_wh)
        L, S, lab, delta, kind, nL, npop, overflow = label_search(
            n,
            net.out_indptr,
            net.out_edges,
            net.edge_target,
            np.asarray(self.energy_wh, float),
            np.asarray(self.time_s, float),
            self.time_to_go,
            self.energy_to_go,
            viaT,
            reqT,
            reqE,
            topE,
            totE,
            self.energy_path_time_s,
            self.neg_cycle,
            self.origin,
            self.destination,
            self.soc_start_wh,
            self.soc_min_wh,
            self.soc_max_wh,
            self.eps,
            self.energy_tol_wh,
            self.fastest_charge_s_per_wh,
            self.energy_obj,
            *arrs,
            CURVE_SPLITS,
            MAX_LABELS,
        )
        self.n_labels, self.n_pop = int(nL), int(npop)
        if overflow:
            raise PlannerError(f"search stopped at its limit of {MAX_LABELS} labels")
        if kind == COMPLETION_NONE:
            return None
        self.compiled_labels, self.compiled_stops = L, S
        completion = {
            COMPLETION_LABEL: None,
            COMPLETION_TIME_TREE: "time",
            COMPLETION_ENERGY_TREE: "energy",
        }[int(kind)]
        return (int(lab), float(delta), completion, "compiled")

    def run_python(self):
        net, e, tau, ch = self.net, self.energy_wh, self.time_s, self.chargers
        o, d = self.origin, self.destination
        hT, hE = self.time_to_go, self.energy_to_go
        smin, cap, eps = self.soc_min_wh, self.soc_max_wh, self.eps
        energy_obj = self.energy_obj
        rate_min = self.fastest_charge_s_per_wh
        indptr, out_edges, etarget = net.out_indptr, net.out_edges, net.edge_target
        if not energy_obj:
            reqT, _, _ = tree_requirements(
                self.next_edge_time, etarget, e, d, smin, cap, net.n_nodes
            )
        else:
            reqT = None
        # time to the destination through some charger (a label short of energy beyond its
        # deferred slack must visit one)
        init = np.full(net.n_nodes, _INF)
        for c in net.charger_nodes:
            init[c] = hT[c]
        viaT = reverse_dijkstra_multi(
            net.in_indptr, net.in_edges, net.edge_source, tau, init, net.n_nodes
        )
        # label: [node, t, D, s, u, ud, ua, uy, r, parent, edge, depth, stops]
        L = self.labels = []
        alive = []
        closed = []
        at_node: dict[int, list[int]] = {}
        heap = []
        best = [(_INF, _INF), None]  # (key), (label, delta, completion)
        tolE = self.energy_tol_wh
        neg = self.neg_cycle

        def improves(c1, c2):
            b1, b2 = best[0]
            if not energy_obj:
                return c1 < b1
            if c1 < b1 - tolE:
                return True
            return c1 <= b1 + tolE and c2 < b2

        def offer(c1, c2, lab, delta, completion):
            if improves(c1, c2):
                best[0] = (c1, c2)
                best[1] = (lab, delta, completion)

        def key_of(lab):
            rec = L[lab]
            w, t, D, s = rec[0], rec[1], rec[2], rec[3]
            deficit = smin + hE[w] - s
            if deficit > 0.0:
                lbc = deficit * rate_min
                go = viaT[w] if deficit > rec[8] else hT[w]
            else:
                lbc = 0.0
                go = hT[w]
            if energy_obj:
                return D + hE[w], t + go + lbc
            return t + go + lbc, 0.0

        def insert(rec):
            w = rec[0]
            lab = len(L)
            L.append(rec)
            alive.append(True)
            closed.append(False)
            lst = at_node.get(w)
            if lst is None:
                lst = at_node[w] = []
            else:
                for j in lst:
                    if self.dominates(j, lab):
                        alive[lab] = False
                        return -1
                keep = []
                for j in lst:
                    if self.dominates(lab, j):
                        alive[j] = False
                    else:
                        keep.append(j)
                lst[:] = keep
            lst.append(lab)
            return lab

        def arrive(rec):
            """Process a label arriving at its node: destination, charger options, insert."""
            w = rec[0]
            if w == d:
                lab = insert(rec)
                if lab >= 0:
                    offer(
                        rec[2] if energy_obj else rec[1],
                        rec[1] if energy_obj else 0.0,
                        lab,
                        0.0,
                        None,
                    )
                    if not neg:
                        closed[lab] = True
                        return
                    push(lab)
                return
            cw = ch[w]
            if cw is None:
                recs = (rec,)
            else:
                recs = self.charger_options(rec, cw)
            for r_ in recs:
                lab = insert(r_)
                if lab < 0:
                    continue
                if self.complete_now(lab, reqT, offer):
                    closed[lab] = True
                    continue
                push(lab)

        def push(lab):
            k1, k2 = key_of(lab)
            if k1 == _INF or k2 == _INF:
                return
            if not improves(k1, k2) and best[1] is not None:
                return
            heapq.heappush(heap, (k1, k2, lab))

        # origin
        if self.soc_start_wh < smin:
            return None
        arrive([o, 0.0, 0.0, self.soc_start_wh, -1, -1, 0.0, 0.0, 0.0, -1, -1, 0, ()])
        n_pop = 0
        while heap:
            k1, k2, lab = heapq.heappop(heap)
            if not alive[lab] or closed[lab]:
                continue
            b1, b2 = best[0]
            if energy_obj:
                if k1 > b1 + tolE:
                    break
                if k1 >= b1 - tolE and k2 >= b2:
                    continue
            elif k1 >= b1:
                break
            closed[lab] = True
            n_pop += 1
            rec = L[lab]
            v, t, D, s, u, ud, ua, uy, r, _, _, depth, stops = rec
            for j in range(indptr[v], indptr[v + 1]):
                k = out_edges[j]
                w = etarget[k]
                if hT[w] == _INF:
                    continue
                ek = e[k]
                s1 = s - ek
                if s1 > cap:
                    s1 = cap
                    r1 = 0.0
                else:
                    r1 = r if r < cap - s1 else cap - s1
                D1 = D + (s - s1)
                t1 = t + tau[k]
                uy1 = uy
                if s1 < smin:
                    need = smin - s1 + eps
                    if u < 0 or need > r1:
                        continue
                    t1 += ch[u].time(uy, uy + need)
                    uy1 = uy + need
                    s1 += need
                    r1 -= need
                arrive([w, t1, D1, s1, u, ud, ua, uy1, r1, lab, k, depth + 1, stops])
        self.n_labels = len(L)
        self.n_pop = n_pop
        return best[1]

    def charger_options(self, rec, cw):
        w, t, D, s, u, ud, ua, uy, r, parent, edge, depth, stops = rec
        cap = self.soc_max_wh
        out = []

        def switch(t_, s_, stops_):
            return [w, t_, D, s_, w, depth, s_, s_, max(0.0, cap - s_), parent, edge, depth, stops_]

        def commit(y):
            if u >= 0 and y > ua + 1e-12:
                return stops + ((ud, u, ua, y),)
            return stops

        if u < 0:
            out.append(switch(t, s, stops))
            return out
        cu = self.chargers[u]
        both_constant = cu.constant and cw.constant
        if both_constant and cu.power_w <= cw.power_w:
            out.append(switch(t, s, commit(uy)))
            return out
        out.append(rec)  # keep deferring to u, w unused
        # "fill u up to its slack, then defer to w" -- with no slack left (SoC at the cap or
        # above it at the origin) this is the plain switch to w
        fills = [max(r, 0.0)]
        if r > 1e-12 and not both_constant:
            # fills that bring the SoC here to a level of a fixed grid over the usable window
            # (a finite set, so revisiting chargers cannot breed new SoC values forever)
            smin = self.soc_min_wh
            for k in range(1, CURVE_SPLITS):
                x = smin + (cap - smin) * k / CURVE_SPLITS - s
                if 1e-12 < x < r - 1e-12:
                    fills.append(x)
        if not both_constant:
            out.append(switch(t, s, commit(uy)))
        for x in fills:
            out.append(switch(t + cu.time(uy, uy + x), s + x, commit(uy + x)))
        return out

    def complete_now(self, lab, reqT, offer):
        """Offer the best no-charge tree completion; True if it is optimal for this label."""
        rec = self.labels[lab]
        w, t, D, s, u, uy, r = rec[0], rec[1], rec[2], rec[3], rec[4], rec[7], rec[8]
        if not self.energy_obj:
            R = reqT[w]
            if R == _INF:
                return False
            if s >= R:
                offer(t + self.time_to_go[w], 0.0, lab, 0.0, "time")
                return True
            if u >= 0 and s + r >= R + self.eps:
                x = R - s + self.eps
                offer(t + self.ccost(u, uy, x) + self.time_to_go[w], 0.0, lab, x, "time")
            return False
        if self.neg_cycle:
            return False
        R, top = self.energy_tree_need[w], self.energy_tree_top[w]
        if R == _INF or R > top:
            return False
        if R <= s <= top:
            offer(D + self.energy_tree_total[w], t + self.energy_path_time_s[w], lab, 0.0, "energy")
            return True
        if u >= 0 and s < R and s + r >= R + self.eps and R + self.eps <= top:
            x = R - s + self.eps
            offer(
                D + self.energy_tree_total[w],
                t + self.ccost(u, uy, x) + self.energy_path_time_s[w],
                lab,
                x,
                "energy",
            )
        return False

    # -------------------------------------------------------------- reconstruction
    def walk_of(self, found):
        lab, delta, completion = found[:3]
        if len(found) > 3:
            L, S = self.compiled_labels, self.compiled_stops
            rec = L[lab]
            edges = []
            j = lab
            while j >= 0 and L[j, LABEL_EDGE] >= 0:
                edges.append(int(L[j, LABEL_EDGE]))
                j = int(L[j, LABEL_PARENT])
            edges.reverse()
            stops = {}
            h = int(rec[LABEL_STOP_HEAD])
            while h >= 0:
                stops.setdefault(int(S[h, STOP_POS]), float(S[h, STOP_DEPARTURE]))
                h = int(S[h, STOP_PARENT])
            rec = [
                int(rec[LABEL_NODE]),
                rec[LABEL_TIME],
                rec[LABEL_DRAWN],
                rec[LABEL_SOC],
                int(rec[LABEL_CHARGER]),
                int(rec[LABEL_CHARGER_POS]),
                rec[LABEL_CHARGER_ARRIVAL],
                rec[LABEL_CHARGER_DEPARTURE],
            ]
        else:
            L = self.labels
            rec = L[lab]
            edges = []
            j = lab
            while j >= 0 and L[j][LABEL_EDGE] >= 0:
                edges.append(L[j][LABEL_EDGE])
                j = L[j][LABEL_PARENT]
            edges.reverse()
            stops = {pos: y for (pos, _node, _a, y) in rec[LABEL_STOP_HEAD]}
        u, ud = rec[LABEL_CHARGER], rec[LABEL_CHARGER_POS]
        ua, uy = rec[LABEL_CHARGER_ARRIVAL], rec[LABEL_CHARGER_DEPARTURE]
        if u >= 0 and uy + delta > ua + 1e-12:
            stops[ud] = uy + delta
        if completion is not None:
            nxt = self.next_edge_time if completion == "time" else self.next_edge_energy
            v = rec[0]
            guard = 0
            while v != self.destination and guard <= self.net.n_nodes:
                k = int(nxt[v])
                edges.append(k)
                v = int(self.net.edge_target[k])
                guard += 1
        return edges, stops


def _answer_from_sim(net, sim, battery, path_nodes, reason):
    C = battery.capacity_wh
    stops = [
        ChargingStop(
            node=net.node_ids[node],
            energy_wh=y - a,
            duration_s=dt,
            soc_arrival=a / C,
            soc_departure=y / C,
        )
        for (_pos, node, a, y, dt) in sim["stops"]
    ]
    return Answer(
        feasible=True,
        path=[net.node_ids[i] for i in path_nodes],
        charging_stops=stops,
        energy_wh=sim["energy_wh"],
        drive_time_s=sim["drive_time_s"],
        charge_time_s=sim["charge_time_s"],
        total_time_s=sim["drive_time_s"] + sim["charge_time_s"],
        soc_final=sim["s_end"] / C,
        reason=reason,
    )


def _repair_and_simulate(net, e, tau, chargers, battery, edges, stops):
    """Simulate; where rounding leaves nodes a hair below the reserve, raise the last stop
    before each of them by its deficit (never accept a walk infeasible in the simulation).

    Every stop sets a departure SoC, so the stops govern disjoint stretches of the walk: one
    pass raises each stop by the largest deficit of its stretch (a walk may arrive at the
    reserve at many chargers, each a rounding error below it). A stop raised into the cap, or
    a deficit above ``1e-6 C``, is no rounding error: the walk is then refused.
    """
    smin = battery.soc_min * battery.capacity_wh
    tol = 1e-6 * battery.capacity_wh
    order = sorted(stops)
    for _ in range(8):
        sim = simulate_walk(net, e, tau, chargers, battery, edges, stops)
        if sim["feasible"]:
            return sim
        raise_by = {}
        for i, s in enumerate(sim["soc_wh"]):
            if s >= smin:
                continue
            k = bisect.bisect_left(order, i) - 1  # the last stop before position i
            if k < 0 or smin - s > tol:
                raise PlannerFault("internal: the chosen walk failed its exact re-simulation")
            p = order[k]
            raise_by[p] = max(raise_by.get(p, 0.0), smin - s)
        for p, deficit in raise_by.items():
            stops[p] = stops[p] + deficit * (1 + 1e-9) + 1e-12 * battery.capacity_wh
    raise PlannerFault("internal: the chosen walk failed its exact re-simulation")


def plan(query, network=None, *, observations=None, engine: str = "compiled") -> Answer:
    """Plan a battery-feasible optimal route with charging stops.

    An infeasible query is an answer, not an exception: when no battery-feasible route exists,
    the :class:`~planner.models.Answer` has ``feasible=False``, a ``reason``, ``unreachable``
    True when no path joins origin and destination at all, and ``extra_start_energy_wh``, the
    least additional start energy [Wh] that would make the route feasible, when one exists.
    Errors are raised only for bad input: :class:`~planner.errors.NetworkFormatError`,
    :class:`~planner.errors.UnknownNode`, :class:`~planner.errors.UnknownTerrain`.
    :class:`~planner.errors.RouteInfeasible` is never raised.

    Parameters
    ----------
    query : dict or Query
        ``{"network", "vehicle", "battery", "origin", "destination", "objective",
        "payload_kg", "via", "dwell_s"}``; ``network`` omitted when passed as ``network=``;
        ``battery`` may be omitted when the vehicle carries one; ``via`` (node ids visited in
        order) and ``dwell_s`` (standing time per via stop [s]) are optional.
    network : Network, optional
        A network loaded once with :func:`~planner.network.load_network` (or anything it
        accepts).
    observations : object, optional
        Per-edge consumption observations with ``apply(network, energy_wh, payload_kg) ->
        numpy.ndarray`` (adjusted energies in ``network.edge_keys`` order).
    engine : {"compiled", "python"}
        The label search compiled with numba (default) or the same algorithm in Python (the
        reference the compiled one is tested against).

    Returns
    -------
    Answer
        The route, charging stops, energy [Wh], times [s] and final SoC (with via stops also
        ``legs`` and ``dwell_time_s``, counted in ``total_time_s``); ``feasible`` False
        with a ``reason`` (and ``unreachable``, ``extra_start_energy_wh``) when no route
        exists.

    Raises
    ------
    NetworkFormatError
        A malformed query, network, vehicle or battery field, an unknown ``engine``, or
        ``observations.apply`` not returning one finite energy per edge.
    UnknownNode
        Origin, destination or an edge end not in the network.
    UnknownTerrain
        An edge's terrain has no ``Kt`` in the vehicle.
    PlannerError
        Not for infeasibility either: only when the search meets its limit of
        ``MAX_LABELS`` labels, or on an internal failure (a chosen walk failing its exact
        re-simulation).
    """
    q = _parse_query(query, network)
    if network is None:
        if q.network is None:
            raise NetworkFormatError(
                "network: give it in the query or as network=", field="network"
            )
        net = load_network(q.network)
    else:
        net = load_network(network)
    battery = q.battery or q.vehicle.battery
    if battery is None:
        raise NetworkFormatError(
            "battery: give it in the query or in vehicle.battery", field="battery"
        )
    o = net.index_of(q.origin, "origin")
    d = net.index_of(q.destination, "destination")
    via = [net.index_of(v, f"via[{i}]") for i, v in enumerate(q.via)]
    e = edge_energy_wh(net, q.vehicle, q.payload_kg)
    if observations is not None:
        e = np.asarray(observations.apply(net, e, q.payload_kg), dtype=float)
        if e.shape != (net.n_edges,) or not np.all(np.isfinite(e)):
            raise NetworkFormatError(
                "observations: apply() must return one finite energy per edge", field="observations"
            )
        # read-only like the cached arrays: the compiled kernels keep one signature
        e = np.array(e, dtype=np.float64, order="C")
        e.setflags(write=False)
    tau = edge_time_s(net, q.vehicle)
    chargers = charger_table(net, battery.capacity_wh)
    if engine not in ("compiled", "python"):
        raise NetworkFormatError(
            f"engine: expected 'compiled' or 'python', got {engine!r}", field="engine"
        )
    if not via:
        out = _plan_indexed(net, e, tau, chargers, battery, o, d, q.objective, engine)
        if isinstance(out, Answer):
            return out
        sim, reason = out
        return _answer_from_sim(net, sim, battery, sim["nodes"], reason)
    dwell = list(q.dwell_s) if q.dwell_s is not None else [0.0] * len(via)
    names = [q.origin, *q.via, q.destination]
    C = battery.capacity_wh
    aux_w = q.vehicle.auxiliary_power_w
    lc = layered_network(net, via, dwell, e, tau, chargers, aux_w, o, d)
    out = _plan_indexed(
        lc.net,
        lc.energy_wh,
        lc.time_s,
        lc.chargers,
        battery,
        lc.origin,
        lc.destination,
        q.objective,
        engine,
    )
    if isinstance(out, Answer) and not out.feasible:
        reason = out.reason or ""
        for j, name in enumerate((q.origin, q.destination)):
            layer = 0 if j == 0 else len(via)
            reason = reason.replace(repr(f"{name}#{layer}"), repr(name))
        out.reason = reason + f" (job {' -> '.join(names)})"
        return out
    if isinstance(out, Answer):
        # every remaining stop is the origin, which is the destination: standing only
        ans = Answer(
            feasible=True,
            path=[q.origin],
            energy_wh=0.0,
            drive_time_s=0.0,
            charge_time_s=0.0,
            dwell_time_s=0.0,
            total_time_s=0.0,
            soc_final=battery.soc_initial,
            reason="time-optimal (exact)" if q.objective == "time" else "energy-optimal (exact)",
            legs=[],
        )
        sim_legs = [(q.origin, q.origin, [q.origin], d_s) for d_s in dwell]
        s = battery.soc_initial * C
        for org, dst, path, d_s in sim_legs:
            e_d = aux_w * d_s / 3600.0
            ans.legs.append(
                Leg(
                    origin=org,
                    destination=dst,
                    path=path,
                    energy_wh=e_d,
                    drive_time_s=0.0,
                    charge_time_s=0.0,
                    dwell_s=d_s,
                    soc_arrival=s / C,
                )
            )
            s -= e_d
            ans.energy_wh += e_d
            ans.dwell_time_s += d_s
            ans.total_time_s += d_s
        if s < battery.soc_min * C:
            return Answer(
                feasible=False,
                unreachable=False,
                extra_start_energy_wh=battery.soc_min * C - s,
                reason=f"not enough energy: the auxiliaries drain the battery below its reserve"
                f" while standing (job {' -> '.join(names)})",
            )
        ans.soc_final = s / C
        ans.legs.append(
            Leg(
                origin=q.origin,
                destination=q.destination,
                path=[q.origin],
                energy_wh=0.0,
                drive_time_s=0.0,
                charge_time_s=0.0,
                dwell_s=0.0,
                soc_arrival=s / C,
            )
        )
    else:
        sim, reason = out
        ans = _job_answer(lc, sim, battery, dwell, reason)
    return ans


def _job_answer(lc, sim, battery, dwell, reason) -> Answer:
    """The answer of a multi-stop job from the replay on its layered network."""
    lay = lc.net
    base = lay.base
    C = battery.capacity_wh
    names = base.node_ids
    stops = [
        ChargingStop(
            node=names[lay.base_node(node)],
            energy_wh=y - a,
            duration_s=dt,
            soc_arrival=a / C,
            soc_departure=y / C,
        )
        for (_pos, node, a, y, dt) in sim["stops"]
    ]
    stop_at = {pos: st for (pos, *_rest), st in zip(sim["stops"], stops, strict=True)}
    charge_at = {pos: rec[4] for pos, rec in ((r[0], r) for r in sim["stops"])}
    edges = sim["edges"]
    socs = sim["soc_wh"]
    legs = []
    leg = {
        "path": [names[lay.base_node(sim["nodes"][0])]],
        "stops": [],
        "drive": 0.0,
        "charge": 0.0,
        "start": 0,
    }
    path = [leg["path"][0]]
    dwell_total = 0.0
    j = 0
    for i, k in enumerate(edges):
        if i in stop_at:
            leg["stops"].append(stop_at[i])
            leg["charge"] += charge_at[i]
        if lay.is_dwell(k):
            legs.append(_leg(leg, socs, i, C, dwell[j]))
            dwell_total += dwell[j]
            j += 1
            leg = {
                "path": [leg["path"][-1]],
                "stops": [],
                "drive": 0.0,
                "charge": 0.0,
                "start": i + 1,
            }
            continue
        leg["drive"] += float(lc.time_s[k])
        leg["path"].append(names[lay.base_node(int(lay.edge_target[k]))])
        path.append(leg["path"][-1])
    legs.append(_leg(leg, socs, len(edges), C, 0.0))
    drive = sim["drive_time_s"] - dwell_total
    return Answer(
        feasible=True,
        path=path,
        charging_stops=stops,
        energy_wh=sim["energy_wh"],
        drive_time_s=drive,
        charge_time_s=sim["charge_time_s"],
        dwell_time_s=dwell_total,
        total_time_s=drive + sim["charge_time_s"] + dwell_total,
        soc_final=sim["s_end"] / C,
        reason=reason,
        legs=legs,
    )


def _leg(leg, socs, end, C, dwell_s) -> Leg:
    # the leg ends on arriving at node ``end`` of the walk; its standing time there (a dwell
    # edge ``end``) draws socs[end] - socs[end + 1]
    s0, s1 = socs[leg["start"]], socs[end]
    after = socs[end + 1] if end + 1 < len(socs) else s1
    charged = sum(st.energy_wh for st in leg["stops"])
    return Leg(
        origin=leg["path"][0],
        destination=leg["path"][-1],
        path=leg["path"],
        charging_stops=leg["stops"],
        energy_wh=s0 - after + charged,
        drive_time_s=leg["drive"],
        charge_time_s=leg["charge"],
        dwell_s=dwell_s,
        soc_arrival=s1 / C,
    )


def _has_curves(chargers) -> bool:
    return any(c is not None and not c.constant for c in chargers)


def _plan_indexed(net, e, tau, chargers, battery, o, d, objective, engine):
    """Plan on indexed arrays: an infeasible or trivial :class:`Answer`, or ``(sim, reason)``
    with ``sim`` the replay (:func:`simulate_walk`) of the chosen walk."""
    C = battery.capacity_wh
    s0, smin = battery.soc_initial * C, battery.soc_min * C
    src, dst = net.node_ids[o], net.node_ids[d]
    if s0 < smin:
        return _infeasible_energy(
            net,
            e,
            chargers,
            battery,
            o,
            d,
            f"the battery starts below its reserve ({battery.soc_initial}"
            f" < soc_min {battery.soc_min})",
        )
    if o == d:
        return Answer(
            feasible=True,
            path=[src],
            energy_wh=0.0,
            drive_time_s=0.0,
            charge_time_s=0.0,
            total_time_s=0.0,
            soc_final=battery.soc_initial,
            reason="origin is the destination",
        )
    if objective == "time":
        # fastest path by reverse A*; if the battery carries it without charging, it is optimal
        cost, nxt = reverse_astar(
            net.in_indptr,
            net.in_edges,
            net.edge_source,
            tau,
            d,
            o,
            net.x_m,
            net.y_m,
            _astar_scale(net, tau),
            net.n_nodes,
        )
        if cost == _INF:
            return Answer(
                feasible=False,
                reason=f"unreachable: no path from {src!r} to {dst!r}",
                unreachable=True,
            )
        edges, v, s, cap = [], o, s0, battery.soc_max * C
        ok = True
        while v != d:
            k = int(nxt[v])
            edges.append(k)
            s = min(s - float(e[k]), cap)
            ok = ok and s >= smin
            v = int(net.edge_target[k])
        if ok:
            sim = simulate_walk(net, e, tau, chargers, battery, edges, {})
            if sim["feasible"]:
                return sim, "time-optimal (exact)"
    search = LabelSearch(net, e, tau, chargers, battery, o, d, objective, engine)
    found = None
    if objective == "energy":
        search.prepare_energy(stop_at=o)
        if not search.neg_cycle and search.energy_tree_need[o] <= s0 <= search.energy_tree_top[o]:
            found = (None, 0.0, "energy")
    if found is None and not search.prepare():
        return Answer(
            feasible=False,
            reason=f"unreachable: no path from {src!r} to {dst!r}",
            unreachable=True,
        )
    if found is None and _has_curves(chargers):
        # curved chargers, exact by charging function propagation: least time, or least
        # energy and then least time over every walk of that energy (the drawn energy on
        # each label)
        if search.energy_to_go is None or search.energy_bounds_partial:
            search.prepare_energy()
        ps = ProfileSearch(
            net, e, tau, chargers, battery, o, d, search.time_to_go, search.energy_to_go
        )
        lab = ps.run() if objective == "time" else ps.run_energy()
        if not ps.overflow:
            if lab is None:
                return _infeasible_energy(net, e, chargers, battery, o, d, None)
            edges, stops = ps.walk_of(lab)
            sim = _repair_and_simulate(net, e, tau, chargers, battery, edges, stops)
            if objective == "time":
                reason = "time-optimal (exact: charging functions propagated over curved chargers)"
            else:
                reason = (
                    "energy-optimal (exact: least energy, then least time over every walk of "
                    "that energy; charging functions propagated over curved chargers)"
                )
            return sim, reason
    if found is None:
        if search.energy_to_go is None or search.energy_bounds_partial:
            search.prepare_energy()
        found = search.run()
        if found is None:
            return _infeasible_energy(net, e, chargers, battery, o, d, None)
        edges, stops = search.walk_of(found)
    else:
        nxt = search.next_edge_time if found[2] == "time" else search.next_edge_energy
        edges, v = [], o
        while v != d:
            k = int(nxt[v])
            edges.append(k)
            v = int(net.edge_target[k])
        stops = {}
    sim = _repair_and_simulate(net, e, tau, chargers, battery, edges, stops)
    reason = f"{objective}-optimal"
    curved = any(not chargers[node].constant for (_p, node, _a, _y, _dt) in sim["stops"])
    if curved and objective == "energy":
        # the time tie-break on the chosen walk made exact: its least-time charging, kept
        # when it draws no more energy (charging more than needed can only add cap losses)
        split = walk_charging(e, tau, chargers, battery, edges, sim["nodes"])
        if split is not None:
            try:
                alt = _repair_and_simulate(net, e, tau, chargers, battery, edges, split)
            except PlannerError:
                alt = None
            tol = 1e-9 * battery.capacity_wh
            if (
                alt is not None
                and alt["energy_wh"] <= sim["energy_wh"] + tol
                and alt["drive_time_s"] + alt["charge_time_s"]
                <= sim["drive_time_s"] + sim["charge_time_s"]
            ):
                return alt, (
                    "energy-optimal (exact; the charging on the chosen walk is its least-time "
                    "charging, exact; between walks of equal energy the time tie-break compared "
                    f"charge splits on a 1/{CURVE_SPLITS} grid of the usable window, see "
                    "planner.search)"
                )
    if curved:
        reason += (
            f" (curved chargers: charge split between consecutive curved stops chosen "
            f"on a 1/{CURVE_SPLITS} grid of the usable window, see planner.search)"
        )
    else:
        reason += " (exact)"
    return sim, reason


def _infeasible_energy(net, e, chargers, battery, o, d, why) -> Answer:
    C = battery.capacity_wh
    smin, cap, s0 = battery.soc_min * C, battery.soc_max * C, battery.soc_initial * C
    is_ch = np.array([c is not None for c in chargers], dtype=np.bool_)
    need = least_start_requirement(
        net.in_indptr,
        net.in_edges,
        net.edge_source,
        np.asarray(e, float),
        is_ch,
        d,
        smin,
        cap,
        net.n_nodes,
    )
    if o == d:
        need_o = smin
    else:
        need_o = float(need[o])
    src, dst = net.node_ids[o], net.node_ids[d]
    if need_o == _INF:
        # distinguish topology from energy
        reach = reverse_dijkstra(
            net.in_indptr,
            net.in_edges,
            net.edge_source,
            _readonly(np.ones(net.n_edges)),
            d,
            net.n_nodes,
        )[0]
        if reach[o] == _INF:
            return Answer(
                feasible=False,
                unreachable=True,
                reason=f"unreachable: no path from {src!r} to {dst!r}",
            )
        return Answer(
            feasible=False,
            unreachable=False,
            reason=(
                f"not enough energy: {dst!r} cannot be reached from {src!r} even starting "
                f"at soc_max ({battery.soc_max}); some leg between chargers needs more than "
                f"the usable window of {cap - smin:.1f} Wh"
            ),
        )
    if need_o > cap + 1e-9 * C:
        # no start the battery can hold (at most soc_max) would do
        return Answer(
            feasible=False,
            unreachable=False,
            reason=(
                f"not enough energy: {dst!r} cannot be reached from {src!r} even starting "
                f"at soc_max ({battery.soc_max}): it would need a start of {need_o:.1f} Wh "
                f"({need_o / C:.4f}), above the {cap:.1f} Wh the battery holds at soc_max"
            ),
        )
    extra = max(0.0, need_o - s0)
    msg = (
        f"not enough energy: reaching {dst!r} from {src!r} needs a start SoC of at least "
        f"{need_o:.1f} Wh ({need_o / C:.4f}), {extra:.1f} Wh more than the "
        f"{s0:.1f} Wh available"
    )
    if why:
        msg = f"not enough energy: {why}; " + msg[len("not enough energy: ") :]
    return Answer(feasible=False, unreachable=False, extra_start_energy_wh=extra, reason=msg)


def warm_up() -> None:
    """Compile (or load from numba's cache) every compiled kernel of the planner.

    The first search of a process otherwise pays the compilation; a service calls this
    once at start-up, before it answers.
    """
    from . import _kernels, _kernels_search

    _kernels.warm_up()
    _kernels_search.warm_up()
