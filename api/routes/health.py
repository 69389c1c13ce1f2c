"""``/healthz`` (liveness: the process and its database answer) and ``/readyz`` (readiness:
the planner's kernels are compiled, so a route query does not wait for the compiler)."""

from __future__ import annotations

import os
import socket

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from ..core.config import API_VERSION, package_version
from ..deps import RepositoryDep
from ..schemas.responses import Health, Readiness

__all__ = ["router"]

router = APIRouter(tags=["service"])


@router.get("/healthz", response_model=Health, summary="Liveness")
def healthz(repository: RepositoryDep) -> dict:
    """``ok`` while the process answers and its database answers (a read, in a worker
    thread of the server, not of the computation pool); says nothing of readiness."""
    return {
        "status": "ok",
        "version": package_version(),
        "api_version": API_VERSION,
        "database": repository.database,
        "instance": f"{socket.gethostname()}:{os.getpid()}",
    }


@router.get(
    "/readyz",
    response_model=Readiness,
    responses={503: {"model": Readiness, "description": "Not ready yet (kernels compiling)"}},
    summary="Readiness",
)
async def readyz(request: Request):
    """200 once the planner's kernels are compiled (warm-up in the background at start),
    503 until then or when the warm-up failed (``detail`` says why)."""
    state = request.app.state.readiness
    body = state.as_dict()
    return JSONResponse(body, status_code=200 if body["ready"] else 503)
