"""Fixtures of the API tests: a real PostgreSQL server (``tests/pg_server.py``), and an
in-process app holding the vehicle ``v`` and the network ``farm`` of ``test_app``."""

import pytest

from tests.pg_server import pg_server, pg_url  # noqa: F401


@pytest.fixture
def farm_client():
    """A test client of a fresh in-memory app with ``vehicle()`` stored as ``v`` and
    ``small_network()`` as ``farm``."""
    from fastapi.testclient import TestClient

    from api.app import create_app
    from tests.api.test_app import small_network, vehicle

    with TestClient(create_app(None)) as c:
        assert c.put("/v1/vehicles/v", json=vehicle()).status_code == 201
        assert c.put("/v1/networks/farm", json=small_network()).status_code == 201
        yield c
