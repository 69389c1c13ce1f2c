"""Multi-stop jobs: a layered copy of the network in which a walk visits the via stops in order.

A job ``origin -> via[0] -> ... -> via[k-1] -> destination`` is one search over the states
``(node, next via index)``: layer ``j`` (``0 <= j <= k``) is a copy of the network's nodes and
edges, and a *dwell edge* joins ``(via[j], j)`` to ``(via[j], j + 1)``: it takes ``dwell_s[j]``
[s] and draws the auxiliaries' energy over that time, ``auxiliary_power_w * dwell_s / 3600``
[Wh] (the vehicle stands, its auxiliaries keep running). Every charger is present in every
layer, so a charger at a via stop may be used before and after the dwell. A walk from
``(origin, 0)`` to ``(destination, k)`` is exactly a job walk, so the label search on the
layered network chooses the paths between stops and where and how much to charge on the whole
job at once (not leg by leg), and :func:`planner.search.simulate_walk` on the layered network
replays it, the source of every number.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from . import budget
from .errors import NetworkFormatError
from .network import NetworkCache

__all__ = ["LayeredNetwork", "layered_network", "MAX_JOB_EDGES", "LAYERED_CACHE_SIZE"]

#: Largest layered network a job may search: ``(via stops + 1) * edges + via stops`` [-].
#: Its arrays and the search's tables take about 0.5 kB per edge; past the limit a job is
#: refused (422 naming ``via``) before anything is built.
MAX_JOB_EDGES = 5_000_000

#: Layered networks kept per network (the most recently used via sequences) [-].
LAYERED_CACHE_SIZE = 4


class LayeredNetwork:
    """The arrays of a network copied into ``k + 1`` layers joined by dwell edges.

    It offers the attributes of :class:`planner.network.Network` that the search reads
    (node ``(v, j)`` is index ``j * n + v``; edge ``k`` of layer ``j`` is ``j * m + k``; the
    dwell edge of via stop ``j`` is ``(k + 1) * m + j``).

    Attributes
    ----------
    base : Network
        The network the layers copy.
    n_layers : int
        ``k + 1``, with ``k`` via stops.
    via : list of int
        Node indices of the via stops in ``base``.
    """

    def __init__(self, base, via):
        self.base = base
        self.via = [int(v) for v in via]
        L = len(self.via) + 1
        self.n_layers = L
        n, m = base.n_nodes, base.n_edges
        self.base_n_nodes, self.base_n_edges = n, m
        offs_n = np.repeat(np.arange(L, dtype=np.int64) * n, m)
        src = np.tile(base.edge_source, L) + offs_n
        dst = np.tile(base.edge_target, L) + offs_n
        vj = np.asarray(self.via, dtype=np.int64)
        js = np.arange(len(self.via), dtype=np.int64)
        self.edge_source = np.concatenate([src, js * n + vj])
        self.edge_target = np.concatenate([dst, (js + 1) * n + vj])
        self.x_m = np.tile(base.x_m, L)
        self.y_m = np.tile(base.y_m, L)
        self.elevation_m = np.tile(base.elevation_m, L)
        self.dz_m = self.elevation_m[self.edge_target] - self.elevation_m[self.edge_source]
        self.node_ids = [f"{name}#{j}" for j in range(L) for name in base.node_ids]
        self.node_index = {name: i for i, name in enumerate(self.node_ids)}
        N = n * L
        order = np.argsort(self.edge_source, kind="stable")
        self.out_indptr = np.cumsum(np.bincount(self.edge_source + 1, minlength=N + 1))
        self.out_edges = order.astype(np.int64)
        order = np.argsort(self.edge_target, kind="stable")
        self.in_indptr = np.cumsum(np.bincount(self.edge_target + 1, minlength=N + 1))
        self.in_edges = order.astype(np.int64)
        self.out_indptr = self.out_indptr.astype(np.int64)
        self.in_indptr = self.in_indptr.astype(np.int64)
        self.chargers = {f"{c.node}#{j}": c for j in range(L) for c in base.chargers.values()}
        self.charger_nodes = np.array(
            sorted(self.node_index[name] for name in self.chargers), dtype=np.int64
        )
        self.charger_power_w = np.tile(base.charger_power_w, L)
        self._cache = NetworkCache(self.edge_source.shape[0])

    @property
    def n_nodes(self) -> int:
        return self.base_n_nodes * self.n_layers

    @property
    def n_edges(self) -> int:
        return len(self.edge_source)

    def cache(self):
        """Per-layering cache (the search's bounds and charger tables)."""
        return self._cache

    def node(self, base_index: int, layer: int) -> int:
        """Index of node ``base_index`` in layer ``layer``."""
        return layer * self.base_n_nodes + int(base_index)

    def base_node(self, index: int) -> int:
        """The base network's index of a layered node."""
        return int(index) % self.base_n_nodes

    def is_dwell(self, edge: int) -> bool:
        """True for a dwell edge (the vehicle stands at a via stop)."""
        return int(edge) >= self.n_layers * self.base_n_edges

    def index_of(self, node, field: str = "node") -> int:
        return self.node_index[str(node)]


@dataclass
class LayeredCosts:
    """Per-edge energy [Wh] and time [s] and per-node chargers of a layered network."""

    net: LayeredNetwork
    energy_wh: np.ndarray
    time_s: np.ndarray
    chargers: list
    origin: int
    destination: int


def layered_network(base, via, dwell_s, energy_wh, time_s, chargers, auxiliary_power_w, o, d):
    """The layered network of a job and its per-edge costs.

    Parameters
    ----------
    base : Network
    via : sequence of int
        Node indices of the via stops, in order.
    dwell_s : sequence of float
        Standing time at each via stop [s].
    energy_wh, time_s : numpy.ndarray
        Per-edge energy [Wh] and time [s] of ``base``.
    chargers : list
        Per-node :class:`~planner.energy.ChargeCurve` or None of ``base``.
    auxiliary_power_w : float
        Power drawn while standing [W].
    o, d : int
        Origin and destination indices in ``base``.

    Returns
    -------
    LayeredCosts
        Read-only contiguous float arrays (the compiled kernels keep one signature).
    """
    size = (len(via) + 1) * base.n_edges + len(via)
    if size > MAX_JOB_EDGES:
        raise NetworkFormatError(
            f"via: a job with {len(via)} via stops on a network of {base.n_edges:,} edges "
            f"searches {len(via) + 1} copies of it ({size:,} edges), above the limit of "
            f"{MAX_JOB_EDGES:,}: plan it as shorter jobs (fewer via stops each)",
            field="via",
        )
    budget.check()
    # the few most recently used layered networks of this network (each is as large as
    # the network times its layers)
    layered = base.cache().setdefault("layered", OrderedDict())
    key = tuple(int(v) for v in via)
    lay = layered.get(key)
    if lay is None:
        lay = LayeredNetwork(base, via)
        layered[key] = lay
        while len(layered) > LAYERED_CACHE_SIZE:
            layered.popitem(last=False)
    else:
        layered.move_to_end(key)
    budget.check()
    L = lay.n_layers
    ckey = (
        "layered_costs",
        id(energy_wh),
        id(time_s),
        id(chargers),
        tuple(map(float, dwell_s)),
        float(auxiliary_power_w),
    )
    hit = lay.cache().get(ckey)
    if hit is not None and hit[0] is energy_wh and hit[1] is time_s and hit[2] is chargers:
        e, t, ch = hit[3], hit[4], hit[5]
    else:
        dw = np.asarray(dwell_s, dtype=float)
        e = np.concatenate(
            [np.tile(np.asarray(energy_wh, float), L), auxiliary_power_w * dw / 3600.0]
        )
        t = np.concatenate([np.tile(np.asarray(time_s, float), L), dw])
        e = np.ascontiguousarray(e, dtype=np.float64)
        t = np.ascontiguousarray(t, dtype=np.float64)
        e.setflags(write=False)
        t.setflags(write=False)
        ch = list(chargers) * L
        if len(lay.cache()) < 1000:
            # the base arrays are kept with the copies, so their ids stay theirs
            lay.cache()[ckey] = (energy_wh, time_s, chargers, e, t, ch)
    return LayeredCosts(
        net=lay,
        energy_wh=e,
        time_s=t,
        chargers=ch,
        origin=lay.node(o, 0),
        destination=lay.node(d, L - 1),
    )
