"""Compiled shortest-path kernels of the search (numba, cached on disk).

All run on the reverse CSR (in-edges) from the destination, giving per node the cost to go,
the next edge on a best path and the settle order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _heap_push(hk, hv, size, key, val):
    i = size
    hk[i] = key
    hv[i] = val
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= hk[i]:
            break
        hk[p], hk[i] = hk[i], hk[p]
        hv[p], hv[i] = hv[i], hv[p]
        i = p
    return size + 1


@njit(cache=True, nogil=True)
def _heap_pop(hk, hv, size):
    key = hk[0]
    val = hv[0]
    size -= 1
    hk[0] = hk[size]
    hv[0] = hv[size]
    i = 0
    while True:
        l = 2 * i + 1
        if l >= size:
            break
        c = l
        r = l + 1
        if r < size and hk[r] < hk[l]:
            c = r
        if hk[i] <= hk[c]:
            break
        hk[c], hk[i] = hk[i], hk[c]
        hv[c], hv[i] = hv[i], hv[c]
        i = c
    return key, val, size


@njit(cache=True, nogil=True)
def reverse_dijkstra(in_indptr, in_edges, edge_source, weight, dest, n):
    """Cost to go to ``dest`` over non-negative ``weight`` per edge.

    Returns
    -------
    dist : float64[n]
        Cost to go (inf where the destination is unreachable).
    next_edge : int64[n]
        First edge of a best path from the node (-1 at the destination / unreachable).
    order : int64[k]
        Nodes in settle order (non-decreasing dist), destination first.
    """
    m = edge_source.shape[0]
    dist = np.full(n, np.inf)
    next_edge = np.full(n, -1, dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    order = np.empty(n, dtype=np.int64)
    hk = np.empty(m + 1)
    hv = np.empty(m + 1, dtype=np.int64)
    size = 0
    dist[dest] = 0.0
    size = _heap_push(hk, hv, size, 0.0, dest)
    k = 0
    while size > 0:
        d, v, size = _heap_pop(hk, hv, size)
        if done[v]:
            continue
        done[v] = True
        order[k] = v
        k += 1
        for j in range(in_indptr[v], in_indptr[v + 1]):
            e = in_edges[j]
            u = edge_source[e]
            nd = d + weight[e]
            if nd < dist[u]:
                dist[u] = nd
                next_edge[u] = e
                size = _heap_push(hk, hv, size, nd, u)
    return dist, next_edge, order[:k]


@njit(cache=True, nogil=True)
def reverse_dijkstra_multi(in_indptr, in_edges, edge_source, weight, init, n):
    """Cost to go to the cheapest of several targets, target ``c`` costing ``init[c]`` on
    arrival (``inf`` for non-targets): ``min_c dist(v, c) + init[c]``."""
    m = edge_source.shape[0]
    dist = init.copy()
    done = np.zeros(n, dtype=np.bool_)
    hk = np.empty(m + n + 1)
    hv = np.empty(m + n + 1, dtype=np.int64)
    size = 0
    for v in range(n):
        if dist[v] < np.inf:
            size = _heap_push(hk, hv, size, dist[v], v)
    while size > 0:
        d, v, size = _heap_pop(hk, hv, size)
        if done[v]:
            continue
        done[v] = True
        for j in range(in_indptr[v], in_indptr[v + 1]):
            e = in_edges[j]
            u = edge_source[e]
            nd = d + weight[e]
            if nd < dist[u]:
                dist[u] = nd
                size = _heap_push(hk, hv, size, nd, u)
    return dist


@njit(cache=True, nogil=True)
def reverse_lex_spfa(in_indptr, in_edges, edge_source, edge_target, w1, w2, dest, n, tol):
    """Lexicographic cost to go ``(sum w1, sum w2)`` to ``dest``, ``w1`` possibly negative.

    Queue-based Bellman-Ford; ``w1`` values within ``tol`` count as equal and ``w2`` (>0)
    breaks the tie. Returns ``(d1, d2, next_edge, ok)``; ``ok`` is False when a cycle of
    negative ``w1`` is reachable (the distances are then not valid).
    """
    d1 = np.full(n, np.inf)
    d2 = np.full(n, np.inf)
    next_edge = np.full(n, -1, dtype=np.int64)
    inq = np.zeros(n, dtype=np.bool_)
    count = np.zeros(n, dtype=np.int64)
    cap = n + 1
    q = np.empty(cap, dtype=np.int64)
    head = 0
    tail = 0
    qn = 0
    d1[dest] = 0.0
    d2[dest] = 0.0
    q[tail] = dest
    tail = (tail + 1) % cap
    qn += 1
    inq[dest] = True
    while qn > 0:
        v = q[head]
        head = (head + 1) % cap
        qn -= 1
        inq[v] = False
        for j in range(in_indptr[v], in_indptr[v + 1]):
            e = in_edges[j]
            u = edge_source[e]
            a = d1[v] + w1[e]
            b = d2[v] + w2[e]
            better = False
            if a < d1[u] - tol:
                better = True
            elif a <= d1[u] + tol and b < d2[u] - 1e-9:
                better = True
            if better and u != dest:
                d1[u] = a
                d2[u] = b
                next_edge[u] = e
                if not inq[u]:
                    count[u] += 1
                    if count[u] > n:
                        return d1, d2, next_edge, False
                    inq[u] = True
                    q[tail] = u
                    tail = (tail + 1) % cap
                    qn += 1
            elif better and u == dest and a < -tol:
                return d1, d2, next_edge, False
    return d1, d2, next_edge, True


@njit(cache=True, nogil=True)
def reverse_lex_dijkstra(in_indptr, in_edges, edge_source, w1, w2, dest, n, tol, stop_at):
    """Lexicographic cost to go ``(sum w1, sum w2)`` to ``dest`` for ``w1 >= 0`` (reduced
    costs), ``w1`` within ``tol`` counted equal. Stops once ``stop_at`` is settled (-1: never).
    Returns ``(d1, d2, next_edge)``."""
    m = edge_source.shape[0]
    d1 = np.full(n, np.inf)
    d2 = np.full(n, np.inf)
    next_edge = np.full(n, -1, dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    hk = np.empty(m + 1)
    hv = np.empty(m + 1, dtype=np.int64)
    size = 0
    d1[dest] = 0.0
    d2[dest] = 0.0
    size = _heap_push(hk, hv, size, 0.0, dest)
    while size > 0:
        k, v, size = _heap_pop(hk, hv, size)
        if done[v]:
            continue
        done[v] = True
        if v == stop_at:
            break
        for j in range(in_indptr[v], in_indptr[v + 1]):
            e = in_edges[j]
            u = edge_source[e]
            if done[u]:
                continue
            a = d1[v] + w1[e]
            b = d2[v] + w2[e]
            if a < d1[u] - tol or (a <= d1[u] + tol and b < d2[u] - 1e-9):
                d1[u] = a
                d2[u] = b
                next_edge[u] = e
                size = _heap_push(hk, hv, size, a, u)
    return d1, d2, next_edge


@njit(cache=True, nogil=True)
def tree_requirements(next_edge, edge_target, e, dest, smin, cap, n):
    """Along the tree of ``next_edge`` towards ``dest``: per node the least SoC needed to
    follow the tree path without charging (``req``, inf if impossible), the most SoC at which
    the path never meets the regeneration cap (``top``), and the path's summed ``e``.

    ``req(v) = max(smin, req(w) + e)`` with ``req(dest) = smin``, impossible when ``req(w) >
    cap``; ``top(v) = e + min(cap, top(w))`` with ``top(dest) = cap``.
    """
    req = np.full(n, np.inf)
    top = np.full(n, -np.inf)
    tot = np.full(n, np.inf)
    state = np.zeros(n, dtype=np.int8)  # 0 unknown, 1 done
    req[dest] = smin
    top[dest] = cap
    tot[dest] = 0.0
    state[dest] = 1
    stack = np.empty(n + 1, dtype=np.int64)
    for v0 in range(n):
        if state[v0] == 1 or next_edge[v0] < 0:
            continue
        k = 0
        v = v0
        while state[v] == 0 and next_edge[v] >= 0 and k <= n:
            stack[k] = v
            k += 1
            v = edge_target[next_edge[v]]
        if state[v] == 0:
            # dead end (unreachable) or cycle guard: leave unknown
            for i in range(k):
                state[stack[i]] = 1
            continue
        for i in range(k - 1, -1, -1):
            u = stack[i]
            ed = next_edge[u]
            w = edge_target[ed]
            r = req[w]
            if r > cap:
                req[u] = np.inf
            else:
                # rounded up a little so that a float re-simulation never lands below smin
                q = r + e[ed]
                q += 1e-12 * (abs(r) + abs(e[ed]) + 1.0)
                req[u] = max(smin, q)
            top[u] = e[ed] + min(cap, top[w])
            tot[u] = tot[w] + e[ed]
            state[u] = 1
    return req, top, tot


@njit(cache=True, nogil=True)
def least_start_requirement(in_indptr, in_edges, edge_source, e, is_charger, dest, smin, cap, n):
    """Least SoC at each node from which ``dest`` is reachable with charging allowed.

    Fixed point of ``need(v) = min over edges (v, w) of max(smin, need(w) + e)`` (an edge is
    usable only if ``need(w) <= cap``), ``need(dest) = smin``, and at a charger node
    ``need(v) = smin`` whenever ``need(v) <= cap`` (it can charge up to ``cap``); solved by a
    queue-based Bellman-Ford on the reverse graph (values only decrease, bounded below by smin).
    """
    need = np.full(n, np.inf)
    need[dest] = smin
    inq = np.zeros(n, dtype=np.bool_)
    cnt = np.zeros(n, dtype=np.int64)
    qcap = n + 1
    q = np.empty(qcap, dtype=np.int64)
    head = 0
    tail = 0
    qn = 1
    q[0] = dest
    tail = 1
    inq[dest] = True
    while qn > 0:
        w = q[head]
        head = (head + 1) % qcap
        qn -= 1
        inq[w] = False
        nw = need[w]
        if nw > cap:
            continue
        for j in range(in_indptr[w], in_indptr[w + 1]):
            k = in_edges[j]
            u = edge_source[k]
            cand = max(smin, nw + e[k])
            if is_charger[u] and cand <= cap:
                cand = smin
            if cand < need[u] - 1e-12 * (1.0 + abs(cand)):
                need[u] = cand
                if not inq[u]:
                    cnt[u] += 1
                    if cnt[u] > 4 * n:
                        return need
                    inq[u] = True
                    q[tail] = u
                    tail = (tail + 1) % qcap
                    qn += 1
    return need


@njit(cache=True, nogil=True)
def reverse_astar(in_indptr, in_edges, edge_source, weight, dest, origin, x, y, scale, n):
    """Reverse A* from ``dest`` until ``origin`` is settled, with the consistent bound
    ``scale * |p(v) - p(origin)|`` (``scale`` [s/m] no more than any edge's time per metre of
    straight-line distance). Returns ``(cost, next_edge)``; ``next_edge`` is valid along the
    best path from ``origin``."""
    m = edge_source.shape[0]
    g = np.full(n, np.inf)
    next_edge = np.full(n, -1, dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    hk = np.empty(m + 1)
    hv = np.empty(m + 1, dtype=np.int64)
    size = 0
    g[dest] = 0.0
    xo = x[origin]
    yo = y[origin]
    h0 = scale * math.sqrt((x[dest] - xo) ** 2 + (y[dest] - yo) ** 2)
    size = _heap_push(hk, hv, size, h0, dest)
    while size > 0:
        f, v, size = _heap_pop(hk, hv, size)
        if done[v]:
            continue
        done[v] = True
        if v == origin:
            return g[v], next_edge
        gv = g[v]
        for j in range(in_indptr[v], in_indptr[v + 1]):
            e = in_edges[j]
            u = edge_source[e]
            nd = gv + weight[e]
            if nd < g[u]:
                g[u] = nd
                next_edge[u] = e
                hu = scale * math.sqrt((x[u] - xo) ** 2 + (y[u] - yo) ** 2)
                size = _heap_push(hk, hv, size, nd + hu, u)
    return np.inf, next_edge


def warm_up() -> None:
    """Compile (or load from the cache) every kernel on a two-node graph."""
    in_indptr = np.array([0, 0, 1], dtype=np.int64)
    in_edges = np.array([0], dtype=np.int64)
    src = np.array([0], dtype=np.int64)
    dst = np.array([1], dtype=np.int64)
    w = np.array([1.0])
    w.setflags(write=False)  # edge energies and times are passed read-only
    d, nxt, _ = reverse_dijkstra(in_indptr, in_edges, src, w, 1, 2)
    reverse_dijkstra_multi(in_indptr, in_edges, src, w, d, 2)
    reverse_lex_dijkstra(in_indptr, in_edges, src, w, w, 1, 2, 1e-9, -1)
    reverse_lex_spfa(in_indptr, in_edges, src, dst, w, w, 1, 2, 1e-9)
    tree_requirements(nxt, dst, w, 1, 0.0, 10.0, 2)
    least_start_requirement(
        in_indptr, in_edges, src, w, np.zeros(2, dtype=np.bool_), 1, 0.0, 10.0, 2
    )
    xy = np.zeros(2)
    reverse_astar(in_indptr, in_edges, src, w, 1, 0, xy, xy, 0.0, 2)
