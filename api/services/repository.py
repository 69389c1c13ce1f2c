"""Stored documents as the library's objects: networks loaded and indexed, vehicles parsed,
observation stores rebuilt, each at most once per store revision."""

from __future__ import annotations

from collections.abc import Sequence

from energy_model.vehicle import Vehicle

from ..core.cache import RevisionCache
from ..core.errors import InvalidInput, NotFound
from ..core.store import Store

__all__ = ["NETWORK", "VEHICLE", "OBSERVATIONS", "LOOK_UP", "Repository", "stored_problem"]

#: Store kinds of the documents.
NETWORK, VEHICLE, OBSERVATIONS = "network", "vehicle", "observations"

#: Revision argument meaning "ask the store" (``None`` means the document is absent).
LOOK_UP = -1


#: Default bound of the loaded networks kept in memory, all together [edges].
NETWORK_CACHE_EDGES = 2_000_000


def stored_problem(model, doc) -> str | None:
    """Why a stored body is not a valid ``model`` any more (stored by an older version that
    accepted what is refused now, e.g. NaN stored as null), or None when it is valid."""
    from pydantic import ValidationError

    from energy_model.checks import format_location

    try:
        model.model_validate_json(doc.body)
    except ValidationError as exc:
        e = exc.errors()[0]
        return f"{format_location(e['loc']) or 'body'}: {e['msg']}"
    return None


def stored_vehicle(doc, loc) -> Vehicle:
    """The :class:`Vehicle` of a stored document, or 422 at ``loc`` naming the stored field."""
    from pydantic import ValidationError

    try:
        return Vehicle.model_validate_json(doc.body)
    except ValidationError:
        problem = stored_problem(Vehicle, doc)
        raise InvalidInput(
            f"stored vehicle {doc.id!r} (version {doc.version}) is not a valid vehicle: "
            f"{problem}; store it again with PUT",
            loc,
            type="stored_invalid",
        ) from None


class Repository:
    """The store and the objects loaded from it, cached per document revision.

    Parameters
    ----------
    store : Store
        The document store.
    network_cache_size : int
        Loaded networks (and observation stores) kept [networks].
    vehicle_cache_size : int
        Parsed vehicles kept [vehicles].
    network_cache_edges : int
        Edges of the loaded networks kept, all together [edges] (a loaded network with its
        caches takes up to about 2 kB per edge; the most recently used one is kept whatever
        its size).

    Attributes
    ----------
    store : Store
    caches : dict of str to RevisionCache
        Per store kind (``"network"``, ``"vehicle"``, ``"observations"``).
    """

    def __init__(
        self,
        store: Store,
        *,
        network_cache_size: int,
        vehicle_cache_size: int,
        network_cache_edges: int = NETWORK_CACHE_EDGES,
    ):
        self.store = store
        self.caches = {
            NETWORK: RevisionCache(
                network_cache_size, network_cache_edges, lambda net: net.n_edges
            ),
            OBSERVATIONS: RevisionCache(network_cache_size),
            VEHICLE: RevisionCache(vehicle_cache_size),
        }

    def revisions(self, keys: Sequence[tuple[str, str]]) -> dict[tuple[str, str], int]:
        """Store revisions of several documents in one query (absent ones left out)."""
        return self.store.revisions(list(keys))

    def _revision(self, kind: str, doc_id: str, rev: int | None) -> int | None:
        return self.store.revision(kind, doc_id) if rev == LOOK_UP else rev

    def network(self, network_id: str, loc, rev: int | None = LOOK_UP):
        """The loaded network of a stored id, parsed and indexed at most once per revision.

        Parameters
        ----------
        network_id : str
            Stored id.
        loc : sequence
            Where the id is in the request, for the 404.
        rev : int or None
            Its store revision if known (None: absent), else :data:`LOOK_UP`.

        Returns
        -------
        planner.network.Network

        Raises
        ------
        NotFound
        """
        rev = self._revision(NETWORK, network_id, rev)
        if rev is None:
            raise NotFound("network", network_id, loc)

        def load():
            from planner.network import load_network

            doc = self.store.get(NETWORK, network_id)
            if doc is None:
                raise NotFound("network", network_id, loc)
            return load_network(doc.json())

        return self.caches[NETWORK].get(network_id, rev, load)

    def observation_store(self, network_id: str, rev: int | None = LOOK_UP):
        """The observations recorded on a network (``planner.observations.ObservationStore``),
        or ``None`` when nothing was observed."""
        rev = self._revision(OBSERVATIONS, network_id, rev)
        if rev is None:
            return None

        def load():
            from planner.observations import ObservationStore

            doc = self.store.get(OBSERVATIONS, network_id)
            if doc is None:
                return None
            return ObservationStore.from_records(doc.json()["records"])

        return self.caches[OBSERVATIONS].get(network_id, rev, load)

    def vehicle(
        self, vehicle: Vehicle | None, vehicle_id: str | None, rev: int | None = LOOK_UP
    ) -> Vehicle:
        """The inline vehicle, or the stored one (404 at ``body.vehicle_id`` if absent),
        parsed at most once per revision."""
        if vehicle is not None:
            return vehicle
        loc = ("body", "vehicle_id")
        rev = self._revision(VEHICLE, vehicle_id, rev)
        if rev is None:
            raise NotFound("vehicle", vehicle_id, loc)

        def load():
            doc = self.store.get(VEHICLE, vehicle_id)
            if doc is None:
                raise NotFound("vehicle", vehicle_id, loc)
            return stored_vehicle(doc, loc)

        return self.caches[VEHICLE].get(vehicle_id, rev, load)

    @property
    def database(self) -> str:
        """``"memory"``, ``"sqlite"`` or ``"postgresql"``; reading it checks that the database
        answers (:class:`~api.core.store.StoreUnavailable` if not)."""
        self.store.ping()
        return self.store.backend
