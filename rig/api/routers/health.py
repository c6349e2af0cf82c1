"""``/health``: is the server up, and what is the rig doing."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from rig.api.auth import allow_read
from rig.api.deps import get_service
from rig.api.schemas import Health
from rig.api.service import RigService

router = APIRouter(tags=["health"], dependencies=[Depends(allow_read)])


@router.get("/health", response_model=Health, summary="Server liveness and rig state")
def health(service: RigService = Depends(get_service)) -> Health:
    return service.health()
