"""``/acquisitions``: the coil calibration acquisition at the bench, guided from the console.

Also ``/console/calibration``, the console's page for it.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path, Query
from fastapi.responses import FileResponse
from starlette.concurrency import run_in_threadpool

from rig.api.acquisition import ACQUISITION_ID, CoilAcquisitionRequest, CoilAcquisitionStatus, ConfirmRequest
from rig.api.auth import allow_read, require_token
from rig.api.calibrations import FitOptions
from rig.api.deps import get_service
from rig.api.errors import ErrorBody, NotFound
from rig.api.routers.console import STATIC_DIR
from rig.api.service import RigService

router = APIRouter(tags=["acquisition"])

AcquisitionId = Path(description="acquisition id as returned when started", pattern=ACQUISITION_ID, max_length=40)
NOT_FOUND = {404: {"model": ErrorBody, "description": "no acquisition with that id on this server"}}


@router.post(
    "/acquisitions/coil",
    status_code=202,
    response_model=CoilAcquisitionStatus,
    summary="Start the coil calibration acquisition (coil above the magnet on a balance)",
    description=(
        "Runs `capsule-rig calibrate coil --acquire`'s procedure in the background: at each position the operator "
        "moves the coil (and swaps its leads) and confirms the prompt (`POST /acquisitions/{id}/confirm`); the "
        "balance is read at 0 A and at each current, the supply output on only while a loaded reading is taken. "
        "The rows go to the data file as they are measured; once all are taken the file is fitted and merged into "
        "the calibration file in force, like an upload to `POST /calibration/coil`, with the fit options given "
        "here as query parameters. The supply is the one at `supply_url`, or the connected rig's when it is null. "
        "Live: `acquisition` events (the status) and `balance` events (`reading_g`, `stable`) on `/events`."
    ),
    dependencies=[Depends(require_token)],
    responses={
        409: {"model": ErrorBody, "description": "a campaign or another acquisition drives the rig, or no supply"},
        503: {"model": ErrorBody, "description": "the balance or the supply cannot be opened"},
    },
)
async def start_coil_acquisition(
    body: CoilAcquisitionRequest,
    options: Annotated[FitOptions, Query()] = None,
    service: RigService = Depends(get_service),
) -> CoilAcquisitionStatus:
    return await run_in_threadpool(service.start_coil_acquisition, body, options or FitOptions())


@router.get(
    "/acquisitions",
    response_model=list[CoilAcquisitionStatus],
    summary="This server's coil acquisitions, newest first",
    dependencies=[Depends(allow_read)],
)
async def list_acquisitions(service: RigService = Depends(get_service)) -> list[CoilAcquisitionStatus]:
    return service.acquisitions.list()


@router.get(
    "/acquisitions/{acquisition_id}",
    response_model=CoilAcquisitionStatus,
    summary="An acquisition's state, progress, prompt, latest balance reading and fit",
    dependencies=[Depends(allow_read)],
    responses=NOT_FOUND,
)
async def get_acquisition(acquisition_id: str = AcquisitionId,
                          service: RigService = Depends(get_service)) -> CoilAcquisitionStatus:
    return service.acquisitions.get(acquisition_id).status()


@router.post(
    "/acquisitions/{acquisition_id}/confirm",
    response_model=CoilAcquisitionStatus,
    summary="The operator has done what the prompt asks (moved the coil, swapped the leads)",
    dependencies=[Depends(require_token)],
    responses={**NOT_FOUND, 409: {"model": ErrorBody, "description": "that prompt is not waiting (already confirmed)"}},
)
async def confirm_prompt(body: ConfirmRequest, acquisition_id: str = AcquisitionId,
                         service: RigService = Depends(get_service)) -> CoilAcquisitionStatus:
    return service.acquisitions.get(acquisition_id).confirm(body.prompt)


@router.post(
    "/acquisitions/{acquisition_id}/cancel",
    response_model=CoilAcquisitionStatus,
    summary="Cancel the acquisition: supply output off now, the rows so far kept in the data file",
    description=("Answers once the supply output is off; the procedure then stops at its next step (state "
                 "`cancelling`, then `cancelled`). The data file continues with `capsule-rig calibrate coil "
                 "--acquire --resume FILE`."),
    dependencies=[Depends(require_token)],
    responses={**NOT_FOUND, 409: {"model": ErrorBody, "description": "the acquisition takes no more readings"},
               503: {"model": ErrorBody, "description": "the supply did not confirm its output off"}},
)
async def cancel_acquisition(acquisition_id: str = AcquisitionId,
                             service: RigService = Depends(get_service)) -> CoilAcquisitionStatus:
    return await run_in_threadpool(service.acquisitions.cancel, acquisition_id)


@router.get(
    "/acquisitions/{acquisition_id}/data.csv",
    summary="The acquisition's data file (as far as it has been written)",
    dependencies=[Depends(allow_read)],
    response_class=FileResponse,
    responses={**NOT_FOUND, 200: {"content": {"text/csv": {"schema": {"type": "string"}}}, "description": "bench CSV"}},
)
async def acquisition_data(acquisition_id: str = AcquisitionId,
                           service: RigService = Depends(get_service)) -> FileResponse:
    run = service.acquisitions.get(acquisition_id)
    return FileResponse(run.path, media_type="text/csv", filename=run.path.name, headers={"Cache-Control": "no-store"})


@router.get(
    "/acquisitions/{acquisition_id}/plot.png",
    summary="The fit's lab-notebook plot, once the acquisition has completed",
    dependencies=[Depends(allow_read)],
    response_class=FileResponse,
    responses={**NOT_FOUND, 200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
                                  "description": "PNG image"}},
)
async def acquisition_plot(acquisition_id: str = AcquisitionId,
                           service: RigService = Depends(get_service)) -> FileResponse:
    run = service.acquisitions.get(acquisition_id)
    if run.status().plot_url is None:
        raise NotFound("plot for coil acquisition", acquisition_id)
    return FileResponse(run.plot_path, media_type="image/png", headers={"Cache-Control": "no-store"})


@router.get("/console/calibration", include_in_schema=False)
def calibration_console() -> FileResponse:
    return FileResponse(STATIC_DIR / "calibration.html", media_type="text/html", headers={"Cache-Control": "no-cache"})
