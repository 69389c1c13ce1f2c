"""ASGI middleware of the HTTP API."""

from __future__ import annotations

import functools
import json

from starlette.routing import Match

from .errors import TooLarge

__all__ = ["BodyLimit", "MethodsAndMediaTypes", "is_json_media_type"]

_METHODS = frozenset({"GET", "PUT", "POST", "DELETE", "PATCH"})


async def _send_json(send, status: int, obj, close: bool = False, extra=()) -> None:
    body = json.dumps(obj).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if close:
        headers.append((b"connection", b"close"))
    headers.extend(extra)
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def _without_body(send):
    """``send`` with the body of the answer left out (the answer to ``HEAD``): the status and
    headers stay those of ``GET``, ``Content-Length`` included."""

    async def bodyless(message):
        if message["type"] == "http.response.body":
            message = {**message, "body": b""}
        elif message["type"] == "http.response.pathsend":  # a file: its headers were sent
            message = {"type": "http.response.body", "body": b""}
        await send(message)

    return bodyless


class BodyLimit:
    """413 for a request body over ``max_bytes``, declared (``Content-Length``) or streamed.

    A declared size over the limit is answered at once (the body is not read, the connection
    closed); a streamed body raises :class:`api.core.errors.TooLarge` from ``receive`` once the
    bytes received pass the limit, which the application's handlers render.

    Parameters
    ----------
    app : ASGI application
    max_bytes : int
        Largest body [bytes].
    """

    def __init__(self, app, max_bytes: int):
        self.app = app
        self.max_bytes = int(max_bytes)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > self.max_bytes:
                    msg = (
                        f"request body of {declared} bytes exceeds the limit"
                        f" of {self.max_bytes} bytes"
                    )
                    detail = [{"loc": ["body"], "msg": msg, "type": "too_large"}]
                    await _send_json(send, 413, {"detail": detail}, close=True)
                    return
        received = 0
        limit = self.max_bytes
        started = False

        async def limited_receive():
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise TooLarge(f"request body exceeds the limit of {limit} bytes")
            return message

        async def tracked_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracked_send)
        except TooLarge as exc:  # raised where no handler of the app caught it
            if started:
                raise
            await _send_json(send, 413, {"detail": exc.detail})


def is_json_media_type(content_type: str) -> bool:
    """``application/json`` or a ``+json`` type (parameters such as charset ignored)."""
    ctype = content_type.split(";")[0].strip().lower()
    return ctype == "application/json" or (
        ctype.startswith("application/") and ctype.endswith("+json")
    )


async def _unsupported(send, header: str, msg: str) -> None:
    """415 naming the request header at fault."""
    detail = [{"loc": ["header", header], "msg": msg, "type": "unsupported_media_type"}]
    await _send_json(send, 415, {"detail": detail}, close=True)


class MethodsAndMediaTypes:
    """``HEAD``, ``OPTIONS`` and ``405`` with the full ``Allow`` header of a path, and ``415``
    for a body that is not JSON on an operation that reads JSON, or that is sent with a
    ``Content-Encoding`` (bodies are read as sent, never decompressed by the service).

    The routes of one path are separate per method, so the router alone would answer 405
    with the methods of one of them; here the methods of every route matching the path are
    collected (the application's own routes, also those left out of the OpenAPI document,
    such as the page and the docs). ``OPTIONS`` on a known path answers 204 with ``Allow``;
    a method not in it answers 405 with the same ``Allow``. ``HEAD`` is answered as ``GET``
    (same status and headers, ``ETag`` and ``Content-Length`` included, conditional requests
    too) without the body. A ``POST``, ``PUT`` or ``PATCH`` with a ``Content-Type`` other
    than JSON gets 415 before its body is read, except on the paths in
    ``other_media_types`` (which check it themselves, e.g. uploads).

    Parameters
    ----------
    app : ASGI application
    router : fastapi.FastAPI
        The application: its routes are matched against the request's path.
    other_media_types : tuple of str
        Paths whose operations read other media types too.
    """

    def __init__(self, app, router, other_media_types: tuple[str, ...] = ()):
        self.app = app
        self.router = router
        self.other_media_types = frozenset(other_media_types)
        # path -> methods; ids make many paths, so the memory is bounded
        self._methods_of = functools.lru_cache(maxsize=4096)(self._methods)

    def _methods(self, path: str, root_path: str) -> frozenset[str]:
        # each route says whether it serves the path with a method (Match.FULL), serves the
        # path with other methods only (PARTIAL) or not at all (NONE)
        probe = {"type": "http", "path": path, "root_path": root_path, "method": "OPTIONS"}
        probe.update(headers=[], query_string=b"")
        routes = [r for r in self.router.routes if r.matches(probe)[0] != Match.NONE]
        methods = set()
        for method in _METHODS:
            probe["method"] = method
            if any(route.matches(probe)[0] == Match.FULL for route in routes):
                methods.add(method)
        if not methods:
            return frozenset()
        if "GET" in methods:
            methods.add("HEAD")
        methods.add("OPTIONS")
        return frozenset(methods)

    def allowed(self, scope) -> set[str]:
        """The methods of the routes whose path matches the request's (empty: a path the
        application does not serve)."""
        return set(self._methods_of(scope["path"], scope.get("root_path", "")))

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        method = scope["method"]
        allowed = self.allowed(scope)
        if method == "HEAD":
            send = _without_body(send)
        if allowed:
            allow = [(b"allow", ", ".join(sorted(allowed)).encode())]
            if method == "OPTIONS":
                await send(
                    {
                        "type": "http.response.start",
                        "status": 204,
                        "headers": [*allow, (b"content-length", b"0")],
                    }
                )
                await send({"type": "http.response.body", "body": b""})
                return
            if method not in allowed:
                msg = f"method {method} is not allowed here; allowed: {', '.join(sorted(allowed))}"
                detail = [{"loc": [], "msg": msg, "type": "method_not_allowed"}]
                await _send_json(send, 405, {"detail": detail}, extra=allow)
                return
            if method in ("POST", "PUT", "PATCH"):
                headers = dict(scope.get("headers", ()))
                encoding = headers.get(b"content-encoding", b"").decode("latin-1").strip()
                ctype = headers.get(b"content-type", b"").decode("latin-1")
                if encoding and encoding.lower() != "identity":
                    # bodies are read as sent; a compressed body would be parsed as garbage
                    msg = (
                        f"unsupported content encoding {encoding!r}: send the body "
                        "uncompressed (a trace upload may itself be a gzip file)"
                    )
                    return await _unsupported(send, "content-encoding", msg)
                json_only = scope["path"] not in self.other_media_types
                if json_only and ctype and not is_json_media_type(ctype):
                    msg = (
                        f"unsupported content type {ctype.split(';')[0].strip()!r}: "
                        "send the body as application/json"
                    )
                    return await _unsupported(send, "content-type", msg)
        if method == "HEAD":
            # a copy: the server keeps its own scope, and with it the knowledge that this
            # answer has no body; an unknown path gets GET's answer too (404, redirect)
            scope = {**scope, "method": "GET"}
        return await self.app(scope, receive, send)
