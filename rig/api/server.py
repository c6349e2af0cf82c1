"""uvicorn serving the operator API; shutting down ends the live event streams first."""

from __future__ import annotations

import socket

import uvicorn
from fastapi import FastAPI
from uvicorn.protocols.http.auto import AutoHTTPProtocol


class NoDelayHTTPProtocol(AutoHTTPProtocol):
    """uvicorn's HTTP protocol with Nagle's algorithm off on every connection, so a reply
    written in two parts (headers, body) is not held back by the client's delayed ACK."""

    def connection_made(self, transport) -> None:
        sock = transport.get_extra_info("socket")
        if sock is not None and sock.family in (socket.AF_INET, socket.AF_INET6):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        super().connection_made(transport)


class ApiServer(uvicorn.Server):
    """A uvicorn server that closes the app's event hub when asked to exit, so clients
    following ``/events`` are let go at once instead of holding the shutdown."""

    def __init__(self, app: FastAPI, **config) -> None:
        super().__init__(uvicorn.Config(app, http=NoDelayHTTPProtocol, **config))
        self.app = app

    def handle_exit(self, sig, frame) -> None:
        """SIGINT or SIGTERM: shut down gracefully (the rig is released de-energised) and
        return normally instead of re-raising the signal afterwards."""
        self.app.state.service.hub.close()
        super().handle_exit(sig, frame)
        self._captured_signals.clear()

    def request_exit(self) -> None:
        """Stop from another thread (the test harness, an embedding program)."""
        self.app.state.service.hub.close()
        self.should_exit = True
