"""FastAPI dependencies of the routes: settings, the repository, the API key, stored ids."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Path, Request, Security
from fastapi.security import APIKeyHeader, HTTPBearer

from .core.config import Settings
from .core.errors import Unauthorized
from .schemas.requests import ID_PATTERN
from .services.repository import Repository

__all__ = [
    "RepositoryDep",
    "SettingsDep",
    "WriteAccess",
    "check_api_key",
    "doc_id_path",
    "get_repository",
    "get_settings",
]

api_key_header = APIKeyHeader(
    name="X-API-Key",
    auto_error=False,
    description="The service's API key (evplan serve --api-key, EVPLAN_API_KEY), needed by "
    "every write when one is configured; or send it as Authorization: Bearer KEY",
)
bearer_key = HTTPBearer(
    auto_error=False,
    description="The API key as a bearer token (Authorization: Bearer KEY), instead of X-API-Key",
)


async def get_settings(request: Request) -> Settings:
    """The application's settings (``app.state.settings``)."""
    return request.app.state.settings


async def get_repository(request: Request) -> Repository:
    """The application's store and caches (``app.state.repository``)."""
    return request.app.state.repository


SettingsDep = Annotated[Settings, Depends(get_settings)]
RepositoryDep = Annotated[Repository, Depends(get_repository)]


def check_api_key(request: Request, settings: Settings) -> None:
    """401 unless the request carries the configured key (``X-API-Key: KEY`` or
    ``Authorization: Bearer KEY``); nothing to check without a configured key."""
    if settings.api_key is None:
        return
    given = request.headers.get("x-api-key")
    if given is None:
        auth = request.headers.get("authorization", "")
        if auth[:7].lower() == "bearer ":
            given = auth[7:].strip()
    ok = given is not None and hmac.compare_digest(
        given.encode("utf-8", "surrogateescape"), settings.api_key.encode()
    )
    if not ok:
        raise Unauthorized()


async def require_api_key(
    request: Request,
    settings: SettingsDep,
    _key: str | None = Security(api_key_header),
    _bearer=Security(bearer_key),
) -> None:
    """Dependency of every write: :func:`check_api_key` (declares the key in OpenAPI, as
    ``X-API-Key`` or a bearer token: either one)."""
    check_api_key(request, settings)


#: ``dependencies=[WriteAccess]`` on a write operation.
WriteAccess = Depends(require_api_key)


def doc_id_path(name: str):
    """A stored-id path parameter named ``name`` in the path (``network_id``), with the
    pattern :data:`api.schemas.requests.ID_PATTERN`."""
    example = {"network_id": "farm", "vehicle_id": "tractor"}.get(name, "farm")
    return Path(
        ...,
        alias=name,
        pattern=ID_PATTERN,
        description="Stored document id",
        examples=[example],
    )
