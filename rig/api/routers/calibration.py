"""``/calibration``: the calibration in force, and bench fits from uploaded CSV files."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, File, Path, Query, UploadFile
from starlette.concurrency import run_in_threadpool

from rig.api.auth import allow_read, require_token
from rig.api.calibrations import FitOptions, Kind
from rig.api.deps import get_service
from rig.api.errors import ApiError, ErrorBody
from rig.api.schemas import CalibrationFit, CalibrationState
from rig.api.service import RigService

router = APIRouter(prefix="/calibration", tags=["calibration"])

MAX_CSV_BYTES = 20_000_000


@router.get(
    "",
    response_model=CalibrationState,
    summary="The calibration file in force and the model parameters it gives",
    dependencies=[Depends(allow_read)],
    responses={409: {"model": ErrorBody, "description": "the calibration file cannot be read"}},
)
async def get_calibration(service: RigService = Depends(get_service)) -> CalibrationState:
    return await run_in_threadpool(service.calibration_state)


@router.post(
    "/{kind}",
    response_model=CalibrationFit,
    summary="Fit bench data (CSV upload) and merge the result into the calibration file",
    description=(
        "Kinds and their CSV columns (names carry the unit): `spring` `displacement_mm,force_N` "
        "(`name` k, k1 or k2); `damping` `time_s,displacement_mm` (`mass_g` required); `friction` "
        "`angle_deg`, or `height_mm,base_mm`, or `height_mm,slope_mm`; `coil` "
        "`position_mm,current_A,mass_g[,voltage_V]` with 0 A rows as the balance zero. The upload "
        "is kept in the data folder; the result is merged into the calibration file in force."
    ),
    dependencies=[Depends(require_token)],
    responses={413: {"model": ErrorBody, "description": "file too large"}},
)
async def fit_calibration(
    kind: Kind = Path(description="which bench fit"),
    file: UploadFile = File(description="the bench CSV file"),
    options: Annotated[FitOptions, Query()] = None,
    service: RigService = Depends(get_service),
) -> CalibrationFit:
    content = await file.read(MAX_CSV_BYTES + 1)
    if len(content) > MAX_CSV_BYTES:
        raise ApiError(413, "too_large", f"file: the calibration CSV may be at most {MAX_CSV_BYTES} bytes")
    return await run_in_threadpool(service.fit_calibration, kind, file.filename or "upload.csv", content, options or FitOptions())
