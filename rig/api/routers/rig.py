"""``/rig``: state and readback, connect, disconnect, the emergency stop, the latest frame."""

from __future__ import annotations

import asyncio
import time

from fastapi import APIRouter, Depends, Response
from starlette.concurrency import run_in_threadpool

from rig.api.auth import allow_read, allow_stop, require_token
from rig.api.deps import get_service
from rig.api.errors import ErrorBody
from rig.api.schemas import RigStatus, StopReport
from rig.api.service import RigService

router = APIRouter(prefix="/rig", tags=["rig"])

JOIN_WAIT_S = 0.3


@router.get("", response_model=RigStatus, summary="Rig state, devices, safety limits, live supply readback", dependencies=[Depends(allow_read)])
async def rig_status(service: RigService = Depends(get_service)) -> RigStatus:
    return service.status()


@router.post(
    "/connect",
    response_model=RigStatus,
    summary="Open the instruments (or start the digital twin)",
    dependencies=[Depends(require_token)],
    responses={503: {"model": ErrorBody, "description": "the rig could not be connected"}},
)
async def rig_connect(service: RigService = Depends(get_service)) -> RigStatus:
    return await run_in_threadpool(service.connect)


@router.post(
    "/disconnect",
    response_model=RigStatus,
    summary="De-energise and release the instruments",
    dependencies=[Depends(require_token)],
    responses={409: {"model": ErrorBody, "description": "a campaign is running"}},
)
async def rig_disconnect(service: RigService = Depends(get_service)) -> RigStatus:
    return await run_in_threadpool(service.disconnect)


@router.post(
    "/stop",
    response_model=StopReport,
    summary="EMERGENCY STOP: PWM off and supply output off, now",
    description=(
        "Always accepted, in any state, and idempotent. Stops a running campaign. The reply is "
        "sent only after the PWM is stopped and the supply output is off (or says which of the two "
        "failed). A stop that arrives while another is de-energising does not queue: it answers "
        f"within {JOIN_WAIT_S:g} s with that stop's outcome (`joined`), or with `state` `stopping`. "
        "From loopback it is accepted whatever credentials it carries (none, stale or wrong); "
        "other hosts need the token."
    ),
    dependencies=[Depends(allow_stop)],
)
async def rig_stop(service: RigService = Depends(get_service)) -> StopReport:
    requested = time.time()
    running, started_here = service.request_stop()
    if started_here:
        return await asyncio.wrap_future(running)
    try:
        report = await asyncio.wait_for(asyncio.shield(asyncio.wrap_future(running)), JOIN_WAIT_S)
    except TimeoutError:
        return StopReport(state="stopping", stopped=False, pwm_stopped=None, supply_output_off=None, joined=True,
                          campaign_id=None, time_s=requested,
                          message="an emergency stop is de-energising the coil now; this one joins it")
    return report.model_copy(update={"joined": True, "message": f"already stopped by a stop under way: {report.message}"})


@router.get(
    "/frame.jpg",
    summary="The latest camera frame with the tracked position drawn",
    dependencies=[Depends(allow_read)],
    response_class=Response,
    responses={
        200: {"content": {"image/jpeg": {"schema": {"type": "string", "format": "binary"}}}, "description": "JPEG image"},
        204: {"description": "no frame yet"},
    },
)
async def rig_frame(service: RigService = Depends(get_service)) -> Response:
    jpeg = await run_in_threadpool(service.latest_frame_jpeg)
    if jpeg is None:
        return Response(status_code=204, headers={"Cache-Control": "no-store"})
    return Response(jpeg, media_type="image/jpeg", headers={"Cache-Control": "no-store"})
