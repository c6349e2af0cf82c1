"""``/model``: the capsule model's steady-state predictions with the parameters in force."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, Query
from starlette.concurrency import run_in_threadpool

from rig.api.auth import allow_read
from rig.api.deps import get_service
from rig.api.errors import FieldError, InvalidInput
from rig.api.predictions import predict, sweep
from rig.api.schemas import ModelPrediction, ModelSweepResult
from rig.api.service import RigService
from rig.api.warmup import WARMING_UP_RESPONSE, kernels_ready
from rig.engine.plan import bounds_text

router = APIRouter(prefix="/model", tags=["model"], dependencies=[Depends(allow_read), Depends(kernels_ready)],
                   responses=WARMING_UP_RESPONSE)

PERIOD_MS = {"ge": 1.0, "le": 1_000.0}
DUTY = {"ge": 0.01, "le": 0.99}
FORCE_MN = {"ge": 0.0, "le": 100.0}
BOUNDS = {"period_ms": PERIOD_MS, "duty": DUTY, "force_mN": FORCE_MN}
FINITE = {"allow_inf_nan": False}


def _within(name: str, value: float) -> bool:
    """True when ``value`` lies inside the closed range of query parameter ``name`` (edge units)."""
    bounds = BOUNDS[name]
    return bounds["ge"] <= value <= bounds["le"]


def _describe(name: str) -> str:
    """The allowed range of query parameter ``name`` as text, e.g. ``>= 1 and <= 1000``."""
    return bounds_text(BOUNDS[name])


@router.get("/predict", response_model=ModelPrediction, summary="Steady-state V_avg and A_f for one excitation")
async def model_predict(
    period_ms: float = Query(description="excitation period T [ms]", **PERIOD_MS),
    duty: float = Query(description="duty cycle D [-]", **DUTY),
    force_mN: float = Query(description="excitation amplitude P_d [mN]", **FORCE_MN),
    service: RigService = Depends(get_service),
) -> ModelPrediction:
    return await run_in_threadpool(predict, service.model_params(), period_ms, duty, force_mN)


@router.get("/sweep", response_model=ModelSweepResult, summary="Model curve over one swept parameter")
async def model_sweep(
    parameter: Literal["period_ms", "duty", "force_mN"] = Query(description="the swept parameter"),
    start: float = Query(description="first value of the swept parameter (its units)", **FINITE),
    stop: float = Query(description="last value of the swept parameter (its units)", **FINITE),
    points: int = Query(41, ge=2, le=201, description="number of evenly spaced values"),
    period_ms: float | None = Query(None, description="T [ms], unless swept", **PERIOD_MS),
    duty: float | None = Query(None, description="D [-], unless swept", **DUTY),
    force_mN: float | None = Query(None, description="P_d [mN], unless swept", **FORCE_MN),
    service: RigService = Depends(get_service),
) -> ModelSweepResult:
    given = {"period_ms": period_ms, "duty": duty, "force_mN": force_mN}
    errors = [
        FieldError(field=name, value=value, allowed=_describe(parameter), message=f"{name} is outside the range of {parameter}", location="query")
        for name, value in (("start", start), ("stop", stop))
        if not _within(parameter, value)
    ]
    errors += [
        FieldError(field=name, value=None, allowed=_describe(name), message=f"{name} is required unless it is the swept parameter", location="query")
        for name, value in given.items()
        if name != parameter and value is None
    ]
    if errors:
        raise InvalidInput("; ".join(f"{e.field}: {e.message} (allowed: {e.allowed})" for e in errors), errors)
    fixed = {name: value for name, value in given.items() if name != parameter}
    result = await run_in_threadpool(sweep, service.model_params(), parameter, start, stop, points, fixed)
    return ModelSweepResult(parameter=parameter, points=result)
