"""The HTTP API: a thin FastAPI layer over :mod:`planner` and :mod:`energy_model`.

``create_app()`` builds the application; ``evplan serve`` runs it with uvicorn. Everything is
versioned under ``/v1``; the OpenAPI description is at ``/openapi.json`` and the interactive
docs at ``/docs``.

Errors have one shape everywhere, ``{"detail": [{"loc": [...], "msg": "...", "type": "..."}]}``:

- 422: a field is missing, malformed or out of range, a node or terrain is unknown (``loc``
  names the field);
- 404: an unknown stored id (a path id, or ``network_id`` / ``vehicle_id`` in a body);
- 413: the body exceeds ``max_body_bytes`` or a trace exceeds ``max_trace_points``;
- 401: a write without the API key when one is configured (``X-API-Key: KEY`` or
  ``Authorization: Bearer KEY``);
- 415: a body that is neither JSON nor (for estimates) multipart form data;
- 412: ``If-Match`` / ``If-None-Match`` does not hold for a stored network or vehicle (PUT,
  DELETE); ``loc`` names the header, ``msg`` the expected and the stored version.

Stored networks and vehicles carry their version as a strong ``ETag`` (``"3"``) on GET and PUT;
``If-Match: "3"`` makes a PUT or DELETE conditional on that version (``*``: on existence),
``If-None-Match: *`` makes a PUT create-only, and ``If-None-Match`` on GET answers 304 when
the version is unchanged. The check and the write are one store transaction.

Planner exceptions are mapped to HTTP here and nowhere else. Stored networks are parsed and
indexed once, on write or on first use, and kept in memory keyed by their store revision, so a
route query against a stored network pays no parsing.
"""

from __future__ import annotations

import contextlib
import hmac
import json
import re
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from fastapi import Depends, FastAPI, Header, HTTPException, Path, Query, Request, Security
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.security import APIKeyHeader
from pydantic import ValidationError

from planner.errors import PlannerError, RouteInfeasible
from planner.models import Answer, NetworkSpec, Vehicle

from . import schemas as s
from .store import Document, Store, VersionConflict

__all__ = ["create_app", "DEFAULT_MAX_BODY_BYTES", "DEFAULT_MAX_TRACE_POINTS"]

API_VERSION = "1.0.0"
DEFAULT_MAX_BODY_BYTES = 64 * 1024 * 1024
DEFAULT_MAX_TRACE_POINTS = 200_000

NETWORK, VEHICLE, OBSERVATIONS = "network", "vehicle", "observations"

_ERR = {"model": s.ErrorBody}
_READ_ERRORS: dict[int | str, dict[str, Any]] = {
    404: {**_ERR, "description": "Unknown id"},
    413: {**_ERR, "description": "Body or trace too large"},
    422: {**_ERR, "description": "Invalid input; loc names the field"},
}
_WRITE_ERRORS = {401: {**_ERR, "description": "Missing or wrong API key"}, **_READ_ERRORS}

_api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False, description="API key")


# --------------------------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------------------------
class _TooLarge(HTTPException):
    def __init__(self, msg: str = "request body too large", loc=("body",)):
        super().__init__(
            status_code=413, detail=[{"loc": list(loc), "msg": msg, "type": "too_large"}]
        )


def _error(status: int, msg: str, loc=(), type_: str = "error", headers=None) -> HTTPException:
    return HTTPException(
        status_code=status,
        detail=[{"loc": list(loc), "msg": msg, "type": type_}],
        headers=headers,
    )


def _not_found(what: str, doc_id: str, loc) -> HTTPException:
    return _error(404, f"no {what} with id {doc_id!r}", loc, "not_found")


_FIELD_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def _field_loc(field: str | None) -> list[str | int]:
    """``"edges[3].terrain"`` -> ``["edges", 3, "terrain"]``."""
    if not field:
        return []
    return [name if name else int(idx) for name, idx in _FIELD_PART.findall(field)]


def _clean_errors(errors, prefix=()) -> list[dict]:
    out = []
    for e in errors:
        loc = [p if isinstance(p, int | str) else str(p) for p in e.get("loc", ())]
        out.append(
            {
                "loc": list(prefix) + loc,
                "msg": str(e.get("msg", "")),
                "type": str(e.get("type", "")),
            }
        )
    return out


def _validation_error(exc: ValidationError, prefix=("body",)) -> RequestValidationError:
    return RequestValidationError(_clean_errors(exc.errors(include_url=False), prefix))


def _install_error_handlers(app: FastAPI) -> None:
    async def on_validation(request: Request, exc: RequestValidationError):
        return JSONResponse({"detail": _clean_errors(exc.errors())}, status_code=422)

    async def on_pydantic(request: Request, exc: ValidationError):
        return JSONResponse(
            {"detail": _clean_errors(exc.errors(include_url=False), ("body",))}, status_code=422
        )

    async def on_http(request: Request, exc: HTTPException):
        detail = exc.detail
        if exc.status_code == 400:  # FastAPI/Starlette: a body that cannot be decoded at all
            return JSONResponse(
                {
                    "detail": [
                        {
                            "loc": ["body"],
                            "msg": f"the body cannot be decoded ({detail}): send UTF-8 JSON",
                            "type": "json_invalid",
                        }
                    ]
                },
                status_code=422,
            )
        if not isinstance(detail, list):
            detail = [{"loc": [], "msg": str(detail), "type": "http_error"}]
        return JSONResponse(
            {"detail": detail}, status_code=exc.status_code, headers=getattr(exc, "headers", None)
        )

    async def on_planner(request: Request, exc: PlannerError):
        loc = ["body", *_field_loc(exc.field)]
        return JSONResponse(
            {"detail": [{"loc": loc, "msg": str(exc), "type": type(exc).__name__}]}, status_code=422
        )

    async def on_value(request: Request, exc: ValueError):
        return JSONResponse(
            {"detail": [{"loc": ["body"], "msg": str(exc), "type": "value_error"}]}, status_code=422
        )

    from starlette.exceptions import HTTPException as StarletteHTTPException

    app.add_exception_handler(RequestValidationError, on_validation)
    app.add_exception_handler(StarletteHTTPException, on_http)
    app.add_exception_handler(PlannerError, on_planner)
    app.add_exception_handler(ValidationError, on_pydantic)
    app.add_exception_handler(ValueError, on_value)


# --------------------------------------------------------------------------------------------
# body size limit
# --------------------------------------------------------------------------------------------
async def _send_json(send, status: int, obj, close: bool = False) -> None:
    body = json.dumps(obj).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if close:
        headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class _BodyLimit:
    """ASGI middleware: 413 for a body over ``max_bytes`` (declared or streamed)."""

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
                    raise _TooLarge(f"request body exceeds the limit of {limit} bytes")
            return message

        async def tracked_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracked_send)
        except _TooLarge as exc:  # raised outside FastAPI's handlers (e.g. the fast path)
            if started:
                raise
            await _send_json(send, 413, {"detail": exc.detail})


class _RoutesFastPath:
    """ASGI shortcut for the hot request, ``POST /v1/routes`` against a stored network.

    The body is validated with the same :class:`api.schemas.RouteRequest` and answered by the
    same :meth:`_Service.plan_route` as the FastAPI route, without FastAPI's routing,
    dependency and exception layers (they cost more than a typical search). Anything else,
    and every request that fails here for whatever reason, goes to the FastAPI app with the
    body replayed, so errors and their bodies are the app's.
    """

    def __init__(self, app, service: _Service):
        self.app = app
        self.service = service

    async def __call__(self, scope, receive, send):
        chunks = []
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return  # client went away
            chunks.append(message.get("body", b""))
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        payload = None
        try:
            req = s.RouteRequest.model_validate_json(body)
            if req.network_id is not None:
                payload = self.service.plan_route(req)
        except Exception:
            payload = None  # the app gives the proper error
        if payload is None:
            replayed = False

            async def replay():
                nonlocal replayed
                if not replayed:
                    replayed = True
                    return {"type": "http.request", "body": body, "more_body": False}
                return await receive()

            return await self.app(scope, replay, send)
        await send(
            {
                "type": "http.response.start",
                "status": 200,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(payload)).encode()),
                ],
            }
        )
        await send({"type": "http.response.body", "body": payload})


class _EvplanAPI(FastAPI):
    """FastAPI with the route-request shortcut in front of its middleware stack."""

    fast_routes = None

    async def __call__(self, scope, receive, send):
        if (
            self.fast_routes is not None
            and scope["type"] == "http"
            and scope["path"] == "/v1/routes"
            and scope["method"] == "POST"
        ):
            return await self.fast_routes(scope, receive, send)
        return await super().__call__(scope, receive, send)


# --------------------------------------------------------------------------------------------
# caches of loaded networks and observation stores
# --------------------------------------------------------------------------------------------
class _RevisionCache:
    """``id -> (revision, object)``, LRU-bounded; a stale revision is reloaded."""

    def __init__(self, size: int):
        self.size = int(size)
        self._items: OrderedDict[str, tuple[int, Any]] = OrderedDict()
        self._lock = threading.Lock()
        self._load_locks: dict[str, threading.Lock] = {}

    def get(self, doc_id: str, revision: int, load: Callable[[], Any]) -> Any:
        with self._lock:
            hit = self._items.get(doc_id)
            if hit is not None and hit[0] == revision:
                self._items.move_to_end(doc_id)
                return hit[1]
            load_lock = self._load_locks.setdefault(doc_id, threading.Lock())
        with load_lock:  # one loader per id; the others wait for its result
            with self._lock:
                hit = self._items.get(doc_id)
                if hit is not None and hit[0] == revision:
                    return hit[1]
            value = load()
            self.put(doc_id, revision, value)
            return value

    def put(self, doc_id: str, revision: int, value: Any) -> None:
        with self._lock:
            old = self._items.get(doc_id)
            if old is not None and old[0] > revision:
                return
            self._items[doc_id] = (revision, value)
            self._items.move_to_end(doc_id)
            while len(self._items) > self.size:
                self._items.popitem(last=False)

    def drop(self, doc_id: str) -> None:
        with self._lock:
            self._items.pop(doc_id, None)


class _Service:
    """State shared by the request handlers (kept on ``app.state.service``)."""

    def __init__(self, store: Store, api_key, max_trace_points: int, cache_size: int):
        self.store = store
        self.api_key = api_key
        self.max_trace_points = int(max_trace_points)
        self.networks = _RevisionCache(cache_size)
        self.observations = _RevisionCache(cache_size)
        self.vehicles = _RevisionCache(256)

    # -- networks ------------------------------------------------------------------------
    def network(self, network_id: str, loc, rev: int | None = -1):
        """The loaded network of a stored id (404 if absent), parsed at most once."""
        if rev == -1:
            rev = self.store.revision(NETWORK, network_id)
        if rev is None:
            raise _not_found("network", network_id, loc)

        def load():
            from planner.network import load_network

            doc = self.store.get(NETWORK, network_id)
            if doc is None:
                raise _not_found("network", network_id, loc)
            return load_network(doc.json())

        return self.networks.get(network_id, rev, load)

    def observation_store(self, network_id: str, rev: int | None = -1):
        """The stored ObservationStore of a network, or ``None`` when nothing was observed."""
        if rev == -1:
            rev = self.store.revision(OBSERVATIONS, network_id)
        if rev is None:
            return None

        def load():
            from planner.observations import ObservationStore

            doc = self.store.get(OBSERVATIONS, network_id)
            if doc is None:
                return None
            return ObservationStore.from_records(doc.json()["records"])

        return self.observations.get(network_id, rev, load)

    # -- vehicles ------------------------------------------------------------------------
    def vehicle(
        self, vehicle: Vehicle | None, vehicle_id: str | None, rev: int | None = -1
    ) -> Vehicle:
        """The inline vehicle, or the stored one (404 if absent), parsed once per revision."""
        if vehicle is not None:
            return vehicle
        loc = ("body", "vehicle_id")
        if rev == -1:
            rev = self.store.revision(VEHICLE, vehicle_id)
        if rev is None:
            raise _not_found("vehicle", vehicle_id, loc)

        def load():
            doc = self.store.get(VEHICLE, vehicle_id)
            if doc is None:
                raise _not_found("vehicle", vehicle_id, loc)
            return Vehicle.model_validate_json(doc.body)

        return self.vehicles.get(vehicle_id, rev, load)

    # -- routes --------------------------------------------------------------------------
    def plan_route(self, req: s.RouteRequest) -> bytes:
        """Answer a route request as JSON bytes (raises the planner's and HTTP errors)."""
        import planner
        from planner.models import Query as PlannerQuery

        keys = []  # every stored revision this request needs, in one query
        if req.vehicle_id is not None:
            keys.append((VEHICLE, req.vehicle_id))
        if req.network_id is not None:
            keys += [(NETWORK, req.network_id), (OBSERVATIONS, req.network_id)]
        revs = self.store.revisions(keys)
        vehicle = self.vehicle(req.vehicle, req.vehicle_id, revs.get((VEHICLE, req.vehicle_id)))
        battery = req.battery if req.battery is not None else vehicle.battery
        network = observations = None
        if req.network_id is not None:
            nid = req.network_id
            network = self.network(nid, ("body", "network_id"), revs.get((NETWORK, nid)))
            observations = self.observation_store(nid, revs.get((OBSERVATIONS, nid)))
        query = PlannerQuery(
            network=req.network,
            vehicle=vehicle,
            battery=battery,
            origin=req.origin,
            destination=req.destination,
            objective=req.objective,
            payload_kg=req.payload_kg,
        )
        try:
            if observations is not None:
                answer = planner.plan(query, network, observations=observations)
            else:
                answer = planner.plan(query, network)
        except RouteInfeasible as exc:
            answer = Answer(feasible=False, reason=exc.reason)
        return answer.model_dump_json().encode()

    # -- auth ----------------------------------------------------------------------------
    def authorised(self, request: Request) -> bool:
        if self.api_key is None:
            return True
        given = request.headers.get("x-api-key")
        if given is None:
            auth = request.headers.get("authorization", "")
            if auth[:7].lower() == "bearer ":
                given = auth[7:].strip()
        return given is not None and hmac.compare_digest(
            given.encode("utf-8", "surrogateescape"), self.api_key.encode()
        )

    def require_key(self, request: Request) -> None:
        if not self.authorised(request):
            raise _error(
                401,
                "this write needs the API key (X-API-Key header or Authorization: Bearer)",
                ("header", "X-API-Key"),
                "unauthorized",
                headers={"WWW-Authenticate": "Bearer"},
            )

    def check_points(self, n: int, loc) -> None:
        if n > self.max_trace_points:
            raise _TooLarge(
                f"trace of {n} points exceeds the limit of {self.max_trace_points} points", loc
            )


# --------------------------------------------------------------------------------------------
# conditional requests (RFC 9110 section 13): ETag = the document version
# --------------------------------------------------------------------------------------------
def _etag(version: int) -> str:
    """The strong entity tag of a document version: ``3`` -> ``"3"``."""
    return f'"{int(version)}"'


# entity-tag = [ "W/" ] DQUOTE *etagc DQUOTE ; etagc = %x21 / %x23-7E / obs-text
_ENTITY_TAG = re.compile(r'[ \t]*(W/)?"([\x21\x23-\x7e\x80-\xff]*)"[ \t]*(?:,|$)')

_IF_MATCH_DOC = (
    'Write only if the stored document\'s ETag is one of these (e.g. `"3"`, the version read '
    "before); `*`: only if the document exists. Otherwise 412 and nothing is written."
)
_IF_NONE_MATCH_PUT_DOC = (
    "`*`: create only, 412 if the id exists; or entity tags the stored document must not "
    "match (412 if it does)."
)
_IF_NONE_MATCH_GET_DOC = (
    "304 Not Modified (no body) if the stored document's ETag matches one of these (weak "
    "comparison), or `*` and it exists."
)
_ETAG_HEADER = {
    "ETag": {
        "description": 'The document version as a strong entity tag, e.g. `"3"`; send it back '
        "in If-Match to write only that version",
        "required": True,
        "schema": {"type": "string"},
    }
}
_PRECONDITION_FAILED = {
    412: {
        **_ERR,
        "description": "If-Match or If-None-Match does not hold for the stored document",
    }
}
_NOT_MODIFIED = {
    304: {"description": "Not modified: If-None-Match matched (no body)", "headers": _ETAG_HEADER}
}


def _parse_etags(value: str | None, header: str) -> str | list[tuple[bool, str]] | None:
    """An If-Match / If-None-Match value: ``None`` (absent), ``"*"``, or ``[(weak, opaque)]``.

    Malformed values are 422 at ``["header", header]``.
    """
    if value is None:
        return None
    name = {"if-match": "If-Match", "if-none-match": "If-None-Match"}.get(header, header)
    text = value.strip(" \t")
    if text == "*":
        return "*"
    tags: list[tuple[bool, str]] = []
    pos = 0
    while pos < len(text):
        m = _ENTITY_TAG.match(text, pos)
        if m is None or m.end() == pos:
            example = '"3"'
            if text.isdigit():
                example = f'"{text}"'
            raise RequestValidationError(
                [
                    {
                        "loc": ["header", header],
                        "msg": f"{name} must be * or a comma-separated list of quoted entity "
                        f"tags such as {example}; got {value!r}",
                        "type": "value_error",
                    }
                ]
            )
        tags.append((m.group(1) is not None, m.group(2)))
        pos = m.end()
    if not tags:
        raise RequestValidationError(
            [
                {
                    "loc": ["header", header],
                    "msg": f'{name} is empty: give * or entity tags such as "3"',
                    "type": "value_error",
                }
            ]
        )
    return tags


def _tags_text(tags) -> str:
    return ", ".join(("W/" if weak else "") + f'"{opaque}"' for weak, opaque in tags)


class _Conditions:
    """The preconditions of a PUT or DELETE, evaluated by the store inside its transaction.

    ``If-Match`` uses the strong comparison (a weak tag never matches), ``If-None-Match`` the
    weak one; a version is stored as the opaque tag ``str(version)`` and absent is 0.
    """

    def __init__(self, if_match: str | None, if_none_match: str | None = None):
        self.if_match = _parse_etags(if_match, "if-match")
        self.if_none_match = _parse_etags(if_none_match, "if-none-match")

    @property
    def precondition(self) -> Callable[[int], bool] | None:
        if self.if_match is None and self.if_none_match is None:
            return None
        return lambda current: self._failed_header(current) is None

    def _failed_header(self, current: int) -> str | None:
        tag = str(current)
        if self.if_match is not None:
            if self.if_match == "*":
                ok = current > 0
            else:
                ok = current > 0 and any(not w and o == tag for w, o in self.if_match)
            if not ok:
                return "if-match"
        if self.if_none_match is not None:
            if self.if_none_match == "*":
                ok = current == 0
            else:
                ok = current == 0 or not any(o == tag for _, o in self.if_none_match)
            if not ok:
                return "if-none-match"
        return None

    def failure(self, what: str, doc_id: str, current: int) -> HTTPException:
        """The 412 of a failed precondition against the stored version ``current``."""
        header = self._failed_header(current) or "if-match"
        if current == 0:
            state = f"no {what} with id {doc_id!r} exists"
        else:
            state = f"{what} {doc_id!r} is at version {current} (ETag {_etag(current)})"
        if header == "if-match":
            if self.if_match == "*":
                msg = f"If-Match: * needs an existing {what}, but {state}"
            else:
                given = _tags_text(self.if_match)
                msg = f"If-Match: {given} expects that version, but {state}"
                if any(w and o == str(current) for w, o in self.if_match):
                    msg += " (If-Match compares strongly: a weak W/ tag never matches)"
        elif self.if_none_match == "*":
            msg = f"If-None-Match: * writes only a new {what}, but {state}"
        else:
            given = _tags_text(self.if_none_match)
            msg = f"If-None-Match: {given} excludes the stored version, but {state}"
        msg = "precondition failed: " + msg
        headers = {"ETag": _etag(current)} if current > 0 else None
        return _error(412, msg, ("header", header), "precondition_failed", headers=headers)


def _not_modified(if_none_match: str | None, version: int) -> bool:
    """GET: does ``If-None-Match`` match the stored version (weak comparison)?"""
    tags = _parse_etags(if_none_match, "if-none-match")
    if tags is None:
        return False
    return tags == "*" or any(o == str(version) for _, o in tags)


def _read_condition(doc, what: str, doc_id: str, if_none_match: str | None):
    """GET of a stored document: 404 when absent (a malformed ``If-None-Match`` is 422 in any
    case); else its ``ETag`` headers and a 304 response when ``If-None-Match`` matches."""
    if doc is None:
        _parse_etags(if_none_match, "if-none-match")
        raise _not_found(what, doc_id, ("path", f"{what}_id"))
    etag = {"ETag": _etag(doc.version)}
    if _not_modified(if_none_match, doc.version):
        return etag, Response(status_code=304, headers=etag)
    return etag, None


def _id_path():
    return Path(..., pattern=s.ID_PATTERN, description="Stored document id")


def _service(request: Request) -> _Service:
    return request.app.state.service


def _writer(request: Request, _key: str | None = Security(_api_key_header)) -> None:
    _service(request).require_key(request)


def _json_response(payload: bytes | str, status: int = 200, headers=None) -> Response:
    return Response(payload, status_code=status, media_type="application/json", headers=headers)


def _if_match_param():
    return Header(None, description=_IF_MATCH_DOC)


def _if_none_match_param(description: str):
    return Header(None, description=description)


def _page(total: int, limit: int, offset: int, count: int) -> dict:
    nxt = offset + count
    return {
        "total": total,
        "limit": limit,
        "offset": offset,
        "next_offset": nxt if nxt < total and count > 0 else None,
    }


def _network_info(doc: Document) -> dict:
    return {
        "id": doc.id,
        "version": doc.version,
        "created_at": doc.created_at,
        "updated_at": doc.updated_at,
        "nodes": int(doc.summary.get("nodes", 0)),
        "edges": int(doc.summary.get("edges", 0)),
        "chargers": int(doc.summary.get("chargers", 0)),
    }


def _vehicle_doc(doc: Document, created: bool | None = None) -> dict:
    out = {
        "id": doc.id,
        "version": doc.version,
        "created_at": doc.created_at,
        "updated_at": doc.updated_at,
        "vehicle": json.loads(doc.body),
    }
    if created is not None:
        out["created"] = created
    return out


# --------------------------------------------------------------------------------------------
# traces and estimates
# --------------------------------------------------------------------------------------------
def _trace(t: s.TraceIn):
    from energy_model.trace import Trace

    channels = {}
    if t.power_w is not None:
        channels["power_w"] = t.power_w
    if t.speed_mps is not None:  # the name energy_model's "can" kinematics read
        channels["speed_mps"] = t.speed_mps
    return Trace(t.time_s, t.lat_deg, t.lon_deg, t.elevation_m, channels=channels, name=t.name)


def _vehicle_model(vehicle: Vehicle, terrain: str | None, loc):
    """The vehicle restricted to one terrain (the one its estimate is on)."""

    if terrain is None:
        if len(vehicle.Kt) != 1:
            raise RequestValidationError(
                [
                    {
                        "loc": [*loc, "terrain"],
                        "msg": "the vehicle has several Kt terrains "
                        f"({', '.join(sorted(vehicle.Kt))}): name one in terrain",
                        "type": "missing",
                    }
                ]
            )
        terrain = next(iter(vehicle.Kt))
    elif terrain not in vehicle.Kt:
        raise RequestValidationError(
            [
                {
                    "loc": [*loc, "terrain"],
                    "msg": f"terrain {terrain!r} has no Kt in the vehicle "
                    f"(vehicle.Kt has: {', '.join(sorted(vehicle.Kt))})",
                    "type": "value_error",
                }
            ]
        )
    return vehicle.model_copy(update={"Kt": {terrain: vehicle.Kt[terrain]}})


def _finite(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if v == v and abs(v) != float("inf") else None


def _series(values) -> list[float | None]:
    import numpy as np

    arr = np.asarray(values, dtype=float)
    out = arr.tolist()
    bad = ~np.isfinite(arr)
    if bad.any():
        for i in np.flatnonzero(bad):
            out[i] = None
    return out


#: ``TripEstimate.q_rule`` -> the response's ``q_rule`` (the API's reference is ``speed_mps``).
_Q_RULES = {"given": "given", "noise": "noise", "reference": "speed", "none": "none"}


def _check_speed_channel(trace, source: str) -> None:
    """422 at ``auto_q`` unless the trace has a usable ``speed_mps`` channel (auto_q "speed").

    ``source`` tells where the channel comes from, for the message: ``"json"`` (the trace's
    ``speed_mps`` field) or ``"file"`` (an upload: NMEA RMC speed over ground on every epoch,
    a CSV ``speed_mps`` column; GPX has none).
    """
    import numpy as np

    where = (
        "give the trace's speed_mps samples"
        if source == "json"
        else "the uploaded trace needs one: an NMEA log with an RMC speed over ground on "
        "every epoch, or a CSV with a speed_mps column (GPX has no speed)"
    )
    speed = trace.channels.get("speed_mps")
    problem = None
    if speed is None:
        problem = "the trace has no speed_mps channel"
    else:
        v = np.asarray(speed, dtype=float)
        if not np.all(np.isfinite(v)):
            i = _first(~np.isfinite(v))
            problem = f"speed_mps has NaN or infinite values (first at sample {i})"
        elif np.any(v < 0):
            i = _first(v < 0)
            problem = f"speed_mps must be >= 0 [m/s] (sample {i} is {float(v[i])!r})"
    if problem is not None:
        raise RequestValidationError(
            [
                {
                    "loc": ["body", "auto_q"],
                    "msg": f'auto_q "speed" chooses Q against the trace\'s speed_mps channel, '
                    f'but {problem}: {where}, or use auto_q "noise"',
                    "type": "value_error",
                }
            ]
        )


def _first(mask) -> int:
    import numpy as np

    return int(np.flatnonzero(mask)[0])


def _estimate(
    trace,
    vehicle_model,
    method: str,
    Q: int | None,
    include_series: bool,
    auto_q: str = "noise",
    speed_scale: float = 1.0,
) -> dict:
    """The estimate response; ``auto_q="speed"`` chooses Q against the ``speed_mps`` channel
    (checked beforehand by :func:`_check_speed_channel`)."""
    from energy_model.trip_energy import estimate_trip_energy

    q_reference = "speed_mps" if auto_q == "speed" else None
    est = estimate_trip_energy(
        trace, vehicle_model, method=method, Q=Q, q_reference=q_reference, speed_scale=speed_scale
    )
    t = est.time_s
    out = {
        "energy_wh": _finite(est.energy_wh),
        "average_power_w": _finite(est.average_power_w),
        "duration_s": _finite(getattr(est, "duration_s", t[-1] - t[0] if len(t) else None)),
        "distance_m": _finite(est.distance_m),
        "Q": int(est.Q),
        "q_rule": _Q_RULES[getattr(est, "q_rule", "given")],
        "noise_sigma_m": _finite(est.noise_sigma_m),
        "method": str(est.method),
        "points": len(trace),
        "speed_scale": float(speed_scale),
        "series": None,
    }
    if include_series:
        out["series"] = {
            "time_s": _series(est.time_s),
            "speed_mps": _series(est.speed_mps),
            "power_w": _series(est.power_w),
        }
    return out


_FORMATS = ("csv", "gpx", "nmea")
_MULTIPART_SCHEMA = {
    "type": "object",
    "required": ["file"],
    "properties": {
        "file": {"type": "string", "format": "binary", "description": "CSV, GPX or NMEA trace"},
        "format": {
            "type": "string",
            "enum": list(_FORMATS),
            "description": "File format; from the file name's extension if absent",
        },
        "vehicle": {"type": "string", "description": "Vehicle as JSON text (or give vehicle_id)"},
        "vehicle_id": {"type": "string", "pattern": s.ID_PATTERN},
        "terrain": {"type": "string", "minLength": 1},
        "method": {"type": "string", "enum": ["proposed", "two_point", "unbiased"]},
        "Q": {"type": "integer", "minimum": 1, "maximum": 200},
        "auto_q": {
            "type": "string",
            "enum": ["noise", "speed"],
            "description": 'How Q is chosen when absent: "noise" (default) or "speed" (against '
            "the file's speed channel: NMEA RMC speed over ground, a CSV speed_mps column)",
        },
        "speed_scale": {
            "type": "number",
            "exclusiveMinimum": 0.5,
            "exclusiveMaximum": 2.0,
            "description": "Factor mapping GNSS speeds onto the vehicle calibration's speed scale",
        },
        "include_series": {"type": "boolean"},
    },
}


# --------------------------------------------------------------------------------------------
# the application
# --------------------------------------------------------------------------------------------
def create_app(
    db_path: str | None = None,
    *,
    api_key: str | None = None,
    max_body_bytes: int = DEFAULT_MAX_BODY_BYTES,
    max_trace_points: int = DEFAULT_MAX_TRACE_POINTS,
    network_cache_size: int = 16,
) -> FastAPI:
    """Build the evplan HTTP API.

    Parameters
    ----------
    db_path : str or None
        SQLite database file (created if absent); ``None`` for an in-memory database that
        lives as long as the app.
    api_key : str or None
        When given, every write (PUT, DELETE, observations, stored calibrations) must carry it
        as ``X-API-Key`` or ``Authorization: Bearer``; reads and route queries stay open.
    max_body_bytes : int
        Largest accepted request body [bytes]; larger gets 413.
    max_trace_points : int
        Largest accepted GNSS trace [samples]; larger gets 413.
    network_cache_size : int
        How many loaded networks (and observation stores) are kept in memory.

    Returns
    -------
    fastapi.FastAPI
    """
    if max_body_bytes <= 0:
        raise ValueError("max_body_bytes must be positive")
    if max_trace_points <= 1:
        raise ValueError("max_trace_points must be at least 2")
    if api_key is not None and not api_key:
        raise ValueError("api_key must not be empty (use None for no key)")

    store = Store(db_path)
    service = _Service(store, api_key, max_trace_points, network_cache_size)
    app = _EvplanAPI(
        title="evplan",
        version=API_VERSION,
        description=(
            "Energy-aware route planning for off-road electric vehicles: battery-feasible "
            "routes with charging stops, power and trip energy estimated from GNSS positions, "
            "calibration of the tractive model, and stored networks and vehicles.\n\n"
            'Errors: `{"detail": [{"loc": [...], "msg": "...", "type": "..."}]}` '
            "with 422 (invalid field, unknown node or terrain), 404 (unknown id), 413 (too "
            "large), 401 (write without the API key), 412 (If-Match / If-None-Match does not "
            'hold).\n\nStored networks and vehicles carry their version as `ETag: "3"`; send '
            'it back as `If-Match: "3"` to write or delete only that version.'
        ),
        separate_input_output_schemas=False,
    )
    app.state.service = service
    app.add_middleware(_BodyLimit, max_bytes=max_body_bytes)

    async def full_app(scope, receive, send):
        await FastAPI.__call__(app, scope, receive, send)

    # POST /v1/routes skips FastAPI's layers; it falls back to them for every error.
    app.fast_routes = _BodyLimit(_RoutesFastPath(full_app, service), max_body_bytes)
    _install_error_handlers(app)

    # -- health ------------------------------------------------------------------------------
    @app.get("/healthz", response_model=s.Health, tags=["service"])
    def healthz() -> dict:
        store.revision(NETWORK, "")  # the database answers
        return {
            "status": "ok",
            "version": API_VERSION,
            "database": "memory" if store.path == ":memory:" else "sqlite",
        }

    # -- routes ------------------------------------------------------------------------------
    @app.post(
        "/v1/routes",
        response_model=Answer,
        responses=_READ_ERRORS,
        tags=["routes"],
        summary="Plan a battery-feasible route",
    )
    async def post_route(req: s.RouteRequest):
        """The planner's query and answer; network and vehicle inline or by stored id.

        The battery is the query's, else the vehicle's own. Observations recorded on a stored
        network (``POST /v1/networks/{id}/observations``) are used for its edges.
        """
        # A stored network is loaded and indexed already: the search runs inline (a thread
        # hop costs more than a typical search, and the GIL-bound search gains nothing from
        # a thread; use more workers for parallelism). An inline network is parsed and
        # indexed off the event loop.
        if req.network is not None:
            payload = await run_in_threadpool(service.plan_route, req)
        else:
            payload = service.plan_route(req)
        return _json_response(payload)

    # -- networks ----------------------------------------------------------------------------
    @app.put(
        "/v1/networks/{network_id}",
        response_model=s.NetworkPut,
        responses={
            200: {"headers": _ETAG_HEADER},
            201: {"model": s.NetworkPut, "description": "Created", "headers": _ETAG_HEADER},
            **_WRITE_ERRORS,
            **_PRECONDITION_FAILED,
        },
        tags=["networks"],
        dependencies=[Depends(_writer)],
        summary="Store a network",
    )
    def put_network(
        spec: NetworkSpec,
        network_id: str = _id_path(),
        if_match: str | None = _if_match_param(),
        if_none_match: str | None = _if_none_match_param(_IF_NONE_MATCH_PUT_DOC),
    ):
        """Validate, store and index a network (200 replaced, 201 created).

        ``If-Match: "<version>"`` replaces only that version and ``If-None-Match: *`` creates
        only (412 otherwise); the check and the write are one transaction."""
        from planner.network import load_network

        cond = _Conditions(if_match, if_none_match)
        network = load_network(spec)  # validates references, terrains, geometry
        summary = {
            "nodes": len(spec.nodes),
            "edges": len(spec.edges),
            "chargers": len(spec.chargers),
        }
        try:
            doc = store.put(
                NETWORK,
                network_id,
                spec.model_dump_json(exclude_none=True),
                summary=summary,
                precondition=cond.precondition,
            )
        except VersionConflict as exc:
            raise cond.failure("network", network_id, exc.current) from exc
        service.networks.put(network_id, doc.revision, network)
        created = doc.version == 1
        return JSONResponse(
            {**_network_info(doc), "created": created},
            status_code=201 if created else 200,
            headers={"ETag": _etag(doc.version)},
        )

    @app.get(
        "/v1/networks/{network_id}",
        response_model=s.NetworkDocument,
        responses={200: {"headers": _ETAG_HEADER}, **_NOT_MODIFIED, **_READ_ERRORS},
        tags=["networks"],
    )
    def get_network(
        network_id: str = _id_path(),
        if_none_match: str | None = _if_none_match_param(_IF_NONE_MATCH_GET_DOC),
    ):
        """The stored network with its version (also as the ``ETag`` header)."""
        doc = store.get(NETWORK, network_id)
        etag, unchanged = _read_condition(doc, "network", network_id, if_none_match)
        if unchanged is not None:
            return unchanged
        head = json.dumps(_network_info(doc))[:-1]
        # The stored body is the validated NetworkSpec's JSON: embed it without re-parsing.
        return _json_response(f'{head}, "network": {doc.body}}}', headers=etag)

    @app.delete(
        "/v1/networks/{network_id}",
        response_model=s.Deleted,
        responses={**_WRITE_ERRORS, **_PRECONDITION_FAILED},
        tags=["networks"],
        dependencies=[Depends(_writer)],
    )
    def delete_network(network_id: str = _id_path(), if_match: str | None = _if_match_param()):
        """Delete a network and its observations (one transaction).

        With ``If-Match: "<version>"`` only that version is deleted (412 otherwise, also when
        the network is absent); ``If-Match: *`` needs it to exist."""
        cond = _Conditions(if_match)
        try:
            existed = store.delete(
                NETWORK,
                network_id,
                precondition=cond.precondition,
                cascade=[(OBSERVATIONS, network_id)],
            )
        except VersionConflict as exc:
            raise cond.failure("network", network_id, exc.current) from exc
        service.networks.drop(network_id)
        service.observations.drop(network_id)
        if not existed:
            raise _not_found("network", network_id, ("path", "network_id"))
        return {"id": network_id, "deleted": True}

    @app.get(
        "/v1/networks", response_model=s.NetworkPage, responses=_READ_ERRORS, tags=["networks"]
    )
    def list_networks(
        limit: int = Query(50, ge=1, le=1000, description="Page size"),
        offset: int = Query(0, ge=0, le=2**62, description="Items to skip"),
    ):
        items, total = store.list(NETWORK, limit=limit, offset=offset)
        return {
            "items": [_network_info(d) for d in items],
            **_page(total, limit, offset, len(items)),
        }

    # -- observations --------------------------------------------------------------------
    @app.post(
        "/v1/networks/{network_id}/observations",
        response_model=s.ObservationResponse,
        responses=_WRITE_ERRORS,
        tags=["networks"],
        dependencies=[Depends(_writer)],
        summary="Record GNSS traversals of a stored network",
    )
    def post_observations(req: s.ObservationRequest, network_id: str = _id_path()):
        """Traces of traversals -> per-edge consumption updates (the planner's observation
        rule); later route queries on this network use them."""
        from planner.observations import ObservationStore, observations_from_trace

        network = service.network(network_id, ("path", "network_id"))
        vehicle = service.vehicle(req.vehicle, req.vehicle_id)
        for i, t in enumerate(req.traces):
            service.check_points(len(t.time_s), ("body", "traces", i))
        recorded = []
        for i, t in enumerate(req.traces):
            try:
                with _numeric_failures(("body", "traces", i)):
                    recorded.extend(
                        observations_from_trace(network, _trace(t), vehicle, req.payload_kg)
                    )
            except PlannerError as exc:
                loc = ["body", "traces", i, *_field_loc(exc.field)]
                raise RequestValidationError(
                    [{"loc": loc, "msg": str(exc), "type": type(exc).__name__}]
                ) from exc
            except ValueError as exc:
                raise RequestValidationError(
                    [{"loc": ["body", "traces", i], "msg": str(exc), "type": "value_error"}]
                ) from exc
        obs_items = [_observation_kwargs(o) for o in recorded]

        def merge(current: Document | None):
            obs = ObservationStore.from_records(current.json()["records"] if current else [])
            for kw in obs_items:
                obs.record(**kw)
            records = obs.to_records()
            return json.dumps({"records": records}), {"edges": len(records)}

        doc = store.update(OBSERVATIONS, network_id, merge)
        return {
            "network_id": network_id,
            "traversals": int(sum(kw.get("count", 1) for kw in obs_items)),
            "edges_updated": len({(kw["source"], kw["target"]) for kw in obs_items}),
            "energy_wh": float(sum(kw["energy_wh"] * kw.get("count", 1) for kw in obs_items)),
            "version": doc.version,
        }

    @app.get(
        "/v1/networks/{network_id}/observations",
        response_model=s.ObservationsDocument,
        responses=_READ_ERRORS,
        tags=["networks"],
    )
    def get_observations(network_id: str = _id_path()):
        if store.revision(NETWORK, network_id) is None:
            raise _not_found("network", network_id, ("path", "network_id"))
        doc = store.get(OBSERVATIONS, network_id)
        if doc is None:
            return {"network_id": network_id, "version": 0, "updated_at": 0.0, "records": []}
        return {
            "network_id": network_id,
            "version": doc.version,
            "updated_at": doc.updated_at,
            "records": doc.json()["records"],
        }

    # -- vehicles ----------------------------------------------------------------------------
    @app.put(
        "/v1/vehicles/{vehicle_id}",
        response_model=s.VehicleDocument,
        responses={
            200: {"headers": _ETAG_HEADER},
            201: {"model": s.VehicleDocument, "description": "Created", "headers": _ETAG_HEADER},
            **_WRITE_ERRORS,
            **_PRECONDITION_FAILED,
        },
        tags=["vehicles"],
        dependencies=[Depends(_writer)],
    )
    def put_vehicle(
        vehicle: Vehicle,
        vehicle_id: str = _id_path(),
        if_match: str | None = _if_match_param(),
        if_none_match: str | None = _if_none_match_param(_IF_NONE_MATCH_PUT_DOC),
    ):
        """Store a vehicle (200 replaced, 201 created).

        ``If-Match: "<version>"`` replaces only that version and ``If-None-Match: *`` creates
        only (412 otherwise); the check and the write are one transaction."""
        cond = _Conditions(if_match, if_none_match)
        try:
            doc = store.put(
                VEHICLE,
                vehicle_id,
                vehicle.model_dump_json(exclude_none=True),
                summary={},
                precondition=cond.precondition,
            )
        except VersionConflict as exc:
            raise cond.failure("vehicle", vehicle_id, exc.current) from exc
        created = doc.version == 1
        return JSONResponse(
            _vehicle_doc(doc, created),
            status_code=201 if created else 200,
            headers={"ETag": _etag(doc.version)},
        )

    @app.get(
        "/v1/vehicles/{vehicle_id}",
        response_model=s.VehicleDocument,
        responses={200: {"headers": _ETAG_HEADER}, **_NOT_MODIFIED, **_READ_ERRORS},
        tags=["vehicles"],
    )
    def get_vehicle(
        vehicle_id: str = _id_path(),
        if_none_match: str | None = _if_none_match_param(_IF_NONE_MATCH_GET_DOC),
    ):
        """The stored vehicle with its version (also as the ``ETag`` header)."""
        doc = store.get(VEHICLE, vehicle_id)
        etag, unchanged = _read_condition(doc, "vehicle", vehicle_id, if_none_match)
        if unchanged is not None:
            return unchanged
        return JSONResponse(_vehicle_doc(doc), headers=etag)

    @app.delete(
        "/v1/vehicles/{vehicle_id}",
        response_model=s.Deleted,
        responses={**_WRITE_ERRORS, **_PRECONDITION_FAILED},
        tags=["vehicles"],
        dependencies=[Depends(_writer)],
    )
    def delete_vehicle(vehicle_id: str = _id_path(), if_match: str | None = _if_match_param()):
        """Delete a vehicle; with ``If-Match: "<version>"`` only that version (412 otherwise,
        also when it is absent; the check and the delete are one transaction)."""
        cond = _Conditions(if_match)
        try:
            existed = store.delete(VEHICLE, vehicle_id, precondition=cond.precondition)
        except VersionConflict as exc:
            raise cond.failure("vehicle", vehicle_id, exc.current) from exc
        if not existed:
            raise _not_found("vehicle", vehicle_id, ("path", "vehicle_id"))
        return {"id": vehicle_id, "deleted": True}

    @app.get(
        "/v1/vehicles", response_model=s.VehiclePage, responses=_READ_ERRORS, tags=["vehicles"]
    )
    def list_vehicles(
        limit: int = Query(50, ge=1, le=1000, description="Page size"),
        offset: int = Query(0, ge=0, le=2**62, description="Items to skip"),
    ):
        items, total = store.list(VEHICLE, limit=limit, offset=offset)
        full = [store.get(VEHICLE, d.id) for d in items]
        docs = [_vehicle_doc(d) for d in full if d is not None]
        return {"items": docs, **_page(total, limit, offset, len(items))}

    # -- estimates ---------------------------------------------------------------------------
    @app.post(
        "/v1/estimates",
        response_model=s.EstimateResponse,
        responses={**_READ_ERRORS, 415: {**_ERR, "description": "Unsupported media type"}},
        tags=["estimates"],
        summary="Power and trip energy from a GNSS trace",
        openapi_extra={
            "requestBody": {
                "required": True,
                "content": {
                    "application/json": {
                        "schema": {"$ref": "#/components/schemas/EstimateRequest"}
                    },
                    "multipart/form-data": {"schema": _MULTIPART_SCHEMA},
                },
            }
        },
    )
    async def post_estimate(request: Request):
        """A GNSS trace (JSON, or an uploaded CSV / GPX / NMEA file) and a vehicle -> average
        power, trip energy, the IPC series, the chosen queue size Q, how it was chosen
        (``q_rule``) and the noise estimate. ``auto_q: "speed"`` chooses Q against the trace's
        independent speed (``speed_mps``; for NMEA uploads the RMC speed over ground)."""
        ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
        if ctype == "multipart/form-data":
            trace, req = await _estimate_from_form(request, service)
            source = "file"
        elif ctype in ("application/json", "") or ctype.endswith("+json"):
            raw = await request.body()
            try:
                req = s.EstimateRequest.model_validate_json(raw)
            except ValidationError as exc:
                raise _validation_error(exc) from exc
            service.check_points(len(req.trace.time_s), ("body", "trace"))
            trace = _trace(req.trace)
            source = "json"
        else:
            raise _error(
                415,
                f"unsupported content type {ctype!r}: send JSON or multipart/form-data",
                ("header", "content-type"),
                "unsupported_media_type",
            )

        if req.auto_q == "speed":
            _check_speed_channel(trace, source)

        def compute():
            vehicle = service.vehicle(req.vehicle, req.vehicle_id)
            model = _vehicle_model(vehicle, req.terrain, ("body",))
            with _numeric_failures(("body", "trace")):
                return _estimate(
                    trace,
                    model,
                    req.method,
                    req.Q,
                    req.include_series,
                    req.auto_q,
                    req.speed_scale,
                )

        return await run_in_threadpool(compute)

    # -- calibrations ------------------------------------------------------------------------
    @app.post(
        "/v1/calibrations",
        response_model=s.CalibrationResponse,
        responses=_WRITE_ERRORS,
        tags=["calibrations"],
        summary="Identify Km, Kv and Kt per terrain from trials",
    )
    def post_calibration(req: s.CalibrationRequest, request: Request):
        """Trials with electrical monitoring (per-trial mean speed and power, by terrain), or
        recorded drives (``series``) with measured power and speed from the positions
        (``speed_source: "gnss"``) or from each drive's ``speed_mps`` channel (``"speed"``) ->
        vehicle parameters with 95 % confidence intervals, optionally stored as a vehicle
        (``store_as``; a write, so it needs the API key when one is configured)."""
        if req.store_as is not None:
            service.require_key(request)
        if req.series is not None:
            out, fitted = _calibrate_series(req, service)
        else:
            from energy_model.identification import identify_parameters

            speeds = [t.mean_speed_mps for t in req.trials]
            powers = [t.mean_power_w for t in req.trials]
            terrains = [t.terrain for t in req.trials]
            with _numeric_failures(("body", "trials")):
                fit = identify_parameters(speeds, powers, terrains)
            out = _calibration_out(fit, len(req.trials))
            fitted = {"Km": out["Km"], "Kv": out["Kv"], "Kt": out["Kt"]}
        if req.vehicle is not None:
            base = req.vehicle.model_dump()
            for key in ("drivetrain_efficiency", "regen_efficiency", "auxiliary_power_w"):
                if key in fitted:
                    base.pop(key)
            try:
                vehicle = Vehicle(**base, **fitted)
            except ValidationError as exc:
                raise RequestValidationError(
                    [
                        {
                            "loc": ["body"],
                            "msg": "the calibrated parameters do not make a valid vehicle: "
                            + "; ".join(f"{e['loc'][0]}: {e['msg']}" for e in exc.errors()),
                            "type": "value_error",
                        }
                    ]
                ) from exc
            out["vehicle"] = vehicle.model_dump()
            if req.store_as is not None:
                doc = store.put(
                    VEHICLE, req.store_as, vehicle.model_dump_json(exclude_none=True), summary={}
                )
                out["vehicle_id"] = req.store_as
                out["version"] = doc.version
        return out

    _patch_openapi(app)
    return app


@contextlib.contextmanager
def _numeric_failures(loc):
    """Numerical breakdowns on degenerate input (singular fits, overflow) -> 422 at ``loc``."""
    import numpy as np

    try:
        with np.errstate(all="ignore"):
            yield
    except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError, OverflowError) as exc:
        raise RequestValidationError(
            [
                {
                    "loc": list(loc),
                    "msg": f"the computation failed on this input ({type(exc).__name__}: {exc})",
                    "type": "numeric_failure",
                }
            ]
        ) from exc


def _observation_kwargs(o) -> dict:
    """One observation from ``observations_from_trace`` as ``ObservationStore.record`` kwargs."""
    keys = ("source", "target", "payload_kg", "energy_wh", "count")
    if isinstance(o, dict):
        d = dict(o)
    else:
        d = {k: getattr(o, k) for k in keys if hasattr(o, k)}
    return {k: d[k] for k in keys if k in d}


#: API speed source -> ``energy_model.calibration.calibrate(speed_source=...)``.
_SPEED_SOURCES = {"gnss": "gnss", "speed": "can"}


def _calibrate_series(req: s.CalibrationRequest, service: _Service) -> tuple[dict, dict]:
    """Fit the extended model to recorded drives (``energy_model.calibration.calibrate``),
    with speed from the positions (``"gnss"``) or each drive's ``speed_mps`` channel
    (``"speed"``, calibrate's ``"can"``)."""
    from energy_model.calibration import calibrate

    for i, tr in enumerate(req.series):
        service.check_points(len(tr.time_s), ("body", "series", i))
    traces = [_trace(tr) for tr in req.series]
    with _numeric_failures(("body", "series")):
        try:
            res = calibrate(
                traces,
                mass_kg=req.vehicle.mass_kg,
                speed_source=_SPEED_SOURCES[req.speed_source],
                terrain=req.terrain,
            )
        except (ValueError, KeyError) as exc:
            msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
            raise RequestValidationError(
                [{"loc": ["body", "series"], "msg": str(msg), "type": "value_error"}]
            ) from exc
    terrain = req.terrain
    params = {str(k): _finite(v) for k, v in res.parameters.items()}
    ci = {}
    for name, pair in res.ci95.items():
        key = f"Kt[{terrain}]" if name == "Kt" else str(name)
        ci[key] = [_finite(p) for p in pair]
    model = res.vehicle
    fitted = {
        "Km": float(model.Km),
        "Kv": float(model.Kv),
        "Kt": {terrain: float(model.kt(terrain))},
    }
    for key in ("drivetrain_efficiency", "regen_efficiency", "auxiliary_power_w"):
        if key in res.parameters:
            fitted[key] = float(getattr(model, key))
    out = {
        "Km": fitted["Km"],
        "Kv": fitted["Kv"],
        "Kt": fitted["Kt"],
        "confidence_intervals": ci,
        "residuals_w": [],
        "trials": len(traces),
        "vehicle": None,
        "vehicle_id": None,
        "version": None,
        "method": "series",
        "speed_source": req.speed_source,
        "parameters": params,
        "identifiability": {str(k): str(v) for k, v in res.identifiability.items()},
        "residual_rms_w": _finite(res.residual_rms_w),
        "gnss_speed_scale": _finite(res.gnss_speed_scale),
    }
    return out, fitted


def _calibration_out(fit, n_trials: int) -> dict:
    import numpy as np

    Kt = {str(k): float(v) for k, v in dict(fit.Kt).items()}
    ci_raw = getattr(fit, "confidence_intervals", None) or {}
    ci: dict[str, list[float | None]] = {}
    for name, value in dict(ci_raw).items():
        if isinstance(value, dict):  # {"Kt": {terrain: (lo, hi)}}
            for sub, pair in value.items():
                ci[f"{name}[{sub}]"] = [_finite(p) for p in pair]
        else:
            ci[str(name)] = [_finite(p) for p in value]
    residuals = getattr(fit, "residuals", None)
    if residuals is None:
        residuals = getattr(fit, "residuals_w", [])
    return {
        "Km": float(fit.Km),
        "Kv": float(fit.Kv),
        "Kt": Kt,
        "confidence_intervals": ci,
        "residuals_w": _series(np.asarray(residuals, dtype=float).ravel()),
        "trials": n_trials,
        "method": "means",
        "speed_source": None,
        "residual_rms_w": _finite(getattr(fit, "rmse_w", None)),
        "vehicle": None,
        "vehicle_id": None,
        "version": None,
    }


async def _estimate_from_form(request: Request, service: _Service):
    from starlette.datastructures import UploadFile

    try:
        form = await request.form(max_files=1, max_fields=20)
    except HTTPException:
        raise
    except Exception as exc:  # malformed multipart framing
        raise _error(422, f"malformed multipart body: {exc}", ("body",), "value_error") from exc
    upload = form.get("file")
    if not isinstance(upload, UploadFile):
        raise RequestValidationError(
            [
                {
                    "loc": ["body", "file"],
                    "msg": "upload the trace as the file field",
                    "type": "missing",
                }
            ]
        )
    fields: dict[str, Any] = {}
    for key in ("vehicle_id", "terrain", "method", "Q", "auto_q", "speed_scale", "include_series"):
        value = form.get(key)
        if isinstance(value, str) and value != "":
            fields[key] = value
    vehicle_txt = form.get("vehicle")
    if isinstance(vehicle_txt, str) and vehicle_txt != "":
        try:
            fields["vehicle"] = json.loads(vehicle_txt)
        except json.JSONDecodeError as exc:
            raise RequestValidationError(
                [
                    {
                        "loc": ["body", "vehicle"],
                        "msg": f"vehicle is not JSON: {exc}",
                        "type": "json_invalid",
                    }
                ]
            ) from exc
    fmt = form.get("format")
    if not isinstance(fmt, str) or fmt == "":
        name = (upload.filename or "").lower()
        for ext in (".gz", ""):
            name = name[: -len(ext)] if ext and name.endswith(ext) else name
        fmt = next((f for f in _FORMATS if name.endswith("." + f)), None)
        # None: read_trace tells the format from the content
    elif fmt not in _FORMATS:
        raise RequestValidationError(
            [
                {
                    "loc": ["body", "format"],
                    "msg": f"format must be one of {', '.join(_FORMATS)}",
                    "type": "enum",
                }
            ]
        )
    # Validate the other fields with the JSON model (a dummy trace stands in for the file).
    try:
        req = s.EstimateRequest.model_validate(
            {
                **fields,
                "trace": {"time_s": [0.0, 1.0], "lat_deg": [0.0, 0.0], "lon_deg": [0.0, 0.0]},
            }
        )
    except ValidationError as exc:
        raise _validation_error(exc) from exc
    data = await upload.read()

    def parse():
        from energy_model.io import read_trace

        try:
            return read_trace(data, format=fmt)
        except (ValueError, KeyError) as exc:
            msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
            raise RequestValidationError(
                [
                    {
                        "loc": ["body", "file"],
                        "msg": f"cannot read the trace ({fmt or 'format from content'}): {msg}",
                        "type": "value_error",
                    }
                ]
            ) from exc

    trace = await run_in_threadpool(parse)
    service.check_points(len(trace), ("body", "file"))
    return trace, req


def _patch_openapi(app: FastAPI) -> None:
    """Add the models used only through ``openapi_extra`` to the schema's components."""
    base = app.openapi

    def openapi():
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = base()
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        extra = s.EstimateRequest.model_json_schema(ref_template="#/components/schemas/{model}")
        for name, sub in extra.pop("$defs", {}).items():
            comps.setdefault(name, sub)
        comps.setdefault("EstimateRequest", extra)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi
