"""ASGI middleware of the HTTP API."""

from __future__ import annotations

import json

from .errors import TooLarge

__all__ = ["BodyLimit"]


async def _send_json(send, status: int, obj, close: bool = False) -> None:
    body = json.dumps(obj).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if close:
        headers.append((b"connection", b"close"))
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
