"""``/campaigns``: submit a plan, follow it, control it, fetch its recording and report."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.responses import FileResponse, RedirectResponse
from starlette.concurrency import run_in_threadpool

from rig.api.auth import allow_read, require_token
from rig.api.deps import get_service
from rig.api.errors import ApiError, ErrorBody
from rig.api.plan_input import read_plan
from rig.api.schemas import (
    CampaignAccepted,
    CampaignComparison,
    CampaignDetail,
    CampaignSummary,
    ControlAccepted,
    ControlTargetAccepted,
    ControlTargetRequest,
    PlanChecked,
    Progress,
    Sweep,
    TrialEntry,
)
from rig.data.agreement import DRAWS
from rig.api.service import CampaignView, RigService
from rig.data.store import CAMPAIGN_ID, CampaignRow

router = APIRouter(prefix="/campaigns", tags=["campaigns"])

REPORT_FILE = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$"
SWEEPABLE = ("period_ms", "duty", "force_mN")

CampaignId = Path(description="campaign id as returned on submission", pattern=CAMPAIGN_ID.pattern, max_length=80)
NOT_FOUND = {404: {"model": ErrorBody, "description": "no campaign with that id"}}

PLAN_BODY = {
    "required": True,
    "content": {
        "application/json": {"schema": {"$ref": "#/components/schemas/Plan"}},
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "properties": {"file": {"type": "string", "format": "binary", "description": "plan file, .toml or .json"}},
                "required": ["file"],
            }
        },
    },
}


async def _view(service: RigService, campaign_id: str) -> CampaignView:
    """From memory when the service has it (the running campaign), else from the run index."""
    view = service.campaign_in_memory(campaign_id)
    return view if view is not None else await run_in_threadpool(service.campaign, campaign_id)


def _summary(row: CampaignRow, done: int, current: int | None = None) -> CampaignSummary:
    return CampaignSummary(
        id=row.id,
        name=row.name,
        state=row.state,
        created_s=row.created_at,
        finished_s=row.finished_at,
        progress=Progress(done=done, total=row.trials_planned, current_trial=current),
        url=f"/campaigns/{row.id}",
    )


def _sweep(view: CampaignView) -> Sweep | None:
    """The parameter the plan varies most, its range and the others' commonest values (edge units)."""
    specs = [spec.to_edge() for spec in view.specs]
    if not specs:
        return None
    distinct = {name: sorted({round(s[name], 9) for s in specs}) for name in SWEEPABLE}
    parameter = max(SWEEPABLE, key=lambda name: len(distinct[name]))
    fixed = {}
    for name in SWEEPABLE:
        if name != parameter:
            values = [round(s[name], 9) for s in specs]
            fixed[name] = max(set(values), key=values.count)
    return Sweep(parameter=parameter, start=distinct[parameter][0], stop=distinct[parameter][-1], fixed=fixed)


def _entry(view: CampaignView, index: int, spec: dict) -> TrialEntry:
    result = view.results.get(index)
    if result is not None:
        status = result["status"]
    elif view.active and view.running_trial == index:
        status = "running"
    else:
        status = "pending"
    return TrialEntry(trial=index, status=status, spec=spec, result=result)


def _entries(view: CampaignView) -> list[TrialEntry]:
    """The planned trials, and those an adaptive plan proposed (known from their results)."""
    planned = {spec.index: spec.to_edge() for spec in view.specs}
    proposed = {index: {name: result[name] for name in ("trial", "setting", "repeat", *SWEEPABLE)}
                for index, result in view.results.items() if index not in planned}
    specs = {**planned, **proposed}
    return [_entry(view, index, specs[index]) for index in sorted(specs)]


def _detail(view: CampaignView) -> CampaignDetail:
    row = view.row
    summary = _summary(row, len(view.results), view.running_trial)
    return CampaignDetail(
        **summary.model_dump(),
        trials=_entries(view),
        sweep=_sweep(view),
        recording_url=f"/campaigns/{row.id}/recording",
        report_url=f"/campaigns/{row.id}/report" if row.report_path else None,
        message=row.message or None,
        **view.outcome,
    )


@router.post(
    "",
    status_code=202,
    response_model=CampaignAccepted,
    summary="Start a campaign from a plan (JSON body, or a TOML/JSON plan file upload)",
    description=(
        "The plan is validated and checked against the rig's safety limits before anything moves; "
        "a plan that breaks a limit is refused whole (422) with every offending trial and field. "
        "One campaign drives the rig at a time: 409 names the running campaign."
    ),
    openapi_extra={"requestBody": PLAN_BODY},
    dependencies=[Depends(require_token)],
    responses={
        409: {"model": ErrorBody, "description": "another campaign is running, or the rig is not connected"},
        413: {"model": ErrorBody, "description": "plan too large"},
        415: {"model": ErrorBody, "description": "neither JSON nor a multipart upload"},
    },
)
async def submit_campaign(request: Request, response: Response, service: RigService = Depends(get_service)) -> CampaignAccepted:
    plan = await read_plan(request)
    campaign_id, trials = await run_in_threadpool(service.submit, plan)
    url = f"/campaigns/{campaign_id}"
    response.headers["Location"] = url
    state = service.campaign(campaign_id).row.state
    return CampaignAccepted(id=campaign_id, url=url, state=state, trials=trials)


@router.post(
    "/check",
    response_model=PlanChecked,
    summary="Validate a plan and check it against the rig's safety limits, without running it",
    description="The same checks a submission passes, with the same errors; nothing moves.",
    openapi_extra={"requestBody": PLAN_BODY},
    dependencies=[Depends(allow_read)],
    responses={
        413: {"model": ErrorBody, "description": "plan too large"},
        415: {"model": ErrorBody, "description": "neither JSON nor a multipart upload"},
    },
)
async def check_plan(request: Request, service: RigService = Depends(get_service)) -> PlanChecked:
    plan = await read_plan(request)
    trials = await run_in_threadpool(service.check, plan)
    return PlanChecked(name=plan.name, trials=plan.trial_count, excitation_s=sum(t.duration for t in trials),
                       rest_s=sum(t.rest for t in trials[:-1]))


@router.get("", response_model=list[CampaignSummary], summary="Recent campaigns, newest first", dependencies=[Depends(allow_read)])
async def list_campaigns(
    limit: int = Query(50, ge=1, le=1000, description="at most this many"),
    service: RigService = Depends(get_service),
) -> list[CampaignSummary]:
    rows = await run_in_threadpool(service.campaigns, limit)
    out = []
    for row in rows:
        view = service.campaign(row.id)
        out.append(_summary(row, len(view.results), view.running_trial))
    return out


@router.get("/{campaign_id}", response_model=CampaignDetail, summary="State, progress and per-trial results", dependencies=[Depends(allow_read)], responses=NOT_FOUND)
async def get_campaign(campaign_id: str = CampaignId, service: RigService = Depends(get_service)) -> CampaignDetail:
    return _detail(await _view(service, campaign_id))


@router.get("/{campaign_id}/trials/{trial}", response_model=TrialEntry, summary="One trial: its spec and result", dependencies=[Depends(allow_read)], responses=NOT_FOUND)
async def get_trial(
    campaign_id: str = CampaignId,
    trial: int = Path(ge=0, le=1_000_000, description="trial index in run order"),
    service: RigService = Depends(get_service),
) -> TrialEntry:
    entries = _entries(await _view(service, campaign_id))
    if trial >= len(entries):
        raise ApiError(404, "not_found", f"campaign {campaign_id} has {len(entries)} trial(s), numbered 0 to {len(entries) - 1}")
    return entries[trial]


def _control(action: Literal["pause", "resume", "abort"]):
    messages = {
        "pause": "the campaign pauses after the running trial",
        "resume": "the campaign resumes with the next trial",
        "abort": "the campaign ends after the running trial",
    }

    async def control(campaign_id: str = CampaignId, service: RigService = Depends(get_service)) -> ControlAccepted:
        await run_in_threadpool(getattr(service, action), campaign_id)
        row = service.campaign(campaign_id).row
        return ControlAccepted(id=campaign_id, action=action, state=row.state, message=messages[action])

    control.__name__ = f"{action}_campaign"
    return control


for _action in ("pause", "resume", "abort"):
    router.add_api_route(
        f"/{{campaign_id}}/{_action}",
        _control(_action),
        methods=["POST"],
        status_code=202,
        response_model=ControlAccepted,
        summary=f"{_action.capitalize()} the running campaign at the next trial boundary",
        dependencies=[Depends(require_token)],
        responses={**NOT_FOUND, 409: {"model": ErrorBody, "description": "the campaign is not running"}},
    )


@router.post(
    "/{campaign_id}/control/target",
    response_model=ControlTargetAccepted,
    summary="Change a running controlled run's target (speed or distance)",
    dependencies=[Depends(require_token)],
    responses={**NOT_FOUND, 409: {"model": ErrorBody, "description": "no controlled run under way"},
               422: {"model": ErrorBody, "description": "a target of the other mode, or out of range"}},
)
async def set_control_target(body: ControlTargetRequest, campaign_id: str = CampaignId,
                             service: RigService = Depends(get_service)) -> ControlTargetAccepted:
    mode = await run_in_threadpool(service.set_control_target, campaign_id, body.target_mm_s, body.target_mm)
    return ControlTargetAccepted(id=campaign_id, mode=mode, target_mm_s=body.target_mm_s, target_mm=body.target_mm)


@router.get(
    "/{campaign_id}/comparison",
    response_model=CampaignComparison,
    summary="The campaign against the model: per setting measured and modelled with uncertainties, z, chi2/dof and the verdict",
    description=(
        "The comparison the report and `capsule-rig runs compare ID --json` give, with the calibration recorded with "
        "the campaign: each setting's measured mean, standard error and t interval against the model predicted as "
        "measured (delivered RL excitation, from rest, the trials' window) with its Monte Carlo band. Computed on "
        "request (seconds for a few settings)."
    ),
    dependencies=[Depends(allow_read)],
    responses={**NOT_FOUND, 409: {"model": ErrorBody, "description": "the campaign has no recording yet"}},
)
async def get_comparison(
    campaign_id: str = CampaignId,
    draws: int = Query(DRAWS, ge=20, le=2000, description="Monte Carlo draws of the model band per setting"),
    service: RigService = Depends(get_service),
) -> CampaignComparison:
    return await run_in_threadpool(service.comparison, campaign_id, draws)


@router.get(
    "/{campaign_id}/recording",
    summary="The campaign's MCAP recording",
    dependencies=[Depends(allow_read)],
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}, "description": "MCAP file"}, **NOT_FOUND},
)
async def get_recording(campaign_id: str = CampaignId, service: RigService = Depends(get_service)) -> FileResponse:
    path = await run_in_threadpool(service.campaign_file, campaign_id, "recording")
    return FileResponse(path, media_type="application/octet-stream", filename=f"{campaign_id}.mcap")


@router.get(
    "/{campaign_id}/report",
    summary="The comparison report (redirects to its HTML page)",
    dependencies=[Depends(allow_read)],
    response_class=RedirectResponse,
    status_code=307,
    responses={307: {"description": "to the report's HTML page"}, **NOT_FOUND},
)
async def get_report(campaign_id: str = CampaignId, service: RigService = Depends(get_service)) -> RedirectResponse:
    path = await run_in_threadpool(service.campaign_file, campaign_id, "report")
    return RedirectResponse(f"/campaigns/{campaign_id}/report/{path.name}", status_code=307)


@router.get(
    "/{campaign_id}/report/{name}",
    summary="A file of the comparison report (HTML page, figures, CSV)",
    dependencies=[Depends(allow_read)],
    response_class=FileResponse,
    responses={200: {"content": {"text/html": {}, "image/png": {}, "text/csv": {}}, "description": "report file"}, **NOT_FOUND},
)
async def get_report_file(
    campaign_id: str = CampaignId,
    name: str = Path(pattern=REPORT_FILE, description="file name inside the report folder"),
    service: RigService = Depends(get_service),
) -> FileResponse:
    path = await run_in_threadpool(service.campaign_file, campaign_id, "report", name)
    return FileResponse(path)
