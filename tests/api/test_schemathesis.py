"""Schemathesis against the app's own OpenAPI schema: no 5xx, every response as documented.

Runs in-process on the ASGI app with a bounded number of examples per operation, so it is part
of the normal test command.
"""

from __future__ import annotations

import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from api.app import create_app
from tests.api.test_app import small_network, vehicle

app = create_app(None)
schema = schemathesis.openapi.from_asgi("/openapi.json", app)

CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
]


def _seed():
    """Stored documents for the generated ids to hit now and then."""
    from fastapi.testclient import TestClient

    with TestClient(app) as c:
        assert c.put("/v1/vehicles/v", json=vehicle()).status_code == 201
        assert c.put("/v1/networks/n", json=small_network()).status_code == 201


_seed()


@schema.parametrize()
@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
)
def test_api_conforms_to_its_schema(case):
    case.call_and_validate(checks=CHECKS)
