"""Fixtures of the API tests: a real PostgreSQL server (``tests/pg_server.py``)."""

from tests.pg_server import pg_server, pg_url  # noqa: F401
