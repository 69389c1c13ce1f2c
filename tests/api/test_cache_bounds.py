"""The in-memory caches of loaded documents are bounded by size, not only by count: sixteen
networks of 200,000 edges each had been kept (about 350 MB each)."""

from __future__ import annotations

from api.core.cache import RevisionCache
from api.core.store import Store
from api.services.repository import NETWORK, NETWORK_CACHE_EDGES, Repository


def test_the_total_weight_is_bounded_and_the_newest_entry_is_kept():
    c = RevisionCache(16, max_weight=100, weight=len)
    for k in range(5):
        c.put(f"n{k}", 1, "x" * 40)  # 40 each: two fit
        assert c.total_weight <= 100
    assert [c.get(f"n{k}", 1, lambda: None) is not None for k in (3, 4)] == [True, True]
    c.put("big", 1, "x" * 500)  # above the bound alone: kept, the others go
    assert c.total_weight == 500
    c.drop("big")
    assert c.total_weight == 0


def test_a_new_revision_replaces_the_weight_of_the_old_one():
    c = RevisionCache(16, max_weight=100, weight=len)
    c.put("n", 1, "x" * 60)
    c.put("n", 2, "x" * 30)
    assert c.total_weight == 30
    c.put("n", 1, "x" * 90)  # an older revision never replaces
    assert c.total_weight == 30


def test_the_repository_bounds_its_networks_by_their_edges():
    from fastapi.testclient import TestClient

    from api.app import create_app
    from tests.api.test_app import small_network

    assert (
        Repository(Store(None), network_cache_size=16, vehicle_cache_size=16)
        .caches[NETWORK]
        .max_weight
        == NETWORK_CACHE_EDGES
    )
    with TestClient(create_app(None)) as client:
        for k in range(3):
            assert client.put(f"/v1/networks/n{k}", json=small_network()).status_code == 201
        store = client.app.state.repository.store
    repo = Repository(store, network_cache_size=16, vehicle_cache_size=16, network_cache_edges=20)
    for k in range(3):
        assert repo.network(f"n{k}", ("body", "network_id")).n_edges == 14
    kept = repo.caches[NETWORK]
    assert kept.total_weight == 14  # 28 would be above 20: only the most recent is kept
    assert list(kept._items) == ["n2"]
