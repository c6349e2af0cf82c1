"""The operator REST API (FastAPI): rig, campaigns, live events, model, calibration, console.

``create_app`` is imported on first use, so that a command needing only the token
helpers (``rig.api.auth``) does not load the whole application.
"""

__all__ = ["create_app"]


def __getattr__(name: str):
    if name == "create_app":
        from rig.api.app import create_app

        return create_app
    raise AttributeError(f"module 'rig.api' has no attribute {name!r}")
