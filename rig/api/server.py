"""uvicorn serving the operator API; shutting down ends the live event streams first."""

from __future__ import annotations

import uvicorn
from fastapi import FastAPI


class ApiServer(uvicorn.Server):
    """A uvicorn server that closes the app's event hub when asked to exit, so clients
    following ``/events`` are let go at once instead of holding the shutdown."""

    def __init__(self, app: FastAPI, **config) -> None:
        super().__init__(uvicorn.Config(app, **config))
        self.app = app

    def handle_exit(self, sig, frame) -> None:
        self.app.state.service.hub.close()
        super().handle_exit(sig, frame)

    def request_exit(self) -> None:
        """Stop from another thread (the test harness, an embedding program)."""
        self.app.state.service.hub.close()
        self.should_exit = True
