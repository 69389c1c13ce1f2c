"""``evplan serve``: run the HTTP API with uvicorn."""

from __future__ import annotations

import os

HELP = "run the HTTP API (FastAPI + uvicorn) on a SQLite database"
DESCRIPTION = """\
Run the evplan HTTP API: route planning, stored networks and vehicles, GNSS energy
estimates, calibrations and per-edge observations, versioned under /v1, with OpenAPI docs
at /docs and a health check at /healthz.

Stored documents persist in the SQLite file given by --db (or $EVPLAN_DB); without either,
an in-memory database is used and everything is lost at exit. With --api-key (or
$EVPLAN_API_KEY) every write needs the header "X-API-Key: KEY".

examples:
  evplan serve --db evplan.sqlite
  evplan serve --host 0.0.0.0 --port 8080 --db data/evplan.sqlite --api-key s3cret
"""


def add_arguments(parser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    parser.add_argument(
        "--db",
        default=os.environ.get("EVPLAN_DB"),
        help="SQLite database file, created if absent (default $EVPLAN_DB, else in memory)",
    )
    parser.add_argument(
        "--api-key",
        default=os.environ.get("EVPLAN_API_KEY"),
        help="require this key for writes (default $EVPLAN_API_KEY, else no key)",
    )
    parser.add_argument(
        "--workers", type=int, default=1, help="worker processes (default 1; needs --db if > 1)"
    )
    parser.add_argument(
        "--max-body-mb", type=float, default=64.0, help="largest request body [MiB] (default 64)"
    )
    parser.add_argument(
        "--max-trace-points",
        type=int,
        default=200_000,
        help="largest GNSS trace accepted [samples] (default 200000)",
    )
    parser.add_argument(
        "--log-level",
        default="info",
        choices=["critical", "error", "warning", "info", "debug"],
        help="uvicorn log level (default info)",
    )
    parser.add_argument("--no-access-log", action="store_true", help="do not log every request")


def app_from_env():
    """Application factory for uvicorn workers: settings come from environment variables."""
    from api.app import create_app

    return create_app(
        os.environ.get("EVPLAN_DB") or None,
        api_key=os.environ.get("EVPLAN_API_KEY") or None,
        max_body_bytes=int(os.environ.get("EVPLAN_MAX_BODY_BYTES", 64 * 1024 * 1024)),
        max_trace_points=int(os.environ.get("EVPLAN_MAX_TRACE_POINTS", 200_000)),
    )


def _best(module: str, fallback: str) -> str:
    import importlib.util

    return module if importlib.util.find_spec(module) is not None else fallback


def run(args) -> int:
    import uvicorn

    if not 0 < args.port < 65536:
        raise ValueError(f"--port must be in 1-65535, got {args.port}")
    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    if args.max_body_mb <= 0:
        raise ValueError("--max-body-mb must be positive")
    if args.max_trace_points < 2:
        raise ValueError("--max-trace-points must be at least 2")
    if args.api_key is not None and args.api_key == "":
        args.api_key = None
    if args.workers > 1 and not args.db:
        raise ValueError("--workers > 1 needs --db: workers cannot share an in-memory database")
    if args.db:
        from pathlib import Path

        parent = Path(args.db).resolve().parent
        if not parent.is_dir():
            raise FileNotFoundError(f"--db: directory does not exist: {parent}")

    # Workers (separate processes) build the app from the environment, so pass settings there.
    os.environ["EVPLAN_DB"] = args.db or ""
    os.environ["EVPLAN_API_KEY"] = args.api_key or ""
    os.environ["EVPLAN_MAX_BODY_BYTES"] = str(int(args.max_body_mb * 1024 * 1024))
    os.environ["EVPLAN_MAX_TRACE_POINTS"] = str(args.max_trace_points)
    uvicorn.run(
        "api.commands.serve:app_from_env",
        factory=True,
        host=args.host,
        port=args.port,
        workers=args.workers,
        loop=_best("uvloop", "asyncio"),
        http=_best("httptools", "h11"),
        log_level=args.log_level,
        access_log=not args.no_access_log,
    )
    return 0
