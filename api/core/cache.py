"""An in-memory cache of objects loaded from stored documents, keyed by store revision."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

__all__ = ["RevisionCache"]


class RevisionCache:
    """``id -> (revision, object)``, LRU-bounded; a stale revision is reloaded.

    The store's revision never repeats (:class:`api.core.store.Store`), so an entry can never
    serve the content of a deleted and recreated document. Thread-safe; concurrent misses on
    one id load it once (the others wait for that result).

    Parameters
    ----------
    size : int
        Entries kept [objects].
    max_weight : float, optional
        Largest total ``weight`` of the entries kept (the most recently used entry is kept
        whatever its weight); none without it.
    weight : callable, optional
        ``weight(object) -> float``, e.g. a network's edge count (1 per entry without it).
    """

    def __init__(self, size: int, max_weight: float | None = None, weight=None):
        self.size = int(size)
        self.max_weight = None if max_weight is None else float(max_weight)
        self._weight = weight or (lambda _value: 1.0)
        self._items: OrderedDict[str, tuple[int, Any, float]] = OrderedDict()
        self._total = 0.0
        self._lock = threading.Lock()
        self._load_locks: dict[str, threading.Lock] = {}

    @property
    def total_weight(self) -> float:
        """The summed weight of the entries kept."""
        return self._total

    def get(self, doc_id: str, revision: int, load: Callable[[], Any]) -> Any:
        """The object of ``doc_id`` at ``revision``, from ``load()`` on a miss."""
        with self._lock:
            hit = self._items.get(doc_id)
            if hit is not None and hit[0] == revision:
                self._items.move_to_end(doc_id)
                return hit[1]
            load_lock = self._load_locks.setdefault(doc_id, threading.Lock())
        with load_lock:  # one loader per id; the others wait for its result
            with self._lock:
                hit = self._items.get(doc_id)
                if hit is not None and hit[0] == revision:
                    return hit[1]
            value = load()
            self.put(doc_id, revision, value)
            return value

    def put(self, doc_id: str, revision: int, value: Any) -> None:
        """Keep ``value`` as ``doc_id`` at ``revision`` (an older revision never replaces)."""
        w = float(self._weight(value))
        with self._lock:
            old = self._items.get(doc_id)
            if old is not None and old[0] > revision:
                return
            if old is not None:
                self._total -= old[2]
            self._items[doc_id] = (revision, value, w)
            self._total += w
            self._items.move_to_end(doc_id)
            while len(self._items) > self.size or (
                self.max_weight is not None
                and self._total > self.max_weight
                and len(self._items) > 1
            ):
                self._total -= self._items.popitem(last=False)[1][2]

    def drop(self, doc_id: str) -> None:
        """Forget ``doc_id``."""
        with self._lock:
            old = self._items.pop(doc_id, None)
            if old is not None:
                self._total -= old[2]
