"""Settings of the HTTP service, one object for every way of configuring it.

:class:`Settings` is read from environment variables (prefix ``EVPLAN_``: ``EVPLAN_DB``,
``EVPLAN_API_KEY``, ``EVPLAN_MAX_BODY_BYTES``, ...) by :meth:`Settings.from_environment`, and
``evplan serve`` fills the same object from its flags (a flag wins over the environment, the
environment over the default). Each default is written once, here; ``evplan serve --help``
shows them from this class. :func:`api.app.create_app` takes a :class:`Settings`.
"""

from __future__ import annotations

from contextvars import ContextVar
from typing import Literal

from pydantic import AliasChoices, Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["API_VERSION", "ENV_PREFIX", "LogLevel", "Settings", "package_version"]

API_VERSION = "1.0.0"
"""Version of the HTTP API (the ``/v1`` paths), reported by ``/healthz`` as ``api_version``."""


def package_version() -> str:
    """The installed ``evplan`` package's version (its metadata), reported by ``/healthz``
    and OpenAPI; ``"unknown"`` when the package is not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("evplan")
    except PackageNotFoundError:
        return "unknown"


ENV_PREFIX = "EVPLAN_"
"""Prefix of the environment variables of :class:`Settings`."""

_READ_ENVIRONMENT: ContextVar[bool] = ContextVar("read_environment", default=True)

LogLevel = Literal["critical", "error", "warning", "info", "debug"]


class Settings(BaseSettings):
    """Configuration of the HTTP service (the application and its uvicorn server).

    Attributes
    ----------
    db_path : str or None
        SQLite database file, created with its tables if absent, or a PostgreSQL URL
        ``postgresql://USER[:PASSWORD]@HOST:PORT/DB`` (shared by several instances); ``None``
        (or an empty ``EVPLAN_DB``) for an in-memory database that lives as long as the
        application.
    api_key : str or None
        When set, every write (PUT, DELETE, observations, stored calibrations) must carry it
        as ``X-API-Key`` or ``Authorization: Bearer``; reads and route queries stay open. An
        empty value means no key.
    max_body_bytes : int
        Largest accepted request body [bytes]; larger gets 413.
    max_trace_points : int
        Largest accepted GNSS trace [samples]; larger gets 413.
    max_upload_bytes : int
        Largest uploaded trace file after decompression [bytes]; larger gets 413 as soon
        as that many bytes have been decompressed.
    work_workers : int
        Computations (route searches, estimates, calibrations, observations) run at once
        [threads].
    work_queue : int
        Computations that may wait for a worker [requests]; more get 503.
    work_budget_s : float
        Longest a computation may wait and run [s]; longer gets 503 naming the budget.
    work_processes : bool
        Run the computations that hold the GIL for long (estimates of JSON traces) in
        ``work_workers`` worker processes, each with its own interpreter and a connection
        to the same database, so ``/healthz`` and cheap requests do not wait for the GIL;
        only with a database file or server (an in-memory database stays in one process,
        and they run in the worker threads).
    warm_up : bool
        Compile (or load from numba's cache) the planner's kernels in the background at
        start; ``/readyz`` answers 503 until done.
    network_cache_size : int
        Loaded networks (and observation stores) kept in memory [networks].
    vehicle_cache_size : int
        Parsed stored vehicles kept in memory [vehicles].
    host, port, workers, log_level, access_log
        The uvicorn server of ``evplan serve``: interface, TCP port, worker processes
        (more than one needs ``db_path``), log level and per-request logging.
    """

    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX, frozen=True, extra="forbid", validate_by_name=True
    )

    db_path: str | None = Field(
        None,
        validation_alias=AliasChoices(f"{ENV_PREFIX}DB"),
        description="SQLite database file, created if absent, or postgresql://USER@HOST:PORT/DB;"
        " empty or None: in memory",
    )
    api_key: str | None = Field(None, description="Key every write must carry; None: no key")
    max_body_bytes: int = Field(64 * 1024 * 1024, gt=0, description="Largest body [bytes]")
    max_trace_points: int = Field(200_000, ge=2, description="Largest trace [samples]")
    max_upload_bytes: int = Field(
        64 * 1024 * 1024, gt=0, description="Largest trace file after decompression [bytes]"
    )
    work_workers: int = Field(2, ge=1, le=256, description="Computations at once [threads]")
    work_queue: int = Field(16, ge=0, le=100_000, description="Computations waiting [requests]")
    work_budget_s: float = Field(
        60.0, gt=0, le=86_400, allow_inf_nan=False, description="Budget per computation [s]"
    )
    work_processes: bool = Field(
        True, description="GIL-bound computations in worker processes (database file or server)"
    )
    warm_up: bool = Field(True, description="Compile the planner kernels at start")
    network_cache_size: int = Field(16, ge=1, description="Loaded networks kept [networks]")
    vehicle_cache_size: int = Field(256, ge=1, description="Parsed vehicles kept [vehicles]")
    host: str = Field("127.0.0.1", min_length=1, description="Interface to bind")
    port: int = Field(8000, ge=1, le=65535, description="TCP port")
    workers: int = Field(1, ge=1, le=256, description="Worker processes")
    log_level: LogLevel = Field("info", description="uvicorn log level")
    access_log: bool = Field(True, description="Log every request")

    @field_validator("db_path", "api_key", mode="before")
    @classmethod
    def _empty_is_none(cls, value):
        return None if value == "" else value

    @model_validator(mode="after")
    def _workers_share_a_file(self):
        if self.workers > 1 and self.db_path is None:
            raise ValueError(
                "workers > 1 needs a database file (db_path: evplan serve --db, EVPLAN_DB): "
                "workers cannot share an in-memory database"
            )
        return self

    @classmethod
    def settings_customise_sources(
        cls, settings_cls, init_settings, env_settings, dotenv_settings, file_secret_settings
    ):
        # keywords first, then EVPLAN_* variables (unless built by from_values); no .env file
        if not _READ_ENVIRONMENT.get():
            return (init_settings,)
        return (init_settings, env_settings)

    @classmethod
    def from_environment(cls, **fields) -> Settings:
        """``fields``, then the ``EVPLAN_*`` environment variables, then the defaults."""
        return cls(**fields)

    @classmethod
    def from_values(cls, **fields) -> Settings:
        """``fields`` and the defaults; the environment is not read."""
        token = _READ_ENVIRONMENT.set(False)
        try:
            return cls(**fields)
        finally:
            _READ_ENVIRONMENT.reset(token)

    @classmethod
    def default(cls, name: str):
        """The default value of a field (for help texts)."""
        return cls.model_fields[name].default

    @classmethod
    def environment_name(cls, name: str) -> str:
        """The environment variable of a field: ``"db_path"`` -> ``"EVPLAN_DB"``."""
        alias = cls.model_fields[name].validation_alias
        if isinstance(alias, AliasChoices):
            return str(alias.choices[0])
        return f"{ENV_PREFIX}{name.upper()}"

    def to_environment(self) -> dict[str, str]:
        """Every field as its environment variable (``None`` as empty), for worker processes
        that build their settings with :meth:`from_environment`."""
        out = {}
        for name in type(self).model_fields:
            value = getattr(self, name)
            if value is None:
                text = ""
            elif isinstance(value, bool):
                text = "true" if value else "false"
            else:
                text = str(value)
            out[self.environment_name(name)] = text
        return out

    @property
    def database(self) -> str:
        """``"postgresql"`` for a server URL, ``"sqlite"`` for a database file, ``"memory"``
        otherwise (as ``/healthz`` says)."""
        from .store import is_postgres_url

        if is_postgres_url(self.db_path):
            return "postgresql"
        return "memory" if self.db_path in (None, ":memory:") else "sqlite"
