"""``/events``: the rig's live events as server-sent events."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator

from fastapi import APIRouter, Depends, Request
from fastapi.responses import StreamingResponse

from rig.api.auth import allow_read
from rig.api.deps import get_hub
from rig.api.events import CLOSED_KIND, EventHub, RigEvent

router = APIRouter(tags=["events"], dependencies=[Depends(allow_read)])

KEEPALIVE_S = 10.0
REPLAYED_KINDS = ("rig", "campaign", "progress", "supply", "position")


def _frame(event: RigEvent) -> str:
    data = json.dumps({**event.data, "time_s": event.time_s}, separators=(",", ":"), default=str)
    ident = f"id: {event.seq}\n" if event.seq else ""
    return f"{ident}event: {event.kind}\ndata: {data}\n\n"


async def _stream(request: Request, hub: EventHub) -> AsyncIterator[str]:
    with hub.subscribe() as subscription:
        yield "retry: 1000\n\n"
        for kind in REPLAYED_KINDS:
            latest = hub.latest(kind)
            if latest is not None:
                yield _frame(latest)
        while not hub.closed and not await request.is_disconnected():
            event = await subscription.next(KEEPALIVE_S)
            if event is not None and event.kind == CLOSED_KIND:
                return
            yield ": keep-alive\n\n" if event is None else _frame(event)


@router.get(
    "/events",
    summary="Live events (server-sent events)",
    response_class=StreamingResponse,
    responses={
        200: {
            "content": {"text/event-stream": {"schema": {"type": "string"}}},
            "description": (
                "A text/event-stream. Event names: `rig` (connection state), `campaign` (state of a "
                "campaign), `trial_started`, `trial_finished` (the trial's result record), `progress` "
                "(`done`, `total`), `supply` (readback `voltage_V`, `current_A`, `output_on`), "
                "`position` (latest tracked capsule position `x_mm`, `t_s`, `confidence`), `fault` "
                "(`message`), `stop` (emergency stop), `acquisition` (a coil calibration acquisition's status, "
                "as `GET /acquisitions/{id}`), `balance` (its live balance reading: `acquisition_id`, `reading_g`, "
                "`stable`, or `error`) and `dropped` (a slow client lost `events_lost` "
                "events). Each `data` line is one JSON object with `time_s` (s since the epoch). On "
                "connection the latest rig, campaign, progress, supply and position events are replayed."
            ),
        }
    },
)
async def events(request: Request, hub: EventHub = Depends(get_hub)) -> StreamingResponse:
    return StreamingResponse(
        _stream(request, hub),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
    )
