"""Compiled label search (numba): the same algorithm as ``planner.search._Search`` (see the
docstring of planner.search), with labels as rows of one float array.

Label columns: node, t, D, s, u, ud, ua, uy, r, parent, edge, depth, stop_head, next_at_node.
Stops committed along a walk form a persistent linked list (rows of ``S``: parent, position,
node, arrival, departure).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

NODE, T, D_, S_, U, UD, UA, UY, R, PARENT, EDGE, DEPTH, STOP, NEXT = range(14)
NF = 14
INF = np.inf


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def _ctime(cid, a, b, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi):
    if b <= a:
        return 0.0
    if ch_const[cid]:
        return (b - a) * 3600.0 / ch_pw[cid]
    return _phi(cid, b, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi) - _phi(
        cid, a, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi
    )


@njit(cache=True)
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


@njit(cache=True)
def _dominates(L, a, b, energy_obj, tolE, node_cid, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi):
    ta = L[a, T]
    Da = L[a, D_]
    sa = L[a, S_]
    ua = int(L[a, U])
    uya = L[a, UY]
    ra = L[a, R]
    tb = L[b, T]
    Db = L[b, D_]
    sb = L[b, S_]
    ub = int(L[b, U])
    uyb = L[b, UY]
    rb = L[b, R]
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


@njit(cache=True)
def _grow2(A, need):
    if need < A.shape[0]:
        return A
    B = np.empty((max(need + 1, 2 * A.shape[0]), A.shape[1]))
    B[: A.shape[0]] = A
    return B


@njit(cache=True)
def _grow1(A, need):
    if need < A.shape[0]:
        return A
    B = np.zeros(max(need + 1, 2 * A.shape[0]), dtype=A.dtype)
    B[: A.shape[0]] = A
    return B


@njit(cache=True)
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
    completion ``(label, delta, kind)`` with kind 0 none, 1 destination label, 2 time tree,
    3 energy tree, and the counts of labels and expansions."""
    L = np.empty((1024, NF))
    flags = np.zeros(1024, dtype=np.uint8)  # bit0 alive, bit1 closed
    S = np.empty((64, 5))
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
    best_kind = 0
    tmp = np.empty((curve_splits + 64, NF))
    n_pop = 0
    overflow = False

    # the origin label, then the loop; arrivals are processed inline
    pend = np.empty((1, NF))
    pend[0, NODE] = o
    pend[0, T] = 0.0
    pend[0, D_] = 0.0
    pend[0, S_] = s0
    pend[0, U] = -1
    pend[0, UD] = -1
    pend[0, UA] = 0.0
    pend[0, UY] = 0.0
    pend[0, R] = 0.0
    pend[0, PARENT] = -1
    pend[0, EDGE] = -1
    pend[0, DEPTH] = 0
    pend[0, STOP] = -1
    first = True
    cur = -1
    j_edge = 0
    j_end = 0
    rec = np.empty(NF)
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
                    s = L[cur, S_]
                    r = L[cur, R]
                    u = int(L[cur, U])
                    uy = L[cur, UY]
                    s1 = s - e[k]
                    if s1 > cap:
                        s1 = cap
                        r1 = 0.0
                    else:
                        r1 = r if r < cap - s1 else cap - s1
                    D1 = L[cur, D_] + (s - s1)
                    t1 = L[cur, T] + tau[k]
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
                    rec[NODE] = w
                    rec[T] = t1
                    rec[D_] = D1
                    rec[S_] = s1
                    rec[UY] = uy1
                    rec[R] = r1
                    rec[PARENT] = cur
                    rec[EDGE] = k
                    rec[DEPTH] = L[cur, DEPTH] + 1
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
                        v = int(L[lab, NODE])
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
        w = int(rec[NODE])
        nopt = 0
        cid_w = node_cid[w]
        if w != d and cid_w >= 0:
            # charger options
            u = int(rec[U])
            t = rec[T]
            s = rec[S_]
            depth = rec[DEPTH]
            if u < 0:
                tmp[0] = rec
                tmp[0, U] = w
                tmp[0, UD] = depth
                tmp[0, UA] = s
                tmp[0, UY] = s
                tmp[0, R] = max(0.0, cap - s)
                nopt = 1
            else:
                cu = node_cid[u]
                both_const = ch_const[cu] and ch_const[cid_w]
                ua = rec[UA]
                uy = rec[UY]
                r = rec[R]
                stop_head = int(rec[STOP])
                if both_const and ch_pw[cu] <= ch_pw[cid_w]:
                    # commit u as it is, defer to w
                    sh = stop_head
                    if uy > ua + 1e-12:
                        if nS >= S.shape[0]:
                            S = _grow2(S, nS)
                        S[nS, 0] = stop_head
                        S[nS, 1] = rec[UD]
                        S[nS, 2] = u
                        S[nS, 3] = ua
                        S[nS, 4] = uy
                        sh = nS
                        nS += 1
                    tmp[0] = rec
                    tmp[0, U] = w
                    tmp[0, UD] = depth
                    tmp[0, UA] = s
                    tmp[0, UY] = s
                    tmp[0, R] = max(0.0, cap - s)
                    tmp[0, STOP] = sh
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
                            S[nS, 0] = stop_head
                            S[nS, 1] = rec[UD]
                            S[nS, 2] = u
                            S[nS, 3] = ua
                            S[nS, 4] = y
                            sh = nS
                            nS += 1
                        s2 = s + x
                        tmp[nopt] = rec
                        tmp[nopt, T] = t + _ctime(
                            cu, uy, y, ch_const, ch_pw, ch_ptr, ch_s, ch_p, ch_phi
                        )
                        tmp[nopt, S_] = s2
                        tmp[nopt, U] = w
                        tmp[nopt, UD] = depth
                        tmp[nopt, UA] = s2
                        tmp[nopt, UY] = s2
                        tmp[nopt, R] = max(0.0, cap - s2)
                        tmp[nopt, STOP] = sh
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
                nxt = int(L[j, NEXT])
                if (flags[j] & 1) == 0:
                    # unlink dead
                    if prev < 0:
                        head[w] = nxt
                    else:
                        L[prev, NEXT] = nxt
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
                        L[prev, NEXT] = nxt
                    j = nxt
                    continue
                prev = j
                j = nxt
            if dominated:
                flags[lab] = 0
                continue
            L[lab, NEXT] = head[w]
            head[w] = lab
            t = L[lab, T]
            Dl = L[lab, D_]
            s = L[lab, S_]
            u = int(L[lab, U])
            uy = L[lab, UY]
            r = L[lab, R]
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
                    best_kind = 1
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
                                best_kind = 2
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
                                best_kind = 2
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
                                best_kind = 3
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
                                best_kind = 3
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
            if best_kind != 0:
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
    """Compile (or load from numba's cache) the label search on a two-node network."""
    from .models import Battery
    from .network import load_network
    from .search import plan

    net = load_network(
        {
            "nodes": [{"id": "a", "x_m": 0.0, "y_m": 0.0}, {"id": "b", "x_m": 1000.0, "y_m": 0.0}],
            "edges": [
                {"source": "a", "target": "b", "terrain": "t", "speed_mps": 10.0},
                {"source": "b", "target": "a", "terrain": "t", "speed_mps": 10.0},
            ],
            "chargers": [{"node": "a", "power_w": 1000.0}],
        }
    )
    vehicle = {
        "Km": 0.0,
        "Kv": 0.0,
        "Kt": {"t": 300.0},
        "mass_kg": 1000.0,
        "drivetrain_efficiency": 0.9,
    }
    battery = Battery(capacity_wh=200.0, soc_initial=0.1, soc_min=0.0, soc_max=1.0)
    for objective in ("time", "energy"):
        plan(
            {
                "vehicle": vehicle,
                "battery": battery.model_dump(),
                "origin": "a",
                "destination": "b",
                "objective": objective,
            },
            network=net,
        )
