"""Exact least-time search with curved chargers: charging function propagation.

The semantics are those of ``planner/search.py`` (SoC ``s`` [Wh]; ``s' = min(s - e, cap)``
along an edge; ``s >= soc_min*C`` at every node; at a charger any amount up to ``cap``, in
the time ``phi(y) - phi(x)`` with ``phi(s) = int_0^s 3600 dE / P(E)``, ``P`` piecewise linear
and non-increasing in SoC, so ``phi`` is convex and charge against time concave).

Algorithm (after Baum, Dibbelt, Gemsa, Wagner, Zündorf, "Shortest Feasible Paths with Charging
Stops for Battery Electric Vehicles", Transportation Science 2019, and the fixed-route
labelling of Froger, Mendoza, Jabali, Laporte, Computers & Operations Research 2019): a label
at a node does not hold one SoC but a *trade-off function* ``T(y)``, the least time at which
the walk of the label reaches the node with SoC ``y``, for ``y`` in ``[lo, hi]``; ``T`` is
continuous and increasing. Each piece of ``T`` is ``const + phi_c(y + off)``: the last charge
of the piece was taken at charger ``c`` and ``off`` [Wh] was driven since (a label that has not
charged yet is a single point). Then

* an edge ``(e, tau)`` shifts the function, ``T'(y) = T(y + e) + tau``, on
  ``[lo - e, min(hi - e, cap)]`` cut below at the reserve (above the cap, regeneration is lost:
  the label collapses to the point ``(T(lo) + tau, cap)``) -- the reserve and the cap stay
  exact;
* a charger ``c2`` merges its charging function exactly:
  ``T2(y) = min_{lo <= x <= min(y, hi)} T(x) + phi_c2(y) - phi_c2(x)`` on ``[lo, cap]``,
  i.e. ``T2 = phi_c2 + M`` with ``M`` the running minimum of ``h = T - phi_c2``. ``h`` is
  monotone between the points where the marginal charging powers of the two chargers are equal
  (piecewise-linear powers: a linear equation per segment), so ``M`` is found exactly, the
  crossings of ``h`` with a running minimum by bisection to floating-point precision; the
  pieces of ``T2`` are pieces of ``T`` (no charge here) or ``M(x*) + phi_c2(y)`` (charge here
  from ``x*``);
* a label is dropped when another at the same node dominates it for every SoC:
  ``hi_a >= hi_b`` and ``T_a(max(y, lo_a)) <= T_b(y)`` on ``[lo_b, hi_b]``, checked exactly
  (``T_b - T_a`` is monotone between equal-marginal-power points, so its minimum is at one of
  finitely many points);
* labels are expanded in the order of an A* key, a lower bound on any completion:
  ``T(lo) + time_to_go(v) + max(0, soc_min + energy_to_go(v) - lo) * 3600 / P_max`` (every
  piece of ``T`` rises at least at the fastest charging rate, so the least of
  ``T(y) + charge(y)`` is at ``lo``); the search ends when no open key is below the best
  arrival ``T(lo)`` at the destination. A merge keeps ``lo`` and ``T(lo)``, hence the key,
  and a merged label that dominates an unmerged one dominates its merge (merging twice at one
  charger changes nothing), so both tests run before a charger's merge.

Should the search create more than :data:`MAX_PROFILE_LABELS` labels, ``overflow`` is set and
:func:`planner.search.plan` answers with its label search instead, without claiming
exactness.

No SoC grid, no gap bound: the least time over all walks, with any mix of constant and curved
chargers. The chosen walk is read back (the SoC at the destination is ``lo``; each charging
piece records where its charge began) and :func:`planner.search.simulate_walk` replays it, the
source of every reported number.
"""

from __future__ import annotations

import heapq
import math
from bisect import bisect_right

__all__ = ["ProfileSearch", "MAX_PROFILE_LABELS"]

MAX_PROFILE_LABELS = 2_000_000
_INF = math.inf


class _Charger:
    """Fast scalar power and ``phi`` of one :class:`~planner.energy.ChargeCurve`."""

    __slots__ = ("constant", "rate", "s", "p", "phi_at", "slope", "inv", "n")

    def __init__(self, cc):
        self.constant = cc.constant
        if cc.constant:
            self.rate = 3600.0 / cc.power_w
            self.s = []
            self.p = [cc.power_w]
            self.phi_at = []
            self.slope = []
            self.inv = []
        else:
            self.rate = 0.0
            self.s = [float(x) for x in cc.breakpoints_wh]
            self.p = [float(x) for x in cc.breakpoint_power_w]
            self.phi_at = [float(x) for x in cc.breakpoint_time_s]
            # per segment k (from s[k]): power slope [W/Wh] (0: constant power) and 3600/p[k]
            self.slope = [
                (self.p[k + 1] - self.p[k]) / (self.s[k + 1] - self.s[k])
                for k in range(len(self.s) - 1)
            ]
            self.inv = [3600.0 / x for x in self.p]
        self.n = len(self.s)

    def power(self, x):
        if self.constant:
            return self.p[0]
        s = self.s
        if x <= s[0]:
            return self.p[0]
        if x >= s[-1]:
            return self.p[-1]
        k = bisect_right(s, x) - 1
        return self.p[k] + self.slope[k] * (x - s[k])

    def phi(self, x):
        if self.constant:
            return x * self.rate
        s = self.s
        if x <= s[0]:
            return x * self.inv[0]
        if x >= s[-1]:
            return self.phi_at[-1] + (x - s[-1]) * self.inv[-1]
        k = bisect_right(s, x) - 1
        b = self.slope[k]
        dx = x - s[k]
        pa = self.p[k]
        if b == 0.0 or abs(b) * dx < 1e-12 * pa:
            return self.phi_at[k] + dx * self.inv[k]
        return self.phi_at[k] + 3600.0 * math.log1p(b * dx / pa) / b


# A piece: (ya, yb, const, c, off, xs, born): T(y) = const + phi_c(y + off) on [ya, yb]; c = -1
# a point (T = const); ``born`` the label whose charge created it, ``xs`` that charge's start
# SoC. A function: (lo, hi, pieces) with pieces sorted and adjacent.


class ProfileSearch:
    """One least-time query by charging function propagation (module docstring).

    Parameters
    ----------
    net : Network or LayeredNetwork
    energy_wh, time_s : numpy.ndarray
        Per-edge energy [Wh] and time [s].
    chargers : list
        Per-node :class:`~planner.energy.ChargeCurve` or None.
    battery : Battery
    o, d : int
        Origin and destination node indices.
    time_to_go : numpy.ndarray
        Least drive time to ``d`` per node [s] (a lower bound).
    energy_to_go : numpy.ndarray
        Least energy to ``d`` per node [Wh] (regeneration-aware lower bound).

    Attributes
    ----------
    n_labels, n_pop : int
        Labels created and expanded.
    overflow : bool
        The search met :data:`MAX_PROFILE_LABELS` (no answer is then claimed exact).
    """

    def __init__(self, net, energy_wh, time_s, chargers, battery, o, d, time_to_go, energy_to_go):
        self.net = net
        # the per-network tables as Python lists (scalar access), cached with the arrays
        key = ("profile_tables", id(energy_wh), id(time_s), id(chargers))
        cache = net.cache()
        hit = cache.get(key)
        if hit is None or hit[0] is not energy_wh or hit[1] is not time_s or hit[2] is not chargers:
            tables = (
                energy_wh.tolist(),
                time_s.tolist(),
                net.out_indptr.tolist(),
                net.out_edges.tolist(),
                net.edge_target.tolist(),
                [None if c is None else _Charger(c) for c in chargers],
            )
            hit = (energy_wh, time_s, chargers, tables)
            if len(cache) < 10_000:
                cache[key] = hit
        self.e, self.tau, self.out_indptr, self.out_edges, self.target, self.ch = hit[3]
        C = battery.capacity_wh
        self.C = C
        self.cap = battery.soc_max * C
        self.smin = battery.soc_min * C
        self.s0 = battery.soc_initial * C
        self.o, self.d = int(o), int(d)
        self.ttg = time_to_go.tolist()
        self.need = (self.smin + energy_to_go).tolist()
        pmax = max((max(c.p) for c in self.ch if c is not None), default=0.0)
        self.kfast = 3600.0 / pmax if pmax > 0 else _INF
        self.ytol = 1e-12 * C
        self.n_labels = 0
        self.n_pop = 0
        self.overflow = False

    # ------------------------------------------------------------------ functions
    def _val(self, pc, y):
        c = pc[3]
        if c < 0:
            return pc[2]
        return pc[2] + self.ch[c].phi(y + pc[4])

    def _eval(self, f, y):
        lo, hi, pieces = f
        if len(pieces) == 1:
            return self._val(pieces[0], y)
        # pieces are few: linear scan from the end is fine
        for pc in pieces:
            if y <= pc[1]:
                return self._val(pc, y)
        return self._val(pieces[-1], y)

    def _piece_at(self, f, y):
        for pc in f[2]:
            if y <= pc[1] + self.ytol:
                return pc
        return f[2][-1]

    def _cross(self, c1, off1, c2, off2, a, b):
        """Points of ``[a, b]`` (the ends included, sorted) between which
        ``P_c1(y + off1) - P_c2(y + off2)`` keeps its sign (or is zero): the difference of the
        two ``phi`` is monotone between them. The powers are linear between breakpoints, so
        a sign change is a breakpoint or the root of a linear function."""
        ch1 = self.ch[c1] if c1 >= 0 else None
        ch2 = self.ch[c2] if c2 >= 0 else None
        if ch1 is None or ch2 is None or (ch1.constant and ch2.constant):
            return [a, b]
        pts = [a, b]
        for chx, off in ((ch1, off1), (ch2, off2)):
            if not chx.constant:
                for x in chx.s:
                    y = x - off
                    if a < y < b:
                        pts.append(y)
        pts.sort()
        out = [a]
        prev_y = a
        prev_d = ch1.power(a + off1) - ch2.power(a + off2)
        for y in pts[1:]:
            dcur = ch1.power(y + off1) - ch2.power(y + off2)
            if prev_d * dcur < 0.0:
                r = prev_y + (y - prev_y) * prev_d / (prev_d - dcur)
                if out[-1] < r < y:
                    out.append(r)
            elif dcur == 0.0 and y < b:
                out.append(y)
            prev_y, prev_d = y, dcur
        if out[-1] < b:
            out.append(b)
        return out

    def drive(self, f, k):
        """The function after edge ``k``, or None when the reserve cannot be held."""
        e, tau = self.e[k], self.tau[k]
        lo, hi, pieces = f
        nlo, nhi = lo - e, hi - e
        cap, smin = self.cap, self.smin
        if nhi < smin:
            return None
        if nlo >= cap:
            t = self._eval(f, lo) + tau
            return (cap, cap, [(cap, cap, t, -1, 0.0, 0.0, -1)])
        out = []
        for ya, yb, const, c, off, xs, born in pieces:
            a, b = ya - e, yb - e
            if b < smin or a > cap:
                continue
            out.append((max(a, smin), min(b, cap), const + tau, c, off + e, xs, born))
        if not out:
            return None
        nlo = max(nlo, smin)
        nhi = min(nhi, cap)
        return (nlo, nhi, out)

    def charge(self, f, v, label_id):
        """The function after the charger at node ``v`` (exact merge)."""
        lo, hi, pieces = f
        cap = self.cap
        if hi >= cap - self.ytol:
            return f
        c2 = v
        ch2 = self.ch[c2]
        out = []
        # running minimum of h = T - phi_c2 over monotone intervals
        tracking = True
        m = 0.0
        xm = lo
        flat_from = lo
        first = True
        for pc in pieces:
            ya, yb, const, c, off = pc[0], pc[1], pc[2], pc[3], pc[4]
            if c < 0:
                pts = [ya]
            else:
                pts = self._cross(c, off, c2, 0.0, ya, yb)
            hv = [self._val(pc, y) - ch2.phi(y) for y in pts]
            if first:
                m, xm, first = hv[0], pts[0], False
                tracking = True
                track_from = pts[0]
            for i in range(1, len(pts)):
                h0, h1 = hv[i - 1], hv[i]
                if tracking:
                    if h1 <= h0:
                        m, xm = h1, pts[i]
                        continue
                    # h rises: M stays at m from pts[i-1]
                    if pts[i - 1] > track_from:
                        out.append((track_from, pts[i - 1], const, c, off, pc[5], pc[6]))
                    tracking = False
                    m, xm = h0, pts[i - 1]
                    flat_from = pts[i - 1]
                else:
                    if h1 >= m:
                        continue
                    # h falls below m inside [pts[i-1], pts[i]] (monotone there): the
                    # crossing h(z) = m by regula falsi (Illinois), to the SoC tolerance
                    z = self._crossing(pc, ch2, m, pts[i - 1], pts[i], hv[i - 1] - m, h1 - m)
                    out.append((flat_from, z, m, c2, 0.0, xm, label_id))
                    tracking = True
                    track_from = z
                    m, xm = h1, pts[i]
            if tracking:
                if pts[-1] > track_from or (c < 0):
                    out.append((track_from, pts[-1], const, c, off, pc[5], pc[6]))
                track_from = pts[-1]
        # beyond hi: charge here from the running minimum
        if tracking:
            flat_from = hi
            m = self._eval(f, hi) - ch2.phi(hi)
            xm = hi
        out.append((flat_from, cap, m, c2, 0.0, xm, label_id))
        # drop degenerate pieces (keep at least the last)
        clean = [pc for pc in out if pc[1] > pc[0] + self.ytol]
        if not clean:
            clean = [out[-1]]
        return (lo, cap, clean)

    def _crossing(self, pc, ch2, m, a, b, fa, fb):
        """``z`` in ``[a, b]`` with ``T_pc(z) - phi_2(z) = m``, given ``fa > 0 >= fb`` (the
        values less ``m`` at the ends; monotone in between)."""
        side = 0
        for _ in range(100):
            if b - a <= self.ytol:
                break
            z = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
            if not a < z < b:
                z = 0.5 * (a + b)
            fz = self._val(pc, z) - ch2.phi(z) - m
            if fz > 0.0:
                a, fa = z, fz
                if side == -1:
                    fb *= 0.5
                side = -1
            else:
                b, fb = z, fz
                if side == 1:
                    fa *= 0.5
                side = 1
            if abs(fz) <= 1e-11 * (1.0 + abs(m)):
                return z
        return b

    def dominates(self, fa, fb):
        """``fa`` reaches every (time, SoC) of ``fb`` no later and with no less SoC."""
        lo_a, hi_a, pa = fa
        lo_b, hi_b, pb = fb
        tt = 1e-9
        if hi_a < hi_b - self.ytol:
            return False
        ta = self._eval(fa, max(lo_a, lo_b))
        if ta > self._eval(fb, lo_b) + tt:
            return False
        start = max(lo_a, lo_b)
        if start >= hi_b:
            return True
        # quick decisions at the ends of b's range, then the exact check
        ta_top = self._eval(fa, hi_b)
        if ta_top > self._eval(fb, hi_b) + tt:
            return False
        if ta_top <= self._eval(fb, start):
            return True  # a holds b's top SoC before b's earliest time
        # on [start, hi_b]: T_b - T_a >= 0, checked at the points between which it is monotone
        for qb in pb:
            ya, yb = max(qb[0], start), qb[1]
            if yb <= ya:
                continue
            for qa in pa:
                a, b = max(ya, qa[0]), min(yb, qa[1])
                if b < a:
                    continue
                if qa[3] < 0 or qb[3] < 0:
                    pts = [a, b]
                else:
                    pts = self._cross(qa[3], qa[4], qb[3], qb[4], a, b)
                for y in pts:
                    if self._val(qa, y) > self._val(qb, y) + tt:
                        return False
        return True

    # ------------------------------------------------------------------ search
    def run(self):
        """Search; returns the best destination label id or None (no feasible walk)."""
        n = len(self.ttg)
        self.F, self.parent, self.edge, self.node, self.depth = [], [], [], [], []
        alive = []
        at_node = [[] for _ in range(n)]
        heap = []
        best_t, best_lab = _INF, -1

        def add(f, parent, edge, v, depth):
            nonlocal best_t, best_lab
            lid = len(self.F)
            # charging keeps lo and T(lo), hence the key: prune before merging
            lo = f[0]
            t_lo = self._eval(f, lo)
            key = t_lo + self.ttg[v] + max(0.0, self.need[v] - lo) * self.kfast
            if key >= best_t - 1e-9 * (1.0 + best_t) or self.ttg[v] == _INF:
                return
            if self.ch[v] is not None:
                # a label that dominates f before the merge dominates its merge too (the
                # labels kept here are merged already, and merging preserves dominance)
                for j in at_node[v]:
                    if alive[j] and self.dominates(self.F[j], f):
                        return
                f = self.charge(f, v, lid)
            for j in at_node[v]:
                if alive[j] and self.dominates(self.F[j], f):
                    return
            for j in at_node[v]:
                if alive[j] and self.dominates(f, self.F[j]):
                    alive[j] = False
            self.F.append(f)
            self.parent.append(parent)
            self.edge.append(edge)
            self.node.append(v)
            self.depth.append(depth)
            alive.append(True)
            at_node[v] = [j for j in at_node[v] if alive[j]]
            at_node[v].append(lid)
            self.n_labels += 1
            if v == self.d:
                if t_lo < best_t:
                    best_t, best_lab = t_lo, lid
                return
            heapq.heappush(heap, (key, lid))

        s0 = self.s0
        add((s0, s0, [(s0, s0, 0.0, -1, 0.0, 0.0, -1)]), -1, -1, self.o, 0)
        while heap:
            key, lid = heapq.heappop(heap)
            if key >= best_t - 1e-9 * (1.0 + best_t):
                break
            if not alive[lid]:
                continue
            self.n_pop += 1
            if self.n_labels > MAX_PROFILE_LABELS:
                self.overflow = True
                break
            f = self.F[lid]
            v = self.node[lid]
            dep = self.depth[lid] + 1
            for i in range(self.out_indptr[v], self.out_indptr[v + 1]):
                k = self.out_edges[i]
                g = self.drive(f, k)
                if g is not None:
                    add(g, lid, k, self.target[k], dep)
        self.best_time_s = best_t
        return best_lab if best_lab >= 0 else None

    def walk_of(self, lab):
        """Edges and stops ``{walk position: departure SoC [Wh]}`` of a destination label."""
        edges, stops = [], {}
        y = self.F[lab][0]
        j = lab
        while j >= 0:
            f = self.F[j]
            pc = self._piece_at(f, y)
            if pc[6] == j and pc[3] >= 0:
                stops[self.depth[j]] = y
                y = pc[5]
            p = self.parent[j]
            if p >= 0:
                k = self.edge[j]
                edges.append(k)
                lo_p, hi_p = self.F[p][0], self.F[p][1]
                y = min(max(y + self.e[k], lo_p), hi_p)
            j = p
        edges.reverse()
        return edges, stops
