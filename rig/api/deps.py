"""FastAPI dependencies: the rig service and the event hub of the running app."""

from __future__ import annotations

from fastapi import Request

from rig.api.events import EventHub
from rig.api.service import RigService


def get_service(request: Request) -> RigService:
    """The app's rig service (one per app)."""
    return request.app.state.service


def get_hub(request: Request) -> EventHub:
    """The app's event hub."""
    return request.app.state.service.hub
