"""Refuse requests a browser was tricked into sending: foreign Host names, cross-site writes.

A web page the operator happens to open cannot reach the rig through the browser: a
``Host`` header that is not one of the server's names (DNS rebinding) is refused, on
loopback and beyond it, and so is any request that changes state while carrying an
``Origin`` other than the server's own. Clients that are not browsers send no ``Origin``
and are unaffected.
"""

from __future__ import annotations

import json
import socket
from urllib.parse import urlsplit

from starlette.types import ASGIApp, Receive, Scope, Send

SAFE_METHODS = {"GET", "HEAD", "OPTIONS"}
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")


def _host_name(host: str) -> str:
    """``example:8000`` → ``example``; ``[::1]:8000`` → ``::1``."""
    return (urlsplit(f"//{host}").hostname or "").lower()


def server_names(bind_host: str, extra: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The ``Host`` names a server bound to ``bind_host`` answers to: the loopback names,
    and beyond loopback also the bound address, this machine's host name, its fully
    qualified name and their addresses, plus ``extra`` (``--allowed-host``)."""
    names = list(LOOPBACK_NAMES)
    wildcard = bind_host in ("0.0.0.0", "::", "")
    if not wildcard:
        names.append(bind_host)
    if wildcard or bind_host not in LOOPBACK_NAMES:
        hostname = socket.gethostname()
        names += [hostname, socket.getfqdn()]
        try:
            names += [info[4][0] for info in socket.getaddrinfo(hostname, None)]
        except OSError:
            pass
    names += list(extra)
    return tuple(dict.fromkeys(_host_name(name) or name.lower() for name in names if name))


class RequestGuard:
    """ASGI middleware refusing a ``Host`` not in ``allowed_hosts`` and cross-origin writes."""

    def __init__(self, app: ASGIApp, allowed_hosts: tuple[str, ...]) -> None:
        self.app = app
        self.allowed_hosts = {name.lower() for name in allowed_hosts}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {key.decode("latin-1"): value.decode("latin-1") for key, value in scope["headers"]}
        host = headers.get("host", "")
        if _host_name(host) not in self.allowed_hosts:
            await _refuse(send, 400, "invalid_host",
                          f"Host {host!r} is not a name of this server; allowed: {', '.join(sorted(self.allowed_hosts))} "
                          "(more with capsule-rig serve --allowed-host NAME)")
            return
        origin = headers.get("origin")
        if scope["method"] not in SAFE_METHODS and origin is not None:
            if urlsplit(origin).netloc.lower() != host.lower():
                await _refuse(send, 403, "cross_origin", f"a request from {origin!r} may not change the rig's state")
                return
        await self.app(scope, receive, send)


async def _refuse(send: Send, status: int, error: str, message: str) -> None:
    body = json.dumps({"error": error, "message": message, "errors": []}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
