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
    """Stored documents for the generated ids to hit now and then; ``farm`` and ``tractor``
    are the ids of the path examples, stored again when a generated DELETE removed them."""
    from fastapi.testclient import TestClient

    c = TestClient(app)
    for vid in ("v", "tractor"):
        if c.get(f"/v1/vehicles/{vid}").status_code != 200:
            assert c.put(f"/v1/vehicles/{vid}", json=vehicle()).status_code == 201
    for nid in ("n", "farm"):
        if c.get(f"/v1/networks/{nid}").status_code != 200:
            assert c.put(f"/v1/networks/{nid}", json=small_network()).status_code == 201


_seed()

#: Status codes answered per operation (``"POST /v1/routes"``), over the generated cases.
STATUSES: dict[str, list[int]] = {}


@schema.parametrize()
@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
)
def test_api_conforms_to_its_schema(case):
    _seed()
    response = case.call_and_validate(checks=CHECKS)
    STATUSES.setdefault(case.operation.label, []).append(response.status_code)


def test_every_operation_reached_a_success():
    """The examples on the request models lead the fuzzer to a 2xx on every operation."""
    assert STATUSES, "the schema test did not run first"
    missing = {op: sorted(set(codes)) for op, codes in STATUSES.items()
               if not any(200 <= c < 300 for c in codes)}  # fmt: skip
    assert not missing, missing
    codes = [c for cs in STATUSES.values() for c in cs]
    print(f"schema test: {len(codes)} requests on {len(STATUSES)} operations, "
          f"{sum(c >= 500 for c in codes)} 5xx")  # fmt: skip
