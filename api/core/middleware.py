"""ASGI middleware of the HTTP API."""

from __future__ import annotations

import json
import re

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
    """``OPTIONS`` and ``405`` with the full ``Allow`` header of a path, and ``415`` for a
    body that is not JSON on an operation that reads JSON, or that is sent with a
    ``Content-Encoding`` (bodies are read as sent, never decompressed by the service).

    The routes of one path are separate per method, so the router alone would answer 405
    with the methods of one of them; here the methods of every route matching the path are
    collected. ``OPTIONS`` on a known path answers 204 with ``Allow``. A ``POST``, ``PUT`` or
    ``PATCH`` with a ``Content-Type`` other than JSON gets 415 before its body is read,
    except on the paths in ``other_media_types`` (which check it themselves, e.g. uploads).

    Parameters
    ----------
    app : ASGI application
    router : fastapi.FastAPI
        The application: the paths and methods of its OpenAPI document are matched against
        the request's path.
    other_media_types : tuple of str
        Paths whose operations read other media types too.
    """

    def __init__(self, app, router, other_media_types: tuple[str, ...] = ()):
        self.app = app
        self.router = router
        self.other_media_types = frozenset(other_media_types)
        self._paths: list[tuple[re.Pattern, frozenset[str]]] | None = None

    def _table(self) -> list[tuple[re.Pattern, frozenset[str]]]:
        # the operations of the OpenAPI document: one pattern per path, its methods
        if self._paths is None:
            table = []
            for path, ops in self.router.openapi().get("paths", {}).items():
                methods = {m.upper() for m in ops if m.upper() in _METHODS}
                if "GET" in methods:
                    methods.add("HEAD")
                methods.add("OPTIONS")
                parts = re.split(r"(\{[^}]+\})", path)
                regex = "".join("[^/]+" if p.startswith("{") else re.escape(p) for p in parts)
                table.append((re.compile(f"^{regex}$"), frozenset(methods)))
            self._paths = table
        return self._paths

    def allowed(self, scope) -> set[str]:
        """The methods of the operations whose path matches the request's (empty: a path
        the OpenAPI document does not describe)."""
        methods: set[str] = set()
        for pattern, ops in self._table():
            if pattern.match(scope["path"]):
                methods |= ops
        return methods

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        method = scope["method"]
        allowed = self.allowed(scope)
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
        return await self.app(scope, receive, send)
