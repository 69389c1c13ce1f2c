"""``HEAD`` answers as ``GET`` without the body, and ``405`` carries the ``Allow`` header that
``OPTIONS`` reports, on every path of the service (the page and the docs included)."""

from __future__ import annotations

import socket

import pytest
from fastapi.testclient import TestClient

from api.app import create_app
from api.routes.page import ASSETS
from tests.api.test_app import small_network, vehicle
from tests.live_server import ServeProcess

ASSET = sorted(ASSETS)[0]

#: Every GET path of the service with its ids filled in (stored ones, and unknown ones
#: whose GET is a 404): the OpenAPI paths and the routes left out of the document.
GET_URLS = {
    "/healthz": ["/healthz"],
    "/readyz": ["/readyz"],
    "/v1/networks": ["/v1/networks", "/v1/networks?limit=1&offset=0"],
    "/v1/networks/{network_id}": ["/v1/networks/farm", "/v1/networks/absent"],
    "/v1/networks/{network_id}/observations": [
        "/v1/networks/farm/observations",
        "/v1/networks/absent/observations",
    ],
    "/v1/vehicles": ["/v1/vehicles"],
    "/v1/vehicles/{vehicle_id}": ["/v1/vehicles/ute", "/v1/vehicles/absent"],
    "/": ["/"],
    "/assets/{name}": [f"/assets/{ASSET}", "/assets/absent.js"],
    "/openapi.json": ["/openapi.json"],
    "/docs": ["/docs"],
    "/docs/oauth2-redirect": ["/docs/oauth2-redirect"],
    "/redoc": ["/redoc"],
}
URLS = [url for urls in GET_URLS.values() for url in urls]
#: Paths with operations besides GET: what OPTIONS (and so a 405) must list.
OTHER_URLS = ["/v1/routes", "/v1/estimates", "/v1/calibrations"]


def _without_date(headers) -> dict:
    return {k: v for k, v in headers.items() if k.lower() != "date"}


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(None, warm_up=False)) as c:
        assert c.put("/v1/networks/farm", json=small_network()).status_code == 201
        assert c.put("/v1/vehicles/ute", json=vehicle()).status_code == 201
        yield c


def test_the_urls_cover_every_get_path_of_the_openapi_document(client):
    paths = client.get("/openapi.json").json()["paths"]
    gets = {path for path, ops in paths.items() if "get" in ops}
    assert gets <= set(GET_URLS), gets - set(GET_URLS)
    others = {path for path, ops in paths.items() if "get" not in ops}
    assert others <= set(OTHER_URLS), others - set(OTHER_URLS)


@pytest.mark.parametrize("url", URLS)
def test_head_answers_as_get_without_the_body(client, url):
    get = client.get(url, follow_redirects=False)
    head = client.head(url, follow_redirects=False)
    assert head.status_code == get.status_code, (url, head.text)
    assert _without_date(head.headers) == _without_date(get.headers)
    assert head.content == b""
    if get.content:
        assert int(head.headers["content-length"]) == len(get.content)
        assert head.headers["content-type"] == get.headers["content-type"]


@pytest.mark.parametrize(
    "url", ["/v1/networks/farm", "/v1/vehicles/ute", f"/assets/{ASSET}", "/healthz", "/"]
)
def test_a_known_path_answers_head_with_200(client, url):
    r = client.head(url)
    assert r.status_code == 200 and r.content == b""
    assert int(r.headers["content-length"]) > 0


@pytest.mark.parametrize("url", ["/v1/networks/farm", "/v1/vehicles/ute"])
def test_head_of_a_document_carries_its_etag_and_honours_if_none_match(client, url):
    head = client.head(url)
    assert head.headers["etag"] == '"1"'
    for tag, status in (('"1"', 304), ('"7"', 200), ('W/"1"', 304), ("*", 304)):
        get = client.get(url, headers={"If-None-Match": tag})
        head = client.head(url, headers={"If-None-Match": tag})
        assert (head.status_code, get.status_code) == (status, status), tag
        assert _without_date(head.headers) == _without_date(get.headers)
        assert head.content == b"" and head.headers["etag"] == '"1"'


def test_head_of_readyz_is_503_like_get_before_the_warm_up():
    c = TestClient(create_app(None))  # no lifespan: the warm-up has not run
    get, head = c.get("/readyz"), c.head("/readyz")
    assert head.status_code == get.status_code == 503
    assert _without_date(head.headers) == _without_date(get.headers)
    assert head.content == b""


def test_head_of_an_unknown_path_is_404_like_get(client):
    get, head = client.get("/nowhere"), client.head("/nowhere")
    assert head.status_code == get.status_code == 404
    assert _without_date(head.headers) == _without_date(get.headers)
    assert head.content == b""


def _allow(response) -> set[str]:
    return set(response.headers["allow"].split(", "))


@pytest.mark.parametrize("url", [*URLS, *OTHER_URLS])
def test_a_405_lists_the_methods_options_lists(client, url):
    options = client.options(url)
    assert options.status_code == 204, url
    allowed = _allow(options)
    assert "OPTIONS" in allowed
    assert ("GET" in allowed) == ("HEAD" in allowed)
    wrong = [m for m in ("GET", "PUT", "POST", "DELETE", "PATCH") if m not in allowed]
    for method in [*wrong, "TRACE", "FOO"]:
        r = client.request(method, url)
        assert r.status_code == 405, (method, url, r.text)
        assert _allow(r) == allowed, (method, url)
        assert r.json()["detail"][0]["type"] == "method_not_allowed"
    if "HEAD" not in allowed:
        r = client.head(url)
        assert r.status_code == 405 and _allow(r) == allowed and r.content == b""


@pytest.mark.parametrize(
    "url, methods",
    [
        ("/v1/networks/farm", {"DELETE", "GET", "HEAD", "OPTIONS", "PUT"}),
        ("/v1/networks/farm/observations", {"GET", "HEAD", "OPTIONS", "POST"}),
        ("/v1/vehicles/ute", {"DELETE", "GET", "HEAD", "OPTIONS", "PUT"}),
        ("/", {"GET", "HEAD", "OPTIONS"}),
        (f"/assets/{ASSET}", {"GET", "HEAD", "OPTIONS"}),
        ("/openapi.json", {"GET", "HEAD", "OPTIONS"}),
        ("/v1/routes", {"OPTIONS", "POST"}),
    ],
)
def test_options_lists_every_method_of_the_path(client, url, methods):
    assert _allow(client.options(url)) == methods
    assert _allow(client.request("TRACE", url)) == methods


def _raw_exchange(port: int, requests: list[bytes]) -> bytes:
    """Send the requests on one connection and read until the server closes it."""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as sock:
        sock.sendall(b"".join(requests))
        chunks = []
        while chunk := sock.recv(65536):
            chunks.append(chunk)
    return b"".join(chunks)


def test_a_real_server_answers_head_with_headers_only_and_keeps_the_connection(tmp_path):
    server = ServeProcess(tmp_path / "evplan.sqlite")
    try:
        head = b"HEAD /healthz HTTP/1.1\r\nHost: x\r\n\r\n"
        last = b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
        raw = _raw_exchange(server.port, [head, last])
    finally:
        server.stop()
    first, rest = raw.split(b"\r\n\r\n", 1)
    assert first.startswith(b"HTTP/1.1 200")
    # the next bytes are the second answer's: the HEAD had no body
    assert rest.startswith(b"HTTP/1.1 200"), rest[:80]
    second, body = rest.split(b"\r\n\r\n", 1)
    assert _content_length(first) == _content_length(second) == len(body) > 0


def _content_length(head: bytes) -> int:
    for line in head.split(b"\r\n")[1:]:
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            return int(value)
    raise AssertionError(f"no Content-Length in {head!r}")
