"""``evplan serve``: run the HTTP API with uvicorn."""

from __future__ import annotations

import os

HELP = "run the HTTP API (FastAPI + uvicorn) on a SQLite database"
DESCRIPTION = """\
Run the evplan HTTP API: route planning, stored networks and vehicles, GNSS energy
estimates, calibrations and per-edge observations, versioned under /v1, with OpenAPI docs
at /docs and a health check at /healthz.

Stored documents persist in the SQLite file given by --db (or $EVPLAN_DB), or in the
PostgreSQL database of a URL --db postgresql://USER@HOST:PORT/DB, which several instances can
share; without either, an in-memory database is used and everything is lost at exit. With
--api-key (or $EVPLAN_API_KEY) every write needs the header "X-API-Key: KEY".

Every option can also be set by an environment variable (shown with each option); an option
given here wins over the environment.

Computations (route searches, estimates, calibrations, observations) run in a bounded pool
of threads beside the event loop: --work-workers at once, --work-queue waiting, each within
--work-budget-s seconds; past these limits a request gets 503 naming the limit, while
/healthz and stored-document reads keep answering. With a database file or server, trace
estimates and route searches that run in Python (curved chargers, multi-stop jobs) run in
--work-workers worker processes of their own (--no-work-processes: in the threads).

examples:
  evplan serve --db evplan.sqlite
  evplan serve --db evplan.sqlite --work-workers 4 --work-queue 32 --work-budget-s 20
  evplan serve --host 0.0.0.0 --port 8080 --db data/evplan.sqlite --api-key s3cret
"""

#: Flag -> Settings field, for messages.
_FLAGS = {
    "db_path": "--db",
    "api_key": "--api-key",
    "max_body_bytes": "--max-body-mb",
    "max_trace_points": "--max-trace-points",
    "work_workers": "--work-workers",
    "work_queue": "--work-queue",
    "work_budget_s": "--work-budget-s",
    "work_processes": "--no-work-processes",
    "host": "--host",
    "port": "--port",
    "workers": "--workers",
    "log_level": "--log-level",
    "access_log": "--no-access-log",
}


def _default(name: str) -> str:
    """``default X; $EVPLAN_Y`` of a settings field, for the help text."""
    from api.core.config import Settings

    value = Settings.default(name)
    if name == "max_body_bytes":
        value = f"{value / 2**20:g}"
    return f"default {value}; ${Settings.environment_name(name)}"


def add_arguments(parser) -> None:
    from typing import get_args

    from api.core.config import LogLevel, Settings

    parser.add_argument("--host", default=None, help=f"interface to bind ({_default('host')})")
    parser.add_argument("--port", type=int, default=None, help=f"TCP port ({_default('port')})")
    parser.add_argument(
        "--db",
        default=None,
        help="SQLite database file, created if absent, or postgresql://USER@HOST:PORT/DB "
        f"(${Settings.environment_name('db_path')}, else in memory)",
    )
    parser.add_argument(
        "--api-key",
        default=None,
        help=f"require this key for writes (${Settings.environment_name('api_key')}, else no key)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help=f"worker processes, more than 1 needs --db ({_default('workers')})",
    )
    parser.add_argument(
        "--max-body-mb",
        type=float,
        default=None,
        help=f"largest request body [MiB] ({_default('max_body_bytes')}, in bytes)",
    )
    parser.add_argument(
        "--max-trace-points",
        type=int,
        default=None,
        help=f"largest GNSS trace accepted [samples] ({_default('max_trace_points')})",
    )
    parser.add_argument(
        "--work-workers",
        type=int,
        default=None,
        help="computations (route searches, estimates, calibrations) run at once in each "
        f"worker process [threads] ({_default('work_workers')})",
    )
    parser.add_argument(
        "--work-queue",
        type=int,
        default=None,
        help="computations that may wait for a computation thread; more get 503 [requests] "
        f"({_default('work_queue')})",
    )
    parser.add_argument(
        "--work-budget-s",
        type=float,
        default=None,
        help="longest a computation may wait and run; longer gets 503 naming the budget [s] "
        f"({_default('work_budget_s')})",
    )
    parser.add_argument(
        "--no-work-processes",
        action="store_true",
        default=None,
        help="compute estimates and curved or multi-stop route searches in the worker threads "
        "of the server process, not in worker "
        f"processes (${Settings.environment_name('work_processes')}=false)",
    )
    parser.add_argument(
        "--log-level",
        default=None,
        choices=list(get_args(LogLevel)),
        help=f"uvicorn log level ({_default('log_level')})",
    )
    parser.add_argument(
        "--no-access-log",
        action="store_true",
        default=None,
        help=f"do not log every request (${Settings.environment_name('access_log')}=false)",
    )


def settings_from_args(args):
    """The service settings: the flags given, then ``EVPLAN_*`` variables, then defaults.

    Raises
    ------
    ValueError
        A value out of range, naming the flag.
    """
    from pydantic import ValidationError

    from api.core.config import Settings

    given = {
        "host": args.host,
        "port": args.port,
        "db_path": args.db,
        "api_key": args.api_key,
        "workers": args.workers,
        "max_trace_points": args.max_trace_points,
        "work_workers": args.work_workers,
        "work_queue": args.work_queue,
        "work_budget_s": args.work_budget_s,
        "log_level": args.log_level,
    }
    if args.max_body_mb is not None:
        if not args.max_body_mb > 0:
            raise ValueError("--max-body-mb must be positive")
        given["max_body_bytes"] = int(args.max_body_mb * 1024 * 1024)
    if args.no_access_log:
        given["access_log"] = False
    if args.no_work_processes:
        given["work_processes"] = False
    try:
        return Settings.from_environment(**{k: v for k, v in given.items() if v is not None})
    except ValidationError as exc:
        err = exc.errors()[0]
        msg = err["msg"].removeprefix("Value error, ")
        if not err["loc"]:
            raise ValueError(msg) from None
        name = str(err["loc"][0])
        flag = _FLAGS.get(name, name)
        raise ValueError(f"{flag} (or ${Settings.environment_name(name)}): {msg}") from None


def app_from_env():
    """Application factory for uvicorn workers: the settings come from the environment."""
    from api.app import create_app
    from api.core.config import Settings

    return create_app(Settings.from_environment(), worker_processes=True)


def _best(module: str, fallback: str) -> str:
    import importlib.util

    return module if importlib.util.find_spec(module) is not None else fallback


def run(args) -> int:
    import uvicorn

    settings = settings_from_args(args)
    from api.core.store import is_postgres_url

    if settings.db_path and not is_postgres_url(settings.db_path):
        from pathlib import Path

        if Path(settings.db_path).is_dir():
            raise ValueError(f"--db: is a directory, not a database file: {settings.db_path}")
        parent = Path(settings.db_path).resolve().parent
        if not parent.is_dir():
            raise FileNotFoundError(f"--db: directory does not exist: {parent}")
    if is_postgres_url(settings.db_path):
        from api.core.store import StoreError, open_store

        try:  # the server answers, and the schema is migrated once before the workers start
            open_store(settings.db_path).close()
        except StoreError as exc:
            raise ValueError(f"--db: {exc}") from None
    # Workers (separate processes) build the app from the environment: pass the settings there.
    os.environ.update(settings.to_environment())
    uvicorn.run(
        "api.commands.serve:app_from_env",
        factory=True,
        host=settings.host,
        port=settings.port,
        workers=settings.workers,
        loop=_best("uvloop", "asyncio"),
        http=_best("httptools", "h11"),
        log_level=settings.log_level,
        access_log=settings.access_log,
    )
    return 0
