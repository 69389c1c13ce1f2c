"""``/healthz``: the service and its database answer."""

from __future__ import annotations

from fastapi import APIRouter

from ..core.config import API_VERSION
from ..deps import RepositoryDep
from ..schemas.responses import Health

__all__ = ["router"]

router = APIRouter(tags=["service"])


@router.get("/healthz", response_model=Health, summary="Health check")
def healthz(repository: RepositoryDep) -> dict:
    """``ok`` once the database answers (a read, in a worker thread)."""
    return {"status": "ok", "version": API_VERSION, "database": repository.database}
