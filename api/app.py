"""The HTTP API: a thin FastAPI layer over :mod:`planner` and :mod:`energy_model`.

:func:`create_app` assembles the application from its parts; ``evplan serve`` runs it with
uvicorn. Everything is versioned under ``/v1``; the OpenAPI description is at
``/openapi.json`` and the interactive docs at ``/docs``.

Layout (as the FastAPI full-stack template):

- :mod:`api.core`: settings (:mod:`~api.core.config`), error shapes and the mapping of the
  library's exceptions (:mod:`~api.core.errors`), conditional requests
  (:mod:`~api.core.conditions`), the body limit, ``HEAD`` as ``GET`` without the body and
  ``OPTIONS`` / ``405`` with the full ``Allow`` of a path (:mod:`~api.core.middleware`), the
  SQLite store (:mod:`~api.core.store`) and the per-revision cache (:mod:`~api.core.cache`);
- :mod:`api.schemas`: request and response models;
- :mod:`api.services`: the work of every operation, on the library;
- :mod:`api.deps`: FastAPI dependencies (settings, repository, API key);
- :mod:`api.routes`: one router per resource (health, routes, networks with their
  observations, vehicles, estimates, calibrations).

Every operation that plans, estimates or calibrates parses its body and computes in the
bounded worker pool (:mod:`api.core.work`: a concurrency limit, a queue bound and a budget
per request, 503 past them): the event loop only reads requests and writes answers, so a
long search does not hold up ``/healthz`` or cheap requests. ``/readyz`` answers 503 until
the planner's kernels are compiled (in the background at start). Errors have one shape,
``{"detail": [{"loc": [...], "msg": "...", "type": "..."}]}`` (:mod:`api.core.errors`).
"""

from __future__ import annotations

import os
from contextlib import asynccontextmanager

from fastapi import FastAPI

from energy_model.vehicle import Vehicle
from planner.models import NetworkSpec

from .core.config import Settings, package_version
from .core.errors import install_error_handlers
from .core.middleware import BodyLimit, MethodsAndMediaTypes
from .core.store import Store
from .core.work import Readiness, WorkPool
from .routes import calibrations, estimates, health, networks, page, routes, vehicles
from .services.repository import Repository

__all__ = ["create_app", "Settings"]

_DESCRIPTION = (
    "Energy-aware route planning for off-road electric vehicles: battery-feasible "
    "routes with charging stops, power and trip energy estimated from GNSS positions, "
    "calibration of the tractive model, and stored networks and vehicles.\n\n"
    'Errors: `{"detail": [{"loc": [...], "msg": "...", "type": "..."}]}` '
    "with 422 (invalid field, unknown node or terrain), 404 (unknown id), 413 (too "
    "large), 401 (write without the API key), 412 (If-Match / If-None-Match does not "
    'hold).\n\nStored networks and vehicles carry their version as `ETag: "3"`; send '
    'it back as `If-Match: "3"` to write or delete only that version.'
)


def create_app(
    settings: Settings | str | os.PathLike | None = None,
    *,
    worker_processes: bool = False,
    **fields,
) -> FastAPI:
    """Build the evplan HTTP API.

    Parameters
    ----------
    settings : Settings, str, path-like or None
        The settings (:class:`api.core.config.Settings`); or, for short, the SQLite
        database file (created if absent), ``None`` for an in-memory database that lives as
        long as the app. The short forms read nothing from the environment; use
        ``Settings.from_environment()`` for that.
    worker_processes : bool
        Run the computations that hold the GIL for long (estimates of JSON traces) in worker
        processes of their own, started at the first such computation (about a second, once)
        (``evplan serve`` sets it; with ``work_processes`` off or an in-memory database they
        stay in the threads). An application built in-process (a test, an embedding)
        computes in its threads.
    **fields
        Settings fields given by name (``db_path``, ``api_key``, ``max_body_bytes``,
        ``max_trace_points``, ``work_workers``, ``work_budget_s``, ...); they replace those
        of ``settings``.

    Returns
    -------
    fastapi.FastAPI
        With ``state.settings``, ``state.repository`` (the store and its caches),
        ``state.work`` (the :class:`api.core.work.WorkPool` of every computation) and
        ``state.readiness`` (the kernel warm-up, started by the lifespan).

    Raises
    ------
    pydantic.ValidationError
        A setting is out of range (a ``ValueError``).
    """
    if isinstance(settings, Settings):
        if fields:
            settings = Settings.from_values(**{**settings.model_dump(), **fields})
    else:
        if settings is not None:
            fields.setdefault("db_path", os.fspath(settings))
        settings = Settings.from_values(**fields)

    store = Store(settings.db_path)
    repository = Repository(
        store,
        network_cache_size=settings.network_cache_size,
        vehicle_cache_size=settings.vehicle_cache_size,
    )
    readiness = Readiness()

    @asynccontextmanager
    async def lifespan(app):
        readiness.start(settings.warm_up)
        yield
        app.state.work.shutdown()

    app = FastAPI(
        title="evplan",
        version=package_version(),
        description=_DESCRIPTION,
        separate_input_output_schemas=False,
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.repository = repository
    app.state.readiness = readiness
    separate = worker_processes and settings.work_processes and settings.database != "memory"
    app.state.work = WorkPool(
        settings.work_workers,
        settings.work_queue,
        settings.work_budget_s,
        repository=repository,
        process_settings=settings.model_dump() if separate else None,
    )
    app.add_middleware(MethodsAndMediaTypes, router=app, other_media_types=("/v1/estimates",))
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    install_error_handlers(app)
    for module in (health, routes, networks, vehicles, estimates, calibrations, page):
        app.include_router(module.router)
    _document_models(
        app,
        (
            *estimates.REQUEST_MODELS,
            *routes.REQUEST_MODELS,
            *calibrations.REQUEST_MODELS,
            *networks.REQUEST_MODELS,
            NetworkSpec,
            Vehicle,
        ),
    )
    return app


def _header_schemas(schema: dict) -> None:
    """Header parameters are strings when present (a header is never JSON null): an optional
    header's ``anyOf: [X, null]`` becomes ``X`` with the parameter's own keywords (pattern,
    examples)."""
    for ops in schema.get("paths", {}).values():
        for op in ops.values():
            for param in op.get("parameters", ()) if isinstance(op, dict) else ():
                sub = param.get("schema", {})
                if param.get("in") != "header" or "anyOf" not in sub:
                    continue
                kinds = [k for k in sub["anyOf"] if k != {"type": "null"}]
                if len(kinds) == 1:
                    rest = {k: v for k, v in sub.items() if k != "anyOf"}
                    param["schema"] = {**kinds[0], **rest}


def _document_models(app: FastAPI, models) -> None:
    """Add models used only through ``openapi_extra`` (``$ref``) to the OpenAPI components,
    and state optional headers as plain strings (:func:`_header_schemas`)."""
    base = app.openapi

    def openapi():
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = base()
        _header_schemas(schema)
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        for model in models:
            extra = model.model_json_schema(ref_template="#/components/schemas/{model}")
            for name, sub in extra.pop("$defs", {}).items():
                comps.setdefault(name, sub)
            comps.setdefault(model.__name__, extra)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi
