"""The rig's live state for the API: latest readbacks and tracked position, and the API's
events, kept from the campaign engine's events and the idle readback."""

from __future__ import annotations

from collections.abc import Callable

from rig.api.events import EventHub
from rig.api.schemas import PwmStatus, StopReport, SupplyReadback
from rig.engine.events import CampaignEvent


class LiveState:
    """Latest supply readback, PWM state and tracked position; publishes the API's events.

    ``rig_changed`` is called when the rig's state may have changed (a campaign started or
    ended), ``campaign_ended`` when a campaign has ended, ``tracked`` with each tracked
    position, and ``progress`` gives the engine's (done, total) trial counts.
    """

    def __init__(
        self,
        hub: EventHub,
        rig_changed: Callable[[], None],
        campaign_ended: Callable[[], None],
        tracked: Callable[[dict], None],
        progress: Callable[[], tuple[int, int] | None],
    ) -> None:
        self.hub = hub
        self._rig_changed = rig_changed
        self._campaign_ended = campaign_ended
        self._tracked = tracked
        self._progress = progress
        self.supply = SupplyReadback()
        self.pwm = PwmStatus()

    def reset(self) -> None:
        """Nothing known (the rig was released)."""
        self.supply, self.pwm = SupplyReadback(), PwmStatus()

    def read(self, supply: SupplyReadback, pwm: PwmStatus) -> None:
        """A readback taken while no campaign runs."""
        self.supply, self.pwm = supply, pwm
        self.hub.publish("supply", supply.model_dump())

    def stopped(self, report: StopReport) -> None:
        """After an emergency stop: output off and PWM idle as far as the report confirms."""
        self.supply = SupplyReadback(output_on=False if report.supply_output_off else None, time_s=report.time_s)
        self.pwm = PwmStatus(state="idle" if report.pwm_stopped else None)
        self.hub.publish("stop", report.model_dump())

    def on_engine_event(self, event: CampaignEvent) -> None:
        """Translate one engine event (called on the engine bus's thread)."""
        data, cid, kind = dict(event.data), event.campaign_id, event.kind
        publish = self.hub.publish
        if kind == "campaign_started":
            publish("campaign", {"id": cid, "state": "running", "name": data.get("name")})
            publish("progress", {"campaign_id": cid, "done": 0, "total": data.get("trials_total", 0)})
            self._rig_changed()
        elif kind in ("campaign_paused", "campaign_resumed"):
            publish("campaign", {"id": cid, "state": "paused" if kind == "campaign_paused" else "running"})
        elif kind == "campaign_finished":
            publish("campaign", {"id": cid, "state": data.get("state"), "message": data.get("message")})
            self._rig_changed()
            self._campaign_ended()
        elif kind == "trial_started":
            self.pwm = PwmStatus(state="running", period_ms=data.get("period_ms"), duty=data.get("duty"))
            publish("trial_started", {"campaign_id": cid, **data})
        elif kind == "trial_finished":
            self.pwm = PwmStatus(state="idle")
            publish("trial_finished", {"campaign_id": cid, **data})
            counts = self._progress()
            if counts is not None:
                publish("progress", {"campaign_id": cid, "done": counts[0], "total": counts[1]})
        elif kind == "supply_readback":
            self.supply = SupplyReadback(
                voltage_V=data.get("voltage_V"), current_A=data.get("current_A"), output_on=data.get("output_on"),
                set_voltage_V=data.get("set_voltage_V"), time_s=event.t,
            )
            publish("supply", self.supply.model_dump())
        elif kind == "tracked_position":
            self._tracked(data)
            publish("position", {"campaign_id": cid, **data})
        else:
            publish(kind, {"campaign_id": cid, **data})
