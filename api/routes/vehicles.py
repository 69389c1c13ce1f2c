"""``/v1/vehicles``: stored vehicles (the document router)."""

from __future__ import annotations

from ..schemas.responses import VehicleDocument, VehiclePage
from ..services.documents import VEHICLES
from .documents import document_router

__all__ = ["router"]

router = document_router(
    VEHICLES, put_model=VehicleDocument, document_model=VehicleDocument, page_model=VehiclePage
)
