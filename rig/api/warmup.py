"""The model's kernels made ready while the server starts, and 503 ``warming_up`` until then.

On a fresh installation numba compiles the kernels for a minute or two. The server starts
answering at once: a background thread has them compiled into numba's cache by worker
processes (:func:`sim_bench.kernels.compile_all`, so that the compiler does not hold this
process's GIL) and then loads them here; meanwhile the endpoints that run the model
(those depending on :func:`kernels_ready`) answer 503 with ``Retry-After``.
"""

from __future__ import annotations

import logging
import threading

from fastapi import Request
from fastapi.responses import JSONResponse

from rig.api.errors import ErrorBody

RETRY_AFTER_S = 5
"""what a 503 ``warming_up`` asks the client to wait before retrying [s]"""

log = logging.getLogger("capsule_rig.api")


class WarmingUp(Exception):
    """The model's kernels are not loaded yet."""


class KernelWarmUp:
    """Whether the model's kernels are loaded in this process, and the thread loading them."""

    def __init__(self) -> None:
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def ready(self) -> bool:
        """True once the kernels are loaded (or loading them failed, logged: the model then
        compiles at its first use)."""
        return self._ready.is_set()

    def start(self, params) -> None:
        """Make the kernels ready for the model parameters ``params``: at once when this
        process has them loaded already, else in a background thread."""
        from sim_bench.kernels import loaded

        if loaded():
            self._ready.set()
            return
        self._thread = threading.Thread(target=self._warm, args=(params,), name="kernel-warm-up", daemon=True)
        self._thread.start()

    def _warm(self, params) -> None:
        from rig.ports.prediction import ModelPredictor
        from sim_bench.kernels import CompileError, compile_all

        try:
            try:
                compile_all()
            except (CompileError, OSError) as error:
                log.warning("compiling the model's kernels in worker processes failed (%s); compiling them here", error)
            ModelPredictor(params).warm_up()
            log.info("the model's kernels are ready")
        except Exception:
            log.exception("warming up the model's kernels failed; the model compiles at its first use")
        finally:
            self._ready.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait up to ``timeout`` [s] for the kernels; whether they are ready."""
        return self._ready.wait(timeout)

    def require(self) -> None:
        """Raise :class:`WarmingUp` unless the kernels are ready."""
        if not self.ready:
            raise WarmingUp()


def kernels_ready(request: Request) -> None:
    """Dependency of the endpoints that run the model: 503 ``warming_up`` until the kernels are loaded."""
    request.app.state.kernels.require()


async def warming_up_response(request: Request, exc: WarmingUp) -> JSONResponse:
    """503 ``warming_up`` with ``Retry-After``."""
    body = ErrorBody(error="warming_up", message="the model's kernels are still being compiled (a minute or two after "
                     f"a fresh installation); retry in {RETRY_AFTER_S} s")
    return JSONResponse(body.model_dump(exclude_none=True), status_code=503, headers={"Retry-After": str(RETRY_AFTER_S)})


WARMING_UP_RESPONSE = {503: {"model": ErrorBody, "description": "the model's kernels are still being compiled: retry "
                             "after the Retry-After seconds"}}
"""The OpenAPI description of the 503 of the endpoints depending on :func:`kernels_ready`."""
