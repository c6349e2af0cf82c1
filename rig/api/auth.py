"""Bearer-token access control for the operator API.

The token comes from ``CAPSULE_RIG_TOKEN`` when set, else from a token file in the data
folder, created with owner-only permissions (0600) on first start. Endpoints that move
hardware or change state always need it, except the emergency stop, which loopback
clients may send with any credentials or none; read-only endpoints are open to clients
on the loopback interface and need it from anywhere else.
"""

from __future__ import annotations

import hmac
import ipaddress
import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

TOKEN_ENV = "CAPSULE_RIG_TOKEN"
TOKEN_FILE_NAME = "api-token"

bearer_scheme = HTTPBearer(
    auto_error=False,
    scheme_name="bearer",
    description="The rig's API token: CAPSULE_RIG_TOKEN, or the token file whose path `capsule-rig serve` prints.",
)


class TokenFileError(RuntimeError):
    """The token file exists but is unsafe or unreadable."""


@dataclass(frozen=True)
class ApiToken:
    """The secret and where it came from (``path`` is None when taken from the environment)."""

    secret: str
    path: Path | None

    def matches(self, candidate: str) -> bool:
        """Constant-time comparison with a presented token."""
        return hmac.compare_digest(self.secret.encode(), candidate.encode())


def load_or_create_token(data_dir: Path, environ: dict[str, str] | None = None) -> ApiToken:
    """The token from the environment, else from ``data_dir/api-token`` (created 0600 if absent).

    An existing token file readable or writable by group or others is refused, as is an
    empty one.
    """
    env = os.environ if environ is None else environ
    from_env = env.get(TOKEN_ENV, "").strip()
    if from_env:
        return ApiToken(from_env, None)
    path = data_dir / TOKEN_FILE_NAME
    data_dir.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return ApiToken(_read_token_file(path), path)
    with os.fdopen(fd, "w", encoding="ascii") as handle:
        secret = secrets.token_urlsafe(32)
        handle.write(secret + "\n")
    return ApiToken(secret, path)


def _read_token_file(path: Path) -> str:
    mode = path.stat().st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise TokenFileError(
            f"token file {path} has permissions {stat.filemode(mode)}; allowed: owner only (chmod 600 {path})"
        )
    secret = path.read_text(encoding="ascii").strip()
    if not secret:
        raise TokenFileError(f"token file {path} is empty; delete it to have a new token made")
    return secret


def is_loopback(host: str | None) -> bool:
    """True for 127.0.0.0/8, ::1 and the name ``localhost``."""
    if host is None:
        return False
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _check(request: Request, credentials: HTTPAuthorizationCredentials | None) -> None:
    token: ApiToken = request.app.state.token
    if credentials is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "a bearer token is required (header 'Authorization: Bearer <token>')",
            headers={"WWW-Authenticate": "Bearer"},
        )
    if not token.matches(credentials.credentials):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "the bearer token is not this rig's token")


def require_token(
    request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(bearer_scheme)
) -> None:
    """Dependency of every endpoint that moves hardware or changes state."""
    _check(request, credentials)


def allow_stop(
    request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(bearer_scheme)
) -> None:
    """Dependency of the emergency stop: from loopback accepted whatever credentials it
    carries (none, stale or wrong: a stop is never refused for them); from elsewhere the
    token is needed."""
    client = request.client.host if request.client else None
    if not is_loopback(client):
        _check(request, credentials)


def allow_read(
    request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(bearer_scheme)
) -> None:
    """Dependency of read-only endpoints: open on loopback, token needed from elsewhere.

    A token that is presented is always checked, so a wrong one is refused everywhere.
    """
    client = request.client.host if request.client else None
    if credentials is not None or not is_loopback(client):
        _check(request, credentials)
