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
* a charger ``c2`` merges its charging function exactly (also when the function already
  reaches the cap: after regeneration refilled a charged battery, a faster charger here still
  makes the SoCs below the cap sooner):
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
  charger changes nothing), so both tests run before a charger's merge. The work is lazy: a
  label is queued with its key as soon as an edge is driven, and merged and compared with the
  settled labels of its node only when it leaves the queue, so labels whose key reaches the
  best arrival are never merged or compared; an edge is not even driven when a lower bound of
  the key it would give (``T(lo) + tau + ...`` at ``lo - e``: ``T`` rises at least at the
  fastest rate where the reserve cuts it) reaches the best arrival. Every function carries
  ``T(lo)`` and ``T(hi)``, and two pieces of one curve, or of two curves whose powers do not
  meet on the interval, are compared at the interval's ends only (their difference is
  monotone there).

Should the search queue more than :data:`MAX_PROFILE_LABELS` labels, ``overflow`` is set and
:func:`planner.search.plan` answers with its label search instead, without claiming
exactness.

No SoC grid, no gap bound: the least time over all walks, with any mix of constant and curved
chargers. :meth:`ProfileSearch.run_energy` answers the energy objective the same way: every SoC
of a label has drawn the same energy (a drive keeps the SoCs below the cap and drops those above
it, and where even ``lo`` meets the cap the label collapses to that point), so a label carries
one figure; dominance also asks for no more energy, and labels leave the queue in lexicographic
order of (energy bound, time key): least energy, then least time among walks of that energy.
:func:`walk_charging` runs the same search on one fixed walk (a path network of its
positions): the least-time charging amounts on that walk, used by the energy objective's
tie-break on time should :meth:`ProfileSearch.run_energy` meet its label limit. The chosen walk
is read back (the SoC at the destination is ``lo``; each charging piece records where its
charge began) and :func:`planner.search.simulate_walk` replays it, the source of every reported
number.
"""

from __future__ import annotations

import heapq
import math
from bisect import bisect_right

import numpy as np

from . import budget

__all__ = ["ProfileSearch", "MAX_PROFILE_LABELS", "walk_charging"]

MAX_PROFILE_LABELS = 2_000_000
_INF = math.inf


class _Charger:
    """Fast scalar power and ``phi`` of one :class:`~planner.energy.ChargeCurve`.

    ``cid`` names the curve (chargers with equal curves share it) and ``monotone`` says the
    power is non-increasing in SoC, as the query model requires: then, for two pieces of the
    same curve, ``phi(y + off_b) - phi(y + off_a)`` is monotone in ``y`` (its derivative
    ``3600/P(y + off_b) - 3600/P(y + off_a)`` keeps the sign of ``off_b - off_a``).
    """

    __slots__ = (
        "constant",
        "rate",
        "s",
        "p",
        "phi_at",
        "slope",
        "inv",
        "n",
        "cid",
        "monotone",
        "pw",
    )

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
        self.monotone = all(b <= a for a, b in zip(self.p, self.p[1:], strict=False))
        self.cid = -1

    def key(self):
        """What makes two chargers' curves equal (power per SoC)."""
        return (self.constant, self.rate, tuple(self.s), tuple(self.p))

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


def _phi_function(c):
    """``c.phi`` as a closure over local tables (the same arithmetic, fewer lookups)."""
    if c.constant:
        rate = c.rate

        def phi_constant(x):
            return x * rate

        return phi_constant
    s, p, phi_at, slope, inv = c.s, c.p, c.phi_at, c.slope, c.inv
    s_first, s_last, inv_first, inv_last, phi_last = s[0], s[-1], inv[0], inv[-1], phi_at[-1]
    log1p = math.log1p

    def phi_curve(x):
        if x <= s_first:
            return x * inv_first
        if x >= s_last:
            return phi_last + (x - s_last) * inv_last
        k = bisect_right(s, x) - 1
        b = slope[k]
        dx = x - s[k]
        pa = p[k]
        if b == 0.0 or abs(b) * dx < 1e-12 * pa:
            return phi_at[k] + dx * inv[k]
        return phi_at[k] + 3600.0 * log1p(b * dx / pa) / b

    return phi_curve


def _power_function(c):
    """``c.power`` as a closure over local tables (the same arithmetic)."""
    if c.constant:
        p0 = c.p[0]

        def power_constant(x):
            return p0

        return power_constant
    s, p, slope = c.s, c.p, c.slope
    s_first, s_last, p_first, p_last = s[0], s[-1], p[0], p[-1]

    def power_curve(x):
        if x <= s_first:
            return p_first
        if x >= s_last:
            return p_last
        k = bisect_right(s, x) - 1
        return p[k] + slope[k] * (x - s[k])

    return power_curve


def _charger_tables(chargers):
    """Per node: the :class:`_Charger` (or None) and its ``phi``; equal curves share a ``cid``
    (only for non-increasing powers, for which the monotone-difference shortcut holds)."""
    made = {}  # id(ChargeCurve) -> (_Charger, phi): a layered network repeats its curves
    ids = {}
    ch, phis = [], []
    for i, cc in enumerate(chargers):
        if cc is None:
            ch.append(None)
            phis.append(None)
            continue
        hit = made.get(id(cc))
        if hit is None:
            if len(made) & 4095 == 4095:
                budget.check()
            c = _Charger(cc)
            c.pw = _power_function(c)
            if c.monotone:
                c.cid = ids.setdefault(c.key(), len(ids))
            hit = made[id(cc)] = (c, _phi_function(c))
        ch.append(hit[0])
        phis.append(hit[1])
        if i & 65535 == 65535:
            budget.check()
    return ch, phis


# A piece: (ya, yb, const, c, off, xs, born): T(y) = const + phi_c(y + off) on [ya, yb]; c = -1
# a point (T = const); ``born`` the label whose charge created it, ``xs`` that charge's start
# SoC. A function: (lo, hi, pieces, T(lo), T(hi)) with pieces sorted and adjacent.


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
        Labels settled (kept after the dominance tests, destination arrivals included) and
        labels expanded.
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
            ch, phis = _charger_tables(chargers)
            tables = (
                energy_wh.tolist(),
                time_s.tolist(),
                net.out_indptr.tolist(),
                net.out_edges.tolist(),
                net.edge_target.tolist(),
                ch,
                phis,
                max((max(c.p) for c in ch if c is not None), default=0.0),
            )
            hit = (energy_wh, time_s, chargers, tables)
            if len(cache) < 10_000:
                cache[key] = hit
        self.e, self.tau, self.out_indptr, self.out_edges, self.target = hit[3][:5]
        self.ch, self.phis, pmax = hit[3][5:]
        C = battery.capacity_wh
        self.C = C
        self.cap = battery.soc_max * C
        self.smin = battery.soc_min * C
        self.s0 = battery.soc_initial * C
        self.o, self.d = int(o), int(d)
        self.ttg = time_to_go.tolist()
        self.need = (self.smin + energy_to_go).tolist()
        self.etg = energy_to_go.tolist()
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
        return pc[2] + self.phis[c](y + pc[4])

    def _eval(self, f, y):
        # pieces are few: a linear scan
        for pc in f[2]:
            if y <= pc[1]:
                break
        c = pc[3]
        if c < 0:
            return pc[2]
        return pc[2] + self.phis[c](y + pc[4])

    def _piece_at(self, f, y):
        for pc in f[2]:
            if y <= pc[1] + self.ytol:
                return pc
        return f[2][-1]

    def _cross(self, c1, off1, c2, off2, a, b, scan=False):
        """Points of ``[a, b]`` (the ends included, sorted) between which
        ``P_c1(y + off1) - P_c2(y + off2)`` keeps its sign (or is zero): the difference of the
        two ``phi`` is monotone between them. The powers are linear between breakpoints, so
        a sign change is a breakpoint or the root of a linear function; two pieces of one
        non-increasing curve differ monotonically throughout (:class:`_Charger`). With
        ``scan``, no such shortcut: every breakpoint where the powers are equal is kept too."""
        ch1 = self.ch[c1] if c1 >= 0 else None
        ch2 = self.ch[c2] if c2 >= 0 else None
        if ch1 is None or ch2 is None or (ch1.constant and ch2.constant):
            return [a, b]
        if ch1.cid >= 0 and ch1.cid == ch2.cid and not scan:
            return [a, b]
        # non-increasing powers: if one power stays above the other over [a, b], the
        # difference keeps its sign (four evaluations instead of a scan of the breakpoints);
        # a scan is skipped only if they never meet
        pw1, pw2 = ch1.pw, ch2.pw
        if ch1.monotone and ch2.monotone:
            p1a, p1b = pw1(a + off1), pw1(b + off1)
            p2a, p2b = pw2(a + off2), pw2(b + off2)
            if p1b > p2a or p2b > p1a or (not scan and (p1b == p2a or p2b == p1a)):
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
        prev_d = pw1(a + off1) - pw2(a + off2)
        for y in pts[1:]:
            dcur = pw1(y + off1) - pw2(y + off2)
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
        lo, hi, pieces, t_lo, t_hi = f
        nlo, nhi = lo - e, hi - e
        cap, smin = self.cap, self.smin
        if nhi < smin:
            return None
        if nlo >= cap:
            t = t_lo + tau
            return (cap, cap, [(cap, cap, t, -1, 0.0, 0.0, -1)], t, t)
        if len(pieces) == 1:
            ya, yb, const, c, off, xs, born = pieces[0]
            a, b = ya - e, yb - e
            if b < smin or a > cap:
                return None
            out = [
                (a if a > smin else smin, b if b < cap else cap, const + tau, c, off + e, xs, born)
            ]
        else:
            out = []
            for ya, yb, const, c, off, xs, born in pieces:
                a, b = ya - e, yb - e
                if b < smin or a > cap:
                    continue
                a = a if a > smin else smin
                out.append((a, b if b < cap else cap, const + tau, c, off + e, xs, born))
            if not out:
                return None
        g_lo = nlo if nlo >= smin else smin
        g_hi = nhi if nhi <= cap else cap
        # the shifted ends keep their values; a clipped end is evaluated
        if nlo >= smin:
            g_tlo = t_lo + tau
        else:
            pc = out[0]
            g_tlo = pc[2] if pc[3] < 0 else pc[2] + self.phis[pc[3]](g_lo + pc[4])
        if nhi <= cap:
            g_thi = t_hi + tau
        else:
            pc = out[-1]
            g_thi = pc[2] if pc[3] < 0 else pc[2] + self.phis[pc[3]](g_hi + pc[4])
        return (g_lo, g_hi, out, g_tlo, g_thi)

    def charge(self, f, v, label_id):
        """The function after the charger at node ``v`` (exact merge)."""
        lo, hi, pieces, t_lo, t_hi = f
        cap = self.cap
        if lo >= cap - self.ytol:
            return f  # a point at the cap: nothing to charge
        c2 = v
        phi2 = self.phis[c2]
        phis = self.phis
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
                hv = [const - phi2(ya)]
            else:
                # every point where the marginal powers change order, or are equal: where h
                # is flat the walk keeps its earlier charge (the tie goes to charging early)
                pts = self._cross(c, off, c2, 0.0, ya, yb, scan=True)
                phic = phis[c]
                hv = [const + phic(y + off) - phi2(y) for y in pts]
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
                    z = self._crossing(pc, phi2, m, pts[i - 1], pts[i], hv[i - 1] - m, h1 - m)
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
            m = t_hi - phi2(hi)
            xm = hi
        out.append((flat_from, cap, m, c2, 0.0, xm, label_id))
        # drop degenerate pieces (keep at least the last)
        ytol = self.ytol
        clean = [pc for pc in out if pc[1] > pc[0] + ytol]
        if not clean:
            clean = [out[-1]]
        g = (lo, cap, clean, 0.0, 0.0)
        return (lo, cap, clean, self._eval(g, lo), self._eval(g, cap))

    def _crossing(self, pc, phi2, m, a, b, fa, fb):
        """``z`` in ``[a, b]`` with ``T_pc(z) - phi_2(z) = m``, given ``fa > 0 >= fb`` (the
        values less ``m`` at the ends; monotone in between)."""
        side = 0
        for _ in range(100):
            if b - a <= self.ytol:
                break
            z = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
            if not a < z < b:
                z = 0.5 * (a + b)
            fz = self._val(pc, z) - phi2(z) - m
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
        lo_a, hi_a, pa, tlo_a, thi_a = fa
        lo_b, hi_b, pb, tlo_b, thi_b = fb
        tt = 1e-9
        if hi_a < hi_b - self.ytol:
            return False
        if lo_a >= lo_b:
            start, ta = lo_a, tlo_a
        else:
            start, ta = lo_b, self._eval(fa, lo_b)
        if ta > tlo_b + tt:
            return False
        if start >= hi_b:
            return True
        # quick decisions at the ends of b's range, then the exact check
        ta_top = thi_a if hi_b == hi_a else self._eval(fa, hi_b)
        if ta_top > thi_b + tt:
            return False
        if ta_top <= (tlo_b if start == lo_b else self._eval(fb, start)):
            return True  # a holds b's top SoC before b's earliest time
        # on [start, hi_b]: T_b - T_a >= 0, checked at the points between which it is monotone
        phis, chs = self.phis, self.ch
        for qb in pb:
            ya, yb = max(qb[0], start), qb[1]
            if yb <= ya:
                continue
            cb, offb, kb = qb[3], qb[4], qb[2]
            for qa in pa:
                a, b = max(ya, qa[0]), min(yb, qa[1])
                if b < a:
                    continue
                ca, offa, ka = qa[3], qa[4], qa[2]
                # both ends first; both functions rise, so T_a(b) <= T_b(a) settles the pair
                va_a = ka if ca < 0 else ka + phis[ca](a + offa)
                vb_a = kb if cb < 0 else kb + phis[cb](a + offb)
                if va_a > vb_a + tt:
                    return False
                va_b = ka if ca < 0 else ka + phis[ca](b + offa)
                vb_b = kb if cb < 0 else kb + phis[cb](b + offb)
                if va_b > vb_b + tt:
                    return False
                if va_b <= vb_a + tt or ca < 0 or cb < 0:
                    continue
                if chs[ca].cid >= 0 and chs[ca].cid == chs[cb].cid:
                    continue  # one curve: T_b - T_a is monotone, its ends decide
                pts = self._cross(ca, offa, cb, offb, a, b)
                for i in range(1, len(pts) - 1):
                    y = pts[i]
                    if ka + phis[ca](y + offa) > kb + phis[cb](y + offb) + tt:
                        return False
        return True

    # ------------------------------------------------------------------ search
    def run(self):
        """Least time; returns the best destination label id or None (no feasible walk).

        Labels leave the queue in order of their time key (``T(lo)`` plus the time to go and
        the fastest charging of the energy still lacking, a lower bound on any completion):
        the first arrival popped is the least ``T(lo)``.
        """
        return self._search(by_energy=False)

    def run_energy(self):
        """Least energy drawn, ties broken by least time; returns the best destination label
        id or None (no feasible walk).

        Every SoC of a label's function has drawn the same energy (``s_start - s + charged =
        the edges' energies plus the regeneration lost at the cap``): a drive keeps SoCs below
        the cap and drops those above it (the one reaching the cap exactly is no later), and
        where even ``lo`` meets the cap the label collapses to that point, so a label carries
        one figure ``E`` [Wh]. A label dominates another at its node if it has drawn no more
        (within ``1e-9 C``) and dominates its function. Labels leave the queue in
        lexicographic order of ``(E + energy_to_go, time key)``, both lower bounds on any
        completion: the first arrival popped has the least energy ``E*``, and the search ends
        when no open key has ``E`` within the tolerance of ``E*`` and a time key below the best
        arrival's ``T(lo)``.
        """
        return self._search(by_energy=True)

    def _search(self, by_energy):
        """The label-setting loop of :meth:`run` and :meth:`run_energy`.

        Without ``by_energy`` every label ranks and dominates as if it had drawn nothing
        (energy key 0, tolerance infinite), so the queue is ordered by the time key alone.
        """
        self.F, self.parent, self.edge, self.node, self.depth = [], [], [], [], []
        self.E = []
        F, parent, edge_of, drawn = self.F, self.parent, self.edge, self.E
        node_of, depth_of = self.node, self.depth
        at_node = {}  # node -> ids of its live (settled) labels
        heap = []
        best_t, best_lab, best_e = _INF, -1, _INF
        tol_e = 1e-9 * self.C if by_energy else _INF
        ttg, need, kfast, chs, d = self.ttg, self.need, self.kfast, self.ch, self.d
        etg = self.etg
        dominates = self.dominates
        drive, e, tau, indptr, out_edges, target = (
            self.drive,
            self.e,
            self.tau,
            self.out_indptr,
            self.out_edges,
            self.target,
        )
        smin, cap = self.smin, self.cap
        seq = 0  # labels queued
        popped = 0
        s0 = self.s0
        f0 = (s0, s0, [(s0, s0, 0.0, -1, 0.0, 0.0, -1)], 0.0, 0.0)
        lack = need[self.o] - s0
        if ttg[self.o] < _INF:
            key0 = ttg[self.o] + (lack * kfast if lack > 0.0 else 0.0)
            heap.append((etg[self.o] if by_energy else 0.0, key0, 0, f0, 0.0, -1, -1, self.o, 0))
        thr = _INF  # time keys at or above it cannot beat the best arrival
        while heap:
            ke, kt, _s, f, ef, par, edge, v, depth = heapq.heappop(heap)
            if best_lab >= 0:
                if ke > best_e + tol_e:
                    break
                if kt >= thr:
                    if by_energy:
                        continue
                    break  # by time alone, every key still queued is as late
            popped += 1
            if popped & 255 == 0:
                budget.check()
            if seq > MAX_PROFILE_LABELS:
                self.overflow = True
                break
            lid = len(F)
            if v == d:
                F.append(f)
                parent.append(par)
                edge_of.append(edge)
                node_of.append(v)
                depth_of.append(depth)
                drawn.append(ef)
                self.n_labels += 1
                if best_lab < 0:
                    best_e = ef
                best_t, best_lab = f[3], lid
                thr = best_t - 1e-9 * (1.0 + best_t)
                continue
            # a queued label is merged and compared only now: one whose key reaches the best
            # arrival never is
            here = at_node.get(v, ())
            dominated = False
            if chs[v] is not None:
                # a label that dominates f before the merge dominates its merge too (the
                # labels kept here are merged already, and merging preserves dominance)
                for j in here:
                    if drawn[j] <= ef + tol_e and dominates(F[j], f):
                        dominated = True
                        break
                if dominated:
                    continue
                f = self.charge(f, v, lid)
            for j in here:
                if drawn[j] <= ef + tol_e and dominates(F[j], f):
                    dominated = True
                    break
            if dominated:
                continue
            kept = [j for j in here if not (ef <= drawn[j] + tol_e and dominates(f, F[j]))]
            kept.append(lid)
            at_node[v] = kept
            F.append(f)
            parent.append(par)
            edge_of.append(edge)
            node_of.append(v)
            depth_of.append(depth)
            drawn.append(ef)
            self.n_labels += 1
            self.n_pop += 1
            dep = depth + 1
            lo, hi, t_lo = f[0], f[1], f[3]
            for i in range(indptr[v], indptr[v + 1]):
                k = out_edges[i]
                ek = e[k]
                if hi - ek < smin:
                    continue  # the reserve cannot be held on this edge
                w = target[k]
                if by_energy:
                    # the energy drawn on the edge: all of it, or, where even lo meets the
                    # cap, down to the cap
                    eg = ef + (lo - cap if lo - ek >= cap else ek)
                    kge = eg + etg[w]
                    if kge > best_e + tol_e:
                        continue
                else:
                    eg = kge = 0.0
                # a lower bound of the time key of the driven label (T rises at least at the
                # fastest charging rate where the reserve cuts it): skip before driving
                lack = need[w] - (lo - ek)
                pre = t_lo + tau[k] + ttg[w] + (lack * kfast if lack > 0.0 else 0.0)
                if pre >= thr:
                    continue
                g = drive(f, k)
                if g is None:
                    continue
                lack = need[w] - g[0]
                gkey = g[3] + ttg[w] + (lack * kfast if lack > 0.0 else 0.0)
                if gkey >= thr:
                    continue
                seq += 1
                heapq.heappush(heap, (kge, gkey, seq, g, eg, lid, k, w, dep))
        self.best_time_s = best_t
        self.best_energy_wh = best_e if by_energy else None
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


class _WalkNetwork:
    """A walk as a path network: node ``i`` is walk position ``i``, edge ``i`` runs from
    ``i`` to ``i + 1``."""

    def __init__(self, n_edges):
        self.out_indptr = np.concatenate([np.arange(n_edges + 1), [n_edges]])
        self.out_edges = np.arange(n_edges)
        self.edge_target = np.arange(1, n_edges + 1)
        self._cache = {}

    def cache(self):
        return self._cache


def walk_charging(energy_wh, time_s, chargers, battery, edges, node_of_position):
    """The least-time charging on one fixed walk (charging function propagation along it).

    Parameters
    ----------
    energy_wh, time_s : numpy.ndarray
        Per-edge energy [Wh] and time [s] of the network.
    chargers : list
        Per-node :class:`~planner.energy.ChargeCurve` or None.
    battery : Battery
    edges : sequence of int
        Edge indices of the walk.
    node_of_position : sequence of int
        The node at each walk position (``len(edges) + 1`` of them).

    Returns
    -------
    dict or None
        Walk position -> departure SoC [Wh] of the least-time charging over every choice of
        charging amounts on this walk (exact), or None when no choice holds the reserve or the
        search met its label limit.
    """
    m = len(edges)
    if m == 0:
        return {}
    idx = np.asarray(edges, dtype=np.int64)
    e = np.asarray(energy_wh, dtype=float)[idx]
    tau = np.asarray(time_s, dtype=float)[idx]
    ch = [chargers[int(node_of_position[i])] for i in range(m)] + [None]
    # lower bounds to the walk's end: its drive time and its summed energy (the cap only adds)
    time_to_go = np.concatenate([np.cumsum(tau[::-1])[::-1], [0.0]])
    energy_to_go = np.concatenate([np.cumsum(e[::-1])[::-1], [0.0]])
    ps = ProfileSearch(_WalkNetwork(m), e, tau, ch, battery, 0, m, time_to_go, energy_to_go)
    lab = ps.run()
    if lab is None or ps.overflow:
        return None
    _edges, stops = ps.walk_of(lab)
    return stops
