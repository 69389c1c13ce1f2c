"""The OpenAPI document states the request headers the routes read: ``If-Match`` /
``If-None-Match`` with the entity-tag syntax the service parses, the API key as ``X-API-Key``
or a bearer token on every write, and header schemas as plain strings."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient

from api.app import create_app
from api.core.conditions import parse_etags
from api.core.errors import InvalidInput
from api.routes.documents import ETAGS_PATTERN
from tests.api.test_app import small_network

DOCUMENT_PATHS = ("/v1/networks/{network_id}", "/v1/vehicles/{vehicle_id}")


@pytest.fixture(scope="module")
def openapi() -> dict:
    with TestClient(create_app(None)) as c:
        r = c.get("/openapi.json")
        assert r.status_code == 200
        return r.json()


def _headers(op: dict) -> dict[str, dict]:
    return {p["name"].lower(): p for p in op.get("parameters", ()) if p["in"] == "header"}


@pytest.mark.parametrize("path", DOCUMENT_PATHS)
def test_conditional_headers_are_documented_with_the_entity_tag_syntax(openapi, path):
    ops = openapi["paths"][path]
    expected = {"put": {"if-match", "if-none-match"}, "get": {"if-none-match"}}
    expected["delete"] = {"if-match"}
    for method, names in expected.items():
        headers = _headers(ops[method])
        assert set(headers) == names, (method, path, headers)
        for name in names:
            param = headers[name]
            assert param["required"] is False
            schema = param["schema"]
            assert schema["type"] == "string" and "anyOf" not in schema
            assert schema["pattern"] == ETAGS_PATTERN
            assert all(re.fullmatch(schema["pattern"], x) for x in schema["examples"])


SAMPLES = [
    '"3"',
    "*",
    " * ",
    'W/"3"',
    '"3", "4"',
    '"3",W/"x-1"',
    '  "a"  ,  "b"  ',
    '"3",',
    '""',
    "3",
    "W/3",
    '"3" "4"',
    '"3",,"4"',
    '*, "3"',
    '"a"b"',
    '"3',
    "",
    "   ",
    'w/"3"',
    '"caf\xe9"',
    '"tab\there"',
]


@pytest.mark.parametrize("value", SAMPLES)
def test_the_documented_pattern_is_what_the_service_accepts(value):
    documented = re.fullmatch(ETAGS_PATTERN, value) is not None
    try:
        parse_etags(value, "if-match")
        accepted = True
    except InvalidInput:
        accepted = False
    assert documented == accepted, value


def test_a_header_outside_the_pattern_is_a_422_naming_the_header():
    with TestClient(create_app(None)) as c:
        assert c.put("/v1/networks/farm", json=small_network()).status_code == 201
        r = c.get("/v1/networks/farm", headers={"If-None-Match": "3"})
        assert r.status_code == 422
        assert r.json()["detail"][0]["loc"] == ["header", "if-none-match"]
        etag = c.get("/v1/networks/farm").headers["etag"]
        assert re.fullmatch(ETAGS_PATTERN, etag)  # what the service sends back is accepted
        assert c.get("/v1/networks/farm", headers={"If-None-Match": etag}).status_code == 304


def test_every_write_declares_the_api_key_as_x_api_key_or_bearer(openapi):
    schemes = openapi["components"]["securitySchemes"]
    key = [n for n, s in schemes.items() if s.get("type") == "apiKey" and s.get("in") == "header"]
    bearer = [n for n, s in schemes.items() if s.get("type") == "http"]
    assert len(key) == 1 and schemes[key[0]]["name"] == "X-API-Key"
    assert len(bearer) == 1 and schemes[bearer[0]]["scheme"] == "bearer"
    writes = [
        ("put", "/v1/networks/{network_id}"),
        ("delete", "/v1/networks/{network_id}"),
        ("put", "/v1/vehicles/{vehicle_id}"),
        ("delete", "/v1/vehicles/{vehicle_id}"),
        ("post", "/v1/networks/{network_id}/observations"),
    ]
    for method, path in writes:
        # a list of alternatives: either header is enough
        assert openapi["paths"][path][method]["security"] == [{key[0]: []}, {bearer[0]: []}]
    for path, ops in openapi["paths"].items():
        for method, op in ops.items():
            if method == "get" or path in ("/v1/routes", "/v1/estimates"):
                assert "security" not in op, (method, path)  # reads and queries stay open


def test_the_bearer_form_is_accepted_as_documented():
    with TestClient(create_app(None, api_key="s3cret")) as c:
        net = small_network()
        assert c.put("/v1/networks/farm", json=net).status_code == 401
        auth = {"Authorization": "Bearer s3cret"}
        assert c.put("/v1/networks/farm", json=net, headers=auth).status_code == 201
        assert (
            c.put("/v1/networks/farm", json=net, headers={"X-API-Key": "s3cret"}).status_code == 200
        )


def test_header_schemas_are_plain_strings(openapi):
    for path, ops in openapi["paths"].items():
        for method, op in ops.items():
            for name, param in _headers(op).items():
                assert param["schema"].get("type") == "string", (method, path, name)
                assert "anyOf" not in param["schema"], (method, path, name)


def test_the_upload_says_a_gzip_file_is_read(openapi):
    body = openapi["paths"]["/v1/estimates"]["post"]["requestBody"]["content"]
    assert "gzip" in body["multipart/form-data"]["schema"]["properties"]["file"]["description"]
