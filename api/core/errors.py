"""Error responses of the HTTP API: one body shape, and the one mapping of library exceptions.

Every error has the body ``{"detail": [{"loc": [...], "msg": "...", "type": "..."}]}``
(:class:`api.schemas.responses.ErrorBody`), ``loc`` a path into the request (``["body",
"edges", 3, "terrain"]``, ``["path", "network_id"]``, ``["header", "if-match"]``):

- 422: a field is missing, malformed or out of range, a node or terrain is unknown, the
  computation broke down on the input (``type`` ``numeric_failure``);
- 404: an unknown stored id (a path id, or ``network_id`` / ``vehicle_id`` in a body);
- 413: the body exceeds ``max_body_bytes`` or a trace exceeds ``max_trace_points``;
- 401: a write without the API key when one is configured;
- 415: a body that is neither JSON nor (for estimates) multipart form data;
- 412: ``If-Match`` / ``If-None-Match`` does not hold for a stored document;
- 503: the database cannot be reached (a PostgreSQL server down or restarting), the worker
  pool is full, or a computation ran past the work budget
  (:class:`planner.errors.BudgetExceeded`, :func:`over_budget`: the message names the budget
  and the setting), with ``Retry-After``; the service answers again as soon as the
  database does.

Library exceptions are mapped to HTTP here and nowhere else: :class:`planner.errors.PlannerError`
(``NetworkFormatError``, ``UnknownNode``, ``UnknownTerrain``) and
:class:`energy_model.vehicle.VehicleError` (``UnknownTerrainError``) become 422 located by their
``field`` (read with :func:`energy_model.checks.parse_location`), any other ``ValueError``
422 at the body. Inside the services, :func:`errors_at` and :func:`numeric_failures` locate
them at the part of the request being worked on (one trace of several, the uploaded file).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException

from energy_model.checks import format_location, parse_location
from energy_model.vehicle import UnknownTerrainError, VehicleError
from planner.errors import BudgetExceeded, PlannerError, PlannerFault

from ..schemas.responses import ErrorBody
from .store import StoreUnavailable

__all__ = [
    "ApiError",
    "InvalidInput",
    "NotFound",
    "Overloaded",
    "TooLarge",
    "Unauthorized",
    "PreconditionFailed",
    "UnsupportedMediaType",
    "clean_errors",
    "error_item",
    "errors_at",
    "numeric_failures",
    "over_budget",
    "error_parts",
    "error_responses",
    "install_error_handlers",
]

Loc = Sequence[str | int]


# --------------------------------------------------------------------------------------------
# errors raised by the service layer
# --------------------------------------------------------------------------------------------
class ApiError(HTTPException):
    """An error response with one located problem.

    Parameters
    ----------
    msg : str
        What is wrong.
    loc : sequence of str or int
        Where, as a path into the request.
    type : str, optional
        Machine-readable kind of problem; the class's default if absent.
    headers : dict, optional
        Response headers.
    """

    status = 422
    kind = "value_error"

    def __init__(self, msg: str, loc: Loc = (), *, type: str | None = None, headers=None):
        item = {"loc": list(loc), "msg": msg, "type": type or self.kind}
        super().__init__(status_code=self.status, detail=[item], headers=headers)


class InvalidInput(ApiError):
    """422: a field is wrong."""


class NotFound(ApiError):
    """404: no stored document of this kind has this id."""

    status, kind = 404, "not_found"

    def __init__(self, what: str, doc_id: str, loc: Loc):
        super().__init__(f"no {what} with id {doc_id!r}", loc)


class TooLarge(ApiError):
    """413: the body or a trace is over its limit."""

    status, kind = 413, "too_large"

    def __init__(self, msg: str = "request body too large", loc: Loc = ("body",)):
        super().__init__(msg, loc)


class Unauthorized(ApiError):
    """401: a write without the configured API key."""

    status, kind = 401, "unauthorized"

    def __init__(self):
        super().__init__(
            "this write needs the API key (X-API-Key header or Authorization: Bearer)",
            ("header", "X-API-Key"),
            headers={"WWW-Authenticate": "Bearer"},
        )


class PreconditionFailed(ApiError):
    """412: ``If-Match`` / ``If-None-Match`` does not hold."""

    status, kind = 412, "precondition_failed"


class Overloaded(ApiError):
    """503: the worker pool is full or the request ran over its work budget."""

    status, kind = 503, "overloaded"

    def __init__(self, msg: str, retry_after_s: int = 1, loc: Loc = ()):
        super().__init__(msg, loc, headers={"Retry-After": str(int(retry_after_s))})


def over_budget(budget_s: float) -> Overloaded:
    """The 503 of a computation past the work budget, naming the budget and its setting.

    Parameters
    ----------
    budget_s : float
        The work budget of the request [s] (``work_budget_s``).
    """
    return Overloaded(
        f"the request did not finish within the work budget of {budget_s:g} s "
        "(work_budget_s: evplan serve --work-budget-s, EVPLAN_WORK_BUDGET_S): ask a "
        "smaller query or raise the budget",
        retry_after_s=int(max(1, budget_s)),
    )


class UnsupportedMediaType(ApiError):
    """415: a body in a format the operation does not read."""

    status, kind = 415, "unsupported_media_type"


# --------------------------------------------------------------------------------------------
# library exceptions -> located problems
# --------------------------------------------------------------------------------------------
_NUMERIC_FAILURES: tuple[type[BaseException], ...] = (
    FloatingPointError,
    ZeroDivisionError,
    OverflowError,
)


def _numeric_types() -> tuple[type[BaseException], ...]:
    import numpy as np

    return (np.linalg.LinAlgError, *_NUMERIC_FAILURES)


def clean_errors(errors: Iterable[dict], prefix: Loc = ()) -> list[dict]:
    """pydantic / FastAPI error dicts as ``{"loc", "msg", "type"}`` items under ``prefix``."""
    out = []
    for e in errors:
        loc = [p if isinstance(p, int | str) else str(p) for p in e.get("loc", ())]
        out.append(
            {"loc": [*prefix, *loc], "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
        )
    return out


def error_item(exc: BaseException, loc: Loc = ("body",), *, fields: bool = True) -> dict:
    """The located problem of a library exception (the one mapping of this module).

    Parameters
    ----------
    exc : Exception
        A :class:`planner.errors.PlannerError`, :class:`energy_model.vehicle.VehicleError`,
        pydantic ``ValidationError``, ``ValueError`` or ``KeyError``.
    loc : sequence of str or int
        Location of the part of the request the exception is about.
    fields : bool
        Append the exception's own ``field`` to ``loc`` (False: keep it in the message).
    """
    if isinstance(exc, PlannerError):
        where = parse_location(exc.field) if fields else []
        return {"loc": [*loc, *where], "msg": str(exc), "type": type(exc).__name__}
    if isinstance(exc, VehicleError):
        where = parse_location(exc.field) if fields else []
        msg = exc.problem if fields else str(exc)
        missing = isinstance(exc, UnknownTerrainError) and exc.terrain is None
        if missing and where:
            msg = f"{msg} in {format_location(where)}"
        return {"loc": [*loc, *where], "msg": msg, "type": "missing" if missing else "value_error"}
    if isinstance(exc, ValidationError):
        msg = "; ".join(f"{format_location(e['loc'])}: {e['msg']}" for e in exc.errors())
        return {"loc": list(loc), "msg": msg, "type": "value_error"}
    if isinstance(exc, KeyError) and exc.args:
        return {"loc": list(loc), "msg": str(exc.args[0]), "type": "value_error"}
    return {"loc": list(loc), "msg": str(exc), "type": "value_error"}


@contextlib.contextmanager
def errors_at(loc: Loc, *, context: str | None = None, fields: bool = True):
    """Inside: library exceptions (:func:`error_item`, ``KeyError`` too) -> 422 at ``loc``.

    Parameters
    ----------
    loc : sequence of str or int
        Location of the input being processed (``["body", "traces", 2]``).
    context : str, optional
        Written before the exception's message (``"cannot read the trace (csv)"``).
    fields : bool
        Locate by the exception's own ``field`` below ``loc`` (as :func:`error_item`).
    """
    try:
        yield
    except (PlannerError, ValueError, KeyError) as exc:
        if isinstance(exc, (BudgetExceeded, PlannerFault, *_numeric_types())):
            raise
        item = error_item(exc, loc, fields=fields)
        if context:
            item["msg"] = f"{context}: {item['msg']}"
        raise RequestValidationError([item]) from exc


@contextlib.contextmanager
def numeric_failures(loc: Loc):
    """Numerical breakdowns on degenerate input (singular fits, overflow) -> 422 at ``loc``.

    Floating-point warnings are silenced inside (``numpy.errstate(all="ignore")``): results
    are checked for finiteness by the code that uses them.
    """
    import numpy as np

    try:
        with np.errstate(all="ignore"):
            yield
    except _numeric_types() as exc:
        raise RequestValidationError(
            [
                {
                    "loc": list(loc),
                    "msg": f"the computation failed on this input ({type(exc).__name__}: {exc})",
                    "type": "numeric_failure",
                }
            ]
        ) from exc


# --------------------------------------------------------------------------------------------
# OpenAPI and handlers
# --------------------------------------------------------------------------------------------
_DESCRIPTIONS = {
    401: "Missing or wrong API key",
    404: "Unknown id",
    412: "If-Match or If-None-Match does not hold for the stored document",
    413: "Body or trace too large",
    415: "Unsupported media type",
    422: "Invalid input; loc names the field",
    503: "Busy, over the work budget, or not ready yet (Retry-After says when to retry)",
}


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` of these error codes, each with the :class:`ErrorBody` model."""
    return {code: {"model": ErrorBody, "description": _DESCRIPTIONS[code]} for code in codes}


def _body(detail: list[dict], status: int, headers=None) -> JSONResponse:
    return JSONResponse({"detail": detail}, status_code=status, headers=headers)


def error_parts(exc: BaseException) -> tuple[int, list[dict], dict | None] | None:
    """Status, ``detail`` items and headers of the response to ``exc``: the one mapping of
    this module, used by the application's handlers and by computations run in a separate
    process (whose exceptions are answered from these parts); None for an exception that is
    not an answer (a bug: 500)."""
    if isinstance(exc, RequestValidationError):
        return 422, clean_errors(exc.errors()), None
    if isinstance(exc, HTTPException):
        detail = exc.detail
        if exc.status_code == 400:  # FastAPI/Starlette: a body that cannot be decoded at all
            msg = f"the body cannot be decoded ({detail}): send UTF-8 JSON"
            return 422, [{"loc": ["body"], "msg": msg, "type": "json_invalid"}], None
        if not isinstance(detail, list):
            detail = [{"loc": [], "msg": str(detail), "type": "http_error"}]
        headers = getattr(exc, "headers", None)
        return exc.status_code, detail, dict(headers) if headers else None
    if isinstance(exc, BudgetExceeded):
        err = over_budget(exc.budget_s)
        return err.status_code, err.detail, err.headers
    if isinstance(exc, StoreUnavailable):
        item = {"loc": [], "msg": str(exc), "type": "database_unavailable"}
        return 503, [item], {"Retry-After": "1"}
    if isinstance(exc, ValidationError):
        return 422, clean_errors(exc.errors(include_url=False), ("body",)), None
    if isinstance(exc, PlannerFault):  # valid input, a fault of ours: not the client's
        msg = f"{exc} (a fault of the planner, not of the request)"
        return 500, [{"loc": [], "msg": msg, "type": "internal_error"}], None
    if isinstance(exc, PlannerError | VehicleError | ValueError):
        return 422, [error_item(exc, ("body",))], None
    return None


async def _on_error(request: Request, exc: Exception):
    parts = error_parts(exc)
    if parts is None:  # pragma: no cover - only the classes above are registered
        raise exc
    status, detail, headers = parts
    return _body(detail, status, headers)


def install_error_handlers(app: FastAPI) -> None:
    """Render every error of ``app`` in the one shape (module docstring)."""
    for cls in (
        RequestValidationError,
        HTTPException,
        PlannerError,
        BudgetExceeded,
        VehicleError,
        ValidationError,
        ValueError,
        StoreUnavailable,
    ):
        app.add_exception_handler(cls, _on_error)
