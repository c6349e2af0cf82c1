"""The campaign's one stream of records (:mod:`rig.data.records`) and its subscribers.

The engine emits every record once; the MCAP recorder, the run index and the event bus
(which feeds the REST API's hub and the CLI's printer) each subscribe. Subscribers are
called in the emitting thread, in the order they subscribed; an exception in one
propagates to the emitter (a recording that fails fails the trial).
"""

from __future__ import annotations

import threading
from typing import Callable

from rig.engine.events import EventBus
from rig.data.recording import CampaignRecorder
from rig.data.records import CampaignStop, Record, SupplyReadback, TrialResult, TrialSpecRecord
from rig.data.store import RunStore

Subscriber = Callable[[Record, "int | None"], None]
"""Called with each record and its log time [ns since the epoch] (None: now)."""

EVENT_KINDS: dict[type[Record], str] = {
    TrialSpecRecord: "trial_started",
    SupplyReadback: "supply_readback",
    TrialResult: "trial_finished",
}
"""The records the event bus publishes, by the event kind they publish as."""


class RecordStream:
    """Fan-out of records to subscribers; thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subscribers: list[Subscriber] = []

    def subscribe(self, subscriber: Subscriber) -> Callable[[], None]:
        """Add ``subscriber``; returns the function that removes it."""
        with self._lock:
            self._subscribers.append(subscriber)

        def unsubscribe() -> None:
            with self._lock:
                if subscriber in self._subscribers:
                    self._subscribers.remove(subscriber)

        return unsubscribe

    def emit(self, record: Record, t_ns: int | None = None) -> None:
        with self._lock:
            subscribers = list(self._subscribers)
        for subscriber in subscribers:
            subscriber(record, t_ns)


def recording(recorder: CampaignRecorder) -> Subscriber:
    """Every record on its MCAP topic."""
    def write(record: Record, t_ns: int | None) -> None:
        recorder.write(record.TOPIC, record.model_dump(mode="json"), t_ns)
    return write


def indexing(store: RunStore, campaign_id: str) -> Subscriber:
    """Trial results and what the plan concluded into the run index."""
    def index(record: Record, t_ns: int | None) -> None:
        if isinstance(record, TrialResult):
            store.record_trial(campaign_id, record)
        elif isinstance(record, CampaignStop):
            store.set_outcome(campaign_id, record.outcome())
    return index


def publishing(bus: EventBus, campaign_id: Callable[[], str]) -> Subscriber:
    """The records of :data:`EVENT_KINDS` as events of the campaign ``campaign_id()`` names."""
    def publish(record: Record, t_ns: int | None) -> None:
        kind = EVENT_KINDS.get(type(record))
        if kind is not None:
            bus.publish(kind, campaign_id(), **record.model_dump(mode="json"))
    return publish
