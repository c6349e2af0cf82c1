"""The operator API's application factory."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from pydantic.json_schema import models_json_schema
from starlette.concurrency import run_in_threadpool

from rig.api.auth import ApiToken
from rig.api.errors import ApiError, ErrorBody, install_error_handlers
from rig.api.guard import LOOPBACK_NAMES, RequestGuard
from rig.api.routers import acquisition, calibration, campaigns, console, events, health, model, rig
from rig.api.routers.console import STATIC_DIR
from rig import software_version
from rig.api.service import RigService
from rig.api.warmup import KernelWarmUp, WarmingUp, warming_up_response
from rig.engine.plan import Plan

DESCRIPTION = """
Drive the capsule bench (or its digital twin) over HTTP.

* **Read-only** endpoints (`GET`) are open to clients on the loopback interface.
* Endpoints that **move hardware or change state** need the rig's bearer token: press
  *Authorize* and paste the token from `CAPSULE_RIG_TOKEN` or from the token file whose
  path `capsule-rig serve` prints. `POST /rig/stop` (emergency stop) is always accepted
  from loopback, whatever token it carries or none.
* Requests that change state from a web page of another origin, and requests naming a host
  that is not one of the server's names, are refused.
* Units are in the names: `period_ms`, `force_mN`, `velocity_mm_s`, `voltage_V`.
* Errors are JSON: `error` (a code), `message`, and for invalid input `errors`, each with
  the `field`, the `value` given and the `allowed` range.
"""

ERROR_RESPONSES = {
    401: {"model": ErrorBody, "description": "no bearer token"},
    403: {"model": ErrorBody, "description": "wrong bearer token"},
}


def create_app(
    service: RigService,
    token: ApiToken,
    connect_on_start: bool = False,
    allowed_hosts: tuple[str, ...] = LOOPBACK_NAMES,
) -> FastAPI:
    """A FastAPI app over ``service``, guarded by ``token``; the service is closed on shutdown.

    With ``connect_on_start`` the rig is connected as the server starts; a failure leaves
    the server up with the rig in state ``fault`` and the reason in ``GET /rig``. The
    model's kernels are made ready in the background meanwhile (``rig.api.warmup``).
    ``allowed_hosts`` are the names the ``Host`` header may carry
    (:func:`rig.api.guard.server_names`).
    """

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.kernels.start(service.model_params())
        if connect_on_start:
            try:
                await run_in_threadpool(service.connect)
            except ApiError as error:
                logging.getLogger("capsule_rig.api").error("%s", error.message)
        try:
            yield
        finally:
            service.close()

    app = FastAPIOffline(
        title="capsule-rig operator API",
        version=software_version(),
        description=DESCRIPTION,
        lifespan=lifespan,
        responses={422: {"model": ErrorBody, "description": "invalid input"}},
    )
    app.state.service = service
    app.state.token = token
    app.state.kernels = KernelWarmUp()
    install_error_handlers(app)
    app.add_exception_handler(WarmingUp, warming_up_response)
    app.add_middleware(RequestGuard, allowed_hosts=allowed_hosts)
    for module in (health, rig, campaigns, events, model, calibration, acquisition, console):
        app.include_router(module.router, responses=ERROR_RESPONSES)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.openapi = lambda: _openapi_with_plan(app)
    return app


OPEN_ON_LOOPBACK_POSTS = {"/rig/stop", "/campaigns/check"}


def _open_on_loopback(schema: dict) -> list[dict]:
    """Operations whose token is optional on loopback: every GET, and the emergency stop."""
    return [
        operation
        for path, operations in schema["paths"].items()
        for method, operation in operations.items()
        if method == "get" or (method == "post" and path in OPEN_ON_LOOPBACK_POSTS)
    ]


def _openapi_with_plan(app: FastAPI) -> dict:
    """The generated schema plus the plan's schema, which the submission body refers to."""
    if app.openapi_schema is None:
        schema = get_openapi(
            title=app.title, version=app.version, description=app.description, routes=app.routes
        )
        _, definitions = models_json_schema([(Plan, "validation")], ref_template="#/components/schemas/{model}")
        schema.setdefault("components", {}).setdefault("schemas", {}).update(definitions.get("$defs", {}))
        for operation in _open_on_loopback(schema):
            operation["security"] = [{}, {"bearer": []}]
        app.openapi_schema = schema
    return app.openapi_schema
