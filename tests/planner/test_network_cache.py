"""A network's cache is bounded: every distinct vehicle and payload adds a table of the
network's size, and a stream of distinct payloads had grown it without limit (one energy
array per payload, 1.3 MB each on a 200 x 200 grid)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

import planner
from planner.energy import edge_energy_wh
from planner.network import CACHE_BYTES, NetworkCache

from .test_jobs import line_job


@pytest.mark.parametrize(
    ("n_edges", "expected"),
    [(6, 10_000), (159_200, CACHE_BYTES // (64 * 159_201)), (10**9, 16)],
)
def test_the_bound_follows_the_size_of_the_network(n_edges, expected):
    assert NetworkCache(n_edges).max_entries == expected


def test_many_payloads_keep_the_cache_at_its_bound_and_the_answers_right():
    q = line_job()
    net = planner.load_network(q["network"])
    net.cache().max_entries = 16  # as for a large network
    vehicle = q["vehicle"]
    first = edge_energy_wh(net, vehicle, 0.0).copy()
    for k in range(200):
        edge_energy_wh(net, vehicle, 10.0 * (k + 1))
        assert len(net.cache()) <= 16
    again = edge_energy_wh(net, vehicle, 0.0)  # evicted long ago: computed anew, the same
    assert_array_equal(again, first)
    ans = planner.plan({**q, "payload_kg": 5.0}, network=net)
    ref = planner.plan({**q, "payload_kg": 5.0})  # a fresh network, nothing evicted
    assert ans.model_dump() == ref.model_dump()


def test_least_recently_used_entries_go_first():
    c = NetworkCache(10**9)  # 16 entries
    for k in range(16):
        c[k] = np.zeros(1)
    _ = c[0]  # used: kept
    c[16] = np.zeros(1)
    assert 0 in c and 1 not in c and len(c) == 16
    assert c.get(1) is None and c.setdefault(1, "x") == "x" and 2 not in c


def test_a_pickled_network_travels_without_its_cache():
    import pickle

    q = line_job()
    net = planner.load_network(q["network"])
    planner.plan(q, network=net)
    assert len(net.cache()) > 0
    copy = pickle.loads(pickle.dumps(net))
    assert len(copy.cache()) == 0 and copy.cache().max_entries == net.cache().max_entries
    assert planner.plan(q, network=copy).model_dump() == planner.plan(q, network=net).model_dump()
