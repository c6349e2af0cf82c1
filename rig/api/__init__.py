"""The operator REST API (FastAPI): rig, campaigns, live events, model, calibration, console."""

from rig.api.app import create_app

__all__ = ["create_app"]
