"""Compiled label search (numba): the same algorithm as the Python reference engine of
:mod:`planner.search` (``engine="python"``, :class:`planner.search.LabelSearch`; the algorithm
is described in the module docstring of ``planner/search.py``), with labels as rows of one float
array.

The columns of the label table and of the stop table (committed stops, a persistent linked
list) are named in :mod:`planner.label_table`, which :mod:`planner.search` reads the walk back
with. This module imports nothing else of the planner.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .label_table import (
    COMPLETION_ENERGY_TREE,
    COMPLETION_LABEL,
    COMPLETION_NONE,
    COMPLETION_TIME_TREE,
    LABEL_CHARGER,
    LABEL_CHARGER_ARRIVAL,
    LABEL_CHARGER_DEPARTURE,
    LABEL_CHARGER_POS,
    LABEL_COLUMNS,
    LABEL_DEPTH,
    LABEL_DRAWN,
    LABEL_EDGE,
    LABEL_NEXT_AT_NODE,
    LABEL_NODE,
    LABEL_PARENT,
    LABEL_SLACK,
    LABEL_SOC,
    LABEL_STOP_HEAD,
    LABEL_TIME,
    STOP_ARRIVAL,
    STOP_COLUMNS,
    STOP_DEPARTURE,
    STOP_NODE,
    STOP_PARENT,
    STOP_POS,
)

INF = np.inf


@njit(cache=True, nogil=True)
def _seg(ch_s, ch_p, k, x0, x1):
    s0 = ch_s[k]
    s1 = ch_s[k + 1]
    p0 = ch_p[k]
    p1 = ch_p[k + 1]
    slope = (p1 - p0) / (s1 - s0)
    pa = p0 + slope * (x0 - s0)
    if abs(slope) * (x1 - x0) < 1e-12 * pa:
        return (x1 - x0) * 3600.0 / pa
    pb = p0 + slope * (x1 - s0)
    return 3600.0 * math.log(pb / pa) / slope


@njit(cache=True, nogil=True)
def _phi(cid, s, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi):
    if ch_const[cid]:
        return s * 3600.0 / ch_pw[cid]
    a = ch_ptr[cid]
    b = ch_ptr[cid + 1]
    if s <= ch_s[a]:
        return s * 3600.0 / ch_p[a]
    if s >= ch_s[b - 1]:
        return ch_phi[b - 1] + (s - ch_s[b - 1]) * 3600.0 / ch_p[b - 1]
    k = a
    while ch_s[k + 1] <= s:
        k += 1
    return ch_phi[k] + _seg(ch_s, ch_p, k, ch_s[k], s)


@njit(cache=True, nogil=True)
def _ctime(cid, a, b, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi):
    if b <= a:
        return 0.0
    if ch_const[cid]:
        return (b - a) * 3600.0 / ch_pw[cid]
    return _phi(cid, b, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi) - _phi(
        cid, a, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi
    )


@njit(cache=True, nogil=True)
def _power(cid, s, ch_const, ch_pw, ch_ptr, ch_s, ch_p):
    if ch_const[cid]:
        return ch_pw[cid]
    a = ch_ptr[cid]
    b = ch_ptr[cid + 1]
    if s <= ch_s[a]:
        return ch_p[a]
    if s >= ch_s[b - 1]:
        return ch_p[b - 1]
    k = a
    while ch_s[k + 1] <= s:
        k += 1
    f = (s - ch_s[k]) / (ch_s[k + 1] - ch_s[k])
    return ch_p[k] + f * (ch_p[k + 1] - ch_p[k])


@njit(cache=True, nogil=True)
def _dominates(L, a, b, energy_obj, tolE, node_cid, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi):
    ta = L[a, LABEL_TIME]
    Da = L[a, LABEL_DRAWN]
    sa = L[a, LABEL_SOC]
    ua = int(L[a, LABEL_CHARGER])
    uya = L[a, LABEL_CHARGER_DEPARTURE]
    ra = L[a, LABEL_SLACK]
    tb = L[b, LABEL_TIME]
    Db = L[b, LABEL_DRAWN]
    sb = L[b, LABEL_SOC]
    ub = int(L[b, LABEL_CHARGER])
    uyb = L[b, LABEL_CHARGER_DEPARTURE]
    rb = L[b, LABEL_SLACK]
    tol = 1e-9
    if sa + ra < sb + rb - tol:
        return False
    d0 = sb - sa
    c0 = 0.0
    if d0 > 0.0:
        if ua < 0 or d0 > ra + tol:
            return False
        c0 = _ctime(
            node_cid[ua], uya, uya + min(d0, ra), ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi
        )
    if energy_obj:
        excess = max(0.0, sa - sb)
        if Da + excess < Db - tolE:
            return True
        if Da + excess > Db + tolE:
            return False
    if ta + c0 > tb + tol:
        return False
    if rb <= tol:
        return True
    if ua < 0:
        return True
    if ua == ub and sa >= sb and uya <= uyb + tol:
        # same charger, a no higher on its convex charging-time curve and needing no more
        return True
    ca = node_cid[ua]
    cb = node_cid[ub]
    if ch_const[ca]:
        sup_a = 3600.0 / ch_pw[ca]
    else:
        sup_a = 3600.0 / _power(ca, uya + ra, ch_const, ch_pw, ch_ptr, ch_s, ch_p)
    if ch_const[cb]:
        inf_b = 3600.0 / ch_pw[cb]
    else:
        inf_b = 3600.0 / _power(cb, uyb, ch_const, ch_pw, ch_ptr, ch_s, ch_p)
    if sup_a <= inf_b:
        return True
    xa = max(0.0, sb + rb - sa)
    if xa > ra + tol:
        return False
    if ch_const[ca] and ch_const[cb]:
        lhs = ta + _ctime(ca, uya, uya + min(xa, ra), ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi)
        rhs = tb + _ctime(cb, uyb, uyb + rb, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi)
        return lhs <= rhs + tol
    return ta + c0 + (sup_a - inf_b) * rb <= tb + tol


@njit(cache=True, nogil=True)
def _grow2(A, need):
    if need < A.shape[0]:
        return A
    B = np.empty((max(need + 1, 2 * A.shape[0]), A.shape[1]))
    B[: A.shape[0]] = A
    return B


@njit(cache=True, nogil=True)
def _grow1(A, need):
    if need < A.shape[0]:
        return A
    B = np.zeros(max(need + 1, 2 * A.shape[0]), dtype=A.dtype)
    B[: A.shape[0]] = A
    return B


@njit(cache=True, nogil=True)
def label_search(
    n,
    out_indptr,
    out_edges,
    edge_target,
    e,
    tau,
    hT,
    hE,
    viaT,
    reqT,
    reqE,
    topE,
    totE,
    hE_t,
    neg,
    o,
    d,
    s0,
    smin,
    cap,
    eps,
    tolE,
    rate_min,
    energy_obj,
    node_cid,
    ch_const,
    ch_pw,
    ch_ptr,
    ch_s,
    ch_p,
    ch_phi,
    curve_splits,
    max_labels,
):
    """Best-first label search; returns the label table, the stop table and the best
    completion ``(label, delta, kind)`` with ``kind`` one of the ``COMPLETION_*`` codes of
    :mod:`planner.label_table`, and the counts of labels and expansions."""
    L = np.empty((1024, LABEL_COLUMNS))
    flags = np.zeros(1024, dtype=np.uint8)  # bit0 alive, bit1 closed
    S = np.empty((64, STOP_COLUMNS))
    nS = 0
    head = np.full(n, -1, dtype=np.int64)
    hk1 = np.empty(1024)
    hk2 = np.empty(1024)
    hv = np.empty(1024, dtype=np.int64)
    hsize = 0
    nL = 0
    best1 = INF
    best2 = INF
    best_lab = -1
    best_delta = 0.0
    best_kind = COMPLETION_NONE
    tmp = np.empty((curve_splits + 64, LABEL_COLUMNS))
    n_pop = 0
    overflow = False

    # the origin label, then the loop; arrivals are processed inline
    pend = np.empty((1, LABEL_COLUMNS))
    pend[0, LABEL_NODE] = o
    pend[0, LABEL_TIME] = 0.0
    pend[0, LABEL_DRAWN] = 0.0
    pend[0, LABEL_SOC] = s0
    pend[0, LABEL_CHARGER] = -1
    pend[0, LABEL_CHARGER_POS] = -1
    pend[0, LABEL_CHARGER_ARRIVAL] = 0.0
    pend[0, LABEL_CHARGER_DEPARTURE] = 0.0
    pend[0, LABEL_SLACK] = 0.0
    pend[0, LABEL_PARENT] = -1
    pend[0, LABEL_EDGE] = -1
    pend[0, LABEL_DEPTH] = 0
    pend[0, LABEL_STOP_HEAD] = -1
    first = True
    cur = -1
    j_edge = 0
    j_end = 0
    rec = np.empty(LABEL_COLUMNS)
    while True:
        if first:
            rec[:] = pend[0]
            first = False
        else:
            # next arrival: continue expanding the current label, or pop a new one
            got = False
            while not got:
                if cur >= 0 and j_edge < j_end:
                    k = out_edges[j_edge]
                    j_edge += 1
                    w = edge_target[k]
                    if hT[w] == INF:
                        continue
                    s = L[cur, LABEL_SOC]
                    r = L[cur, LABEL_SLACK]
                    u = int(L[cur, LABEL_CHARGER])
                    uy = L[cur, LABEL_CHARGER_DEPARTURE]
                    s1 = s - e[k]
                    if s1 > cap:
                        s1 = cap
                        r1 = 0.0
                    else:
                        r1 = r if r < cap - s1 else cap - s1
                    D1 = L[cur, LABEL_DRAWN] + (s - s1)
                    t1 = L[cur, LABEL_TIME] + tau[k]
                    uy1 = uy
                    if s1 < smin:
                        need = smin - s1 + eps
                        if u < 0 or need > r1:
                            continue
                        t1 += _ctime(
                            node_cid[u], uy, uy + need, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi
                        )
                        uy1 = uy + need
                        s1 += need
                        r1 -= need
                    rec[:] = L[cur]
                    rec[LABEL_NODE] = w
                    rec[LABEL_TIME] = t1
                    rec[LABEL_DRAWN] = D1
                    rec[LABEL_SOC] = s1
                    rec[LABEL_CHARGER_DEPARTURE] = uy1
                    rec[LABEL_SLACK] = r1
                    rec[LABEL_PARENT] = cur
                    rec[LABEL_EDGE] = k
                    rec[LABEL_DEPTH] = L[cur, LABEL_DEPTH] + 1
                    got = True
                else:
                    # pop
                    cur = -1
                    while hsize > 0:
                        k1 = hk1[0]
                        k2 = hk2[0]
                        lab = hv[0]
                        # heap pop
                        hsize -= 1
                        hk1[0] = hk1[hsize]
                        hk2[0] = hk2[hsize]
                        hv[0] = hv[hsize]
                        i = 0
                        while True:
                            l = 2 * i + 1
                            if l >= hsize:
                                break
                            c = l
                            rr = l + 1
                            if rr < hsize and (
                                hk1[rr] < hk1[l] or (hk1[rr] == hk1[l] and hk2[rr] < hk2[l])
                            ):
                                c = rr
                            if hk1[i] < hk1[c] or (hk1[i] == hk1[c] and hk2[i] <= hk2[c]):
                                break
                            hk1[c], hk1[i] = hk1[i], hk1[c]
                            hk2[c], hk2[i] = hk2[i], hk2[c]
                            hv[c], hv[i] = hv[i], hv[c]
                            i = c
                        if (flags[lab] & 1) == 0 or (flags[lab] & 2) != 0:
                            continue
                        if energy_obj:
                            if k1 > best1 + tolE:
                                hsize = 0
                                break
                            if k1 >= best1 - tolE and k2 >= best2:
                                continue
                        elif k1 >= best1:
                            hsize = 0
                            break
                        flags[lab] |= 2
                        n_pop += 1
                        cur = lab
                        v = int(L[lab, LABEL_NODE])
                        j_edge = out_indptr[v]
                        j_end = out_indptr[v + 1]
                        break
                    if cur < 0:
                        return (
                            L[:nL],
                            S[:nS],
                            best_lab,
                            best_delta,
                            best_kind,
                            nL,
                            n_pop,
                            overflow,
                        )
        # ---- arrival of rec at its node w
        w = int(rec[LABEL_NODE])
        nopt = 0
        cid_w = node_cid[w]
        if w != d and cid_w >= 0:
            # charger options
            u = int(rec[LABEL_CHARGER])
            t = rec[LABEL_TIME]
            s = rec[LABEL_SOC]
            depth = rec[LABEL_DEPTH]
            if u < 0:
                tmp[0] = rec
                tmp[0, LABEL_CHARGER] = w
                tmp[0, LABEL_CHARGER_POS] = depth
                tmp[0, LABEL_CHARGER_ARRIVAL] = s
                tmp[0, LABEL_CHARGER_DEPARTURE] = s
                tmp[0, LABEL_SLACK] = max(0.0, cap - s)
                nopt = 1
            else:
                cu = node_cid[u]
                both_const = ch_const[cu] and ch_const[cid_w]
                ua = rec[LABEL_CHARGER_ARRIVAL]
                uy = rec[LABEL_CHARGER_DEPARTURE]
                r = rec[LABEL_SLACK]
                stop_head = int(rec[LABEL_STOP_HEAD])
                if both_const and ch_pw[cu] <= ch_pw[cid_w]:
                    # commit u as it is, defer to w
                    sh = stop_head
                    if uy > ua + 1e-12:
                        if nS >= S.shape[0]:
                            S = _grow2(S, nS)
                        S[nS, STOP_PARENT] = stop_head
                        S[nS, STOP_POS] = rec[LABEL_CHARGER_POS]
                        S[nS, STOP_NODE] = u
                        S[nS, STOP_ARRIVAL] = ua
                        S[nS, STOP_DEPARTURE] = uy
                        sh = nS
                        nS += 1
                    tmp[0] = rec
                    tmp[0, LABEL_CHARGER] = w
                    tmp[0, LABEL_CHARGER_POS] = depth
                    tmp[0, LABEL_CHARGER_ARRIVAL] = s
                    tmp[0, LABEL_CHARGER_DEPARTURE] = s
                    tmp[0, LABEL_SLACK] = max(0.0, cap - s)
                    tmp[0, LABEL_STOP_HEAD] = sh
                    nopt = 1
                else:
                    tmp[0] = rec  # keep deferring to u
                    nopt = 1
                    # fills of u: x = 0 (curves only), fractions (curves only), all of r
                    nfill = 0
                    fills = np.empty(curve_splits + 32)
                    if not both_const:
                        fills[nfill] = 0.0
                        nfill += 1
                    # fill u up to its slack, then defer to w (the plain switch when no
                    # slack is left)
                    fills[nfill] = max(r, 0.0)
                    nfill += 1
                    if r > 1e-12 and not both_const:
                        # SoC here brought to a level of a fixed grid over the usable window
                        # (finite, so revisits cannot breed new SoC values forever)
                        for kk in range(1, curve_splits):
                            x = smin + (cap - smin) * kk / curve_splits - s
                            if 1e-12 < x < r - 1e-12:
                                fills[nfill] = x
                                nfill += 1
                    for fi in range(nfill):
                        x = fills[fi]
                        y = uy + x
                        sh = stop_head
                        if y > ua + 1e-12:
                            if nS >= S.shape[0]:
                                S = _grow2(S, nS)
                            S[nS, STOP_PARENT] = stop_head
                            S[nS, STOP_POS] = rec[LABEL_CHARGER_POS]
                            S[nS, STOP_NODE] = u
                            S[nS, STOP_ARRIVAL] = ua
                            S[nS, STOP_DEPARTURE] = y
                            sh = nS
                            nS += 1
                        s2 = s + x
                        tmp[nopt] = rec
                        tmp[nopt, LABEL_TIME] = t + _ctime(
                            cu, uy, y, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi
                        )
                        tmp[nopt, LABEL_SOC] = s2
                        tmp[nopt, LABEL_CHARGER] = w
                        tmp[nopt, LABEL_CHARGER_POS] = depth
                        tmp[nopt, LABEL_CHARGER_ARRIVAL] = s2
                        tmp[nopt, LABEL_CHARGER_DEPARTURE] = s2
                        tmp[nopt, LABEL_SLACK] = max(0.0, cap - s2)
                        tmp[nopt, LABEL_STOP_HEAD] = sh
                        nopt += 1
        else:
            tmp[0] = rec
            nopt = 1
        for oi in range(nopt):
            # ---- insert with dominance
            if nL >= L.shape[0]:
                L = _grow2(L, nL)
                flags = _grow1(flags, nL)
            if nL >= max_labels:
                overflow = True
                return L[:nL], S[:nS], best_lab, best_delta, best_kind, nL, n_pop, overflow
            lab = nL
            L[lab] = tmp[oi]
            nL += 1
            flags[lab] = 1
            dominated = False
            prev = -1
            j = head[w]
            while j >= 0:
                nxt = int(L[j, LABEL_NEXT_AT_NODE])
                if (flags[j] & 1) == 0:
                    # unlink dead
                    if prev < 0:
                        head[w] = nxt
                    else:
                        L[prev, LABEL_NEXT_AT_NODE] = nxt
                    j = nxt
                    continue
                if _dominates(
                    L,
                    j,
                    lab,
                    energy_obj,
                    tolE,
                    node_cid,
                    ch_const,
                    ch_pw,
                    ch_ptr,
                    ch_s,
                    ch_p,
                    ch_phi,
                ):
                    dominated = True
                    break
                if _dominates(
                    L,
                    lab,
                    j,
                    energy_obj,
                    tolE,
                    node_cid,
                    ch_const,
                    ch_pw,
                    ch_ptr,
                    ch_s,
                    ch_p,
                    ch_phi,
                ):
                    flags[j] = 0
                    if prev < 0:
                        head[w] = nxt
                    else:
                        L[prev, LABEL_NEXT_AT_NODE] = nxt
                    j = nxt
                    continue
                prev = j
                j = nxt
            if dominated:
                flags[lab] = 0
                continue
            L[lab, LABEL_NEXT_AT_NODE] = head[w]
            head[w] = lab
            t = L[lab, LABEL_TIME]
            Dl = L[lab, LABEL_DRAWN]
            s = L[lab, LABEL_SOC]
            u = int(L[lab, LABEL_CHARGER])
            uy = L[lab, LABEL_CHARGER_DEPARTURE]
            r = L[lab, LABEL_SLACK]
            # ---- destination
            if w == d:
                c1 = Dl if energy_obj else t
                c2 = t if energy_obj else 0.0
                if (not energy_obj and c1 < best1) or (
                    energy_obj and (c1 < best1 - tolE or (c1 <= best1 + tolE and c2 < best2))
                ):
                    best1 = c1
                    best2 = c2
                    best_lab = lab
                    best_delta = 0.0
                    best_kind = COMPLETION_LABEL
                if not neg:
                    flags[lab] |= 2
                    continue
            else:
                # ---- completion along the no-charge tree
                done_now = False
                if not energy_obj:
                    Rq = reqT[w]
                    if Rq < INF:
                        if s >= Rq:
                            c1 = t + hT[w]
                            if c1 < best1:
                                best1 = c1
                                best2 = 0.0
                                best_lab = lab
                                best_delta = 0.0
                                best_kind = COMPLETION_TIME_TREE
                            done_now = True
                        elif u >= 0 and s + r >= Rq + eps:
                            x = Rq - s + eps
                            c1 = (
                                t
                                + _ctime(
                                    node_cid[u],
                                    uy,
                                    uy + x,
                                    ch_const,
                                    ch_pw,
                                    ch_ptr,
                                    ch_s,
                                    ch_p,
                                    ch_phi,
                                )
                                + hT[w]
                            )
                            if c1 < best1:
                                best1 = c1
                                best2 = 0.0
                                best_lab = lab
                                best_delta = x
                                best_kind = COMPLETION_TIME_TREE
                elif not neg:
                    Rq = reqE[w]
                    top = topE[w]
                    if Rq < INF and Rq <= top:
                        if Rq <= s <= top:
                            c1 = Dl + totE[w]
                            c2 = t + hE_t[w]
                            if c1 < best1 - tolE or (c1 <= best1 + tolE and c2 < best2):
                                best1 = c1
                                best2 = c2
                                best_lab = lab
                                best_delta = 0.0
                                best_kind = COMPLETION_ENERGY_TREE
                            done_now = True
                        elif u >= 0 and s < Rq and s + r >= Rq + eps and Rq + eps <= top:
                            x = Rq - s + eps
                            c1 = Dl + totE[w]
                            c2 = (
                                t
                                + _ctime(
                                    node_cid[u],
                                    uy,
                                    uy + x,
                                    ch_const,
                                    ch_pw,
                                    ch_ptr,
                                    ch_s,
                                    ch_p,
                                    ch_phi,
                                )
                                + hE_t[w]
                            )
                            if c1 < best1 - tolE or (c1 <= best1 + tolE and c2 < best2):
                                best1 = c1
                                best2 = c2
                                best_lab = lab
                                best_delta = x
                                best_kind = COMPLETION_ENERGY_TREE
                if done_now:
                    flags[lab] |= 2
                    continue
            # ---- key and push
            deficit = smin + hE[w] - s
            if deficit > 0.0:
                lbc = deficit * rate_min
                go = viaT[w] if deficit > r else hT[w]
            else:
                lbc = 0.0
                go = hT[w]
            if energy_obj:
                k1 = Dl + hE[w]
                k2 = t + go + lbc
            else:
                k1 = t + go + lbc
                k2 = 0.0
            if k1 == INF or k2 == INF:
                continue
            if best_kind != COMPLETION_NONE:
                if energy_obj:
                    if not (k1 < best1 - tolE or (k1 <= best1 + tolE and k2 < best2)):
                        continue
                elif k1 >= best1:
                    continue
            if hsize >= hk1.shape[0]:
                hk1 = _grow1(hk1, hsize)
                hk2 = _grow1(hk2, hsize)
                hv = _grow1(hv, hsize)
            i = hsize
            hk1[i] = k1
            hk2[i] = k2
            hv[i] = lab
            hsize += 1
            while i > 0:
                p = (i - 1) >> 1
                if hk1[p] < hk1[i] or (hk1[p] == hk1[i] and hk2[p] <= hk2[i]):
                    break
                hk1[p], hk1[i] = hk1[i], hk1[p]
                hk2[p], hk2[i] = hk2[i], hk2[p]
                hv[p], hv[i] = hv[i], hv[p]
                i = p


def warm_up() -> None:
    """Compile (or load from numba's cache) :func:`label_search` on a two-node network.

    The arguments have the types :meth:`planner.search.LabelSearch.run_compiled` passes
    (per-edge energies and times read-only, every other array writable), so a later search
    compiles nothing; ``tests/planner/test_search.py`` checks that.
    """
    n = 2
    out_indptr = np.array([0, 1, 2], dtype=np.int64)
    out_edges = np.array([0, 1], dtype=np.int64)
    edge_target = np.array([1, 0], dtype=np.int64)
    energy_wh = np.array([30.0, -5.0])
    time_s = np.array([100.0, 100.0])
    energy_wh.setflags(write=False)
    time_s.setflags(write=False)
    to_go = np.array([100.0, 0.0])
    energy_to_go = np.array([30.0, 0.0])
    node_cid = np.array([0, -1], dtype=np.int64)
    ch_const = np.array([True])
    ch_pw = np.array([1000.0])
    ch_ptr = np.array([0, 0], dtype=np.int64)
    no_curve = np.zeros(0)
    for energy_obj in (False, True):
        label_search(
            n,
            out_indptr,
            out_edges,
            edge_target,
            energy_wh,
            time_s,
            to_go,
            energy_to_go,
            to_go.copy(),
            np.array([np.inf, 0.0]),
            np.array([np.inf, 0.0]),
            np.array([np.inf, 200.0]),
            np.array([30.0, 0.0]),
            to_go.copy(),
            False,
            0,
            1,
            20.0,
            0.0,
            200.0,
            2e-7,
            2e-7,
            3.6,
            energy_obj,
            node_cid,
            ch_const,
            ch_pw,
            ch_ptr,
            no_curve,
            no_curve,
            no_curve,
            16,
            1000,
        )
