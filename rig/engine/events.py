"""Campaign events for the CLI and the REST API, delivered without ever stalling a trial.

The engine publishes with :meth:`EventBus.publish`, which never blocks. Subscribers get
events either as callbacks (called on the bus's own dispatcher thread, so a slow
callback delays only other callbacks) or through a bounded :class:`Subscription` queue
that drops its oldest event when the reader falls behind.
"""

from __future__ import annotations

import itertools
import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

log = logging.getLogger(__name__)

KINDS = (
    "campaign_started", "preparing", "campaign_paused", "campaign_resumed", "campaign_finished",
    "trial_started", "trial_progress", "trial_finished", "supply_readback", "tracked_position", "fault", "log",
)


@dataclass(frozen=True)
class CampaignEvent:
    """One event: ``kind`` (see :data:`KINDS`), the campaign, a sequence number, wall time [s], data."""

    kind: str
    campaign_id: str
    seq: int
    t: float
    data: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"kind": self.kind, "campaign_id": self.campaign_id, "seq": self.seq, "t": self.t, "data": self.data}


class Subscription:
    """A bounded queue of events; the oldest is dropped when full (``dropped`` counts them)."""

    def __init__(self, bus: "EventBus", maxsize: int):
        self._bus = bus
        self._queue: queue.Queue[CampaignEvent] = queue.Queue(maxsize)
        self.dropped = 0

    def _offer(self, event: CampaignEvent) -> None:
        while True:
            try:
                self._queue.put_nowait(event)
                return
            except queue.Full:
                try:
                    self._queue.get_nowait()
                    self.dropped += 1
                except queue.Empty:
                    pass

    def get(self, timeout: float | None = None) -> CampaignEvent | None:
        """The next event, or None after ``timeout`` seconds."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def close(self) -> None:
        self._bus._remove(self)

    def __enter__(self) -> "Subscription":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class EventBus:
    """Fan-out of campaign events to callbacks and queues; thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._callbacks: list[Callable[[CampaignEvent], None]] = []
        self._subscriptions: list[Subscription] = []
        self._pending: queue.SimpleQueue[CampaignEvent | None] = queue.SimpleQueue()
        self._seq = itertools.count()
        self._dispatcher = threading.Thread(target=self._dispatch, name="campaign-events", daemon=True)
        self._dispatcher.start()

    def publish(self, kind: str, campaign_id: str, **data) -> CampaignEvent:
        """Publish an event; returns at once."""
        event = CampaignEvent(kind, campaign_id, next(self._seq), time.time(), data)
        with self._lock:
            subscriptions = list(self._subscriptions)
        for subscription in subscriptions:
            subscription._offer(event)
        self._pending.put(event)
        return event

    def subscribe(self, callback: Callable[[CampaignEvent], None]) -> Callable[[], None]:
        """Call ``callback(event)`` for every later event; returns the function that unsubscribes."""
        with self._lock:
            self._callbacks.append(callback)

        def unsubscribe() -> None:
            with self._lock:
                if callback in self._callbacks:
                    self._callbacks.remove(callback)

        return unsubscribe

    def listen(self, maxsize: int = 1000) -> Subscription:
        """A queue receiving every later event."""
        subscription = Subscription(self, maxsize)
        with self._lock:
            self._subscriptions.append(subscription)
        return subscription

    def drain(self, timeout: float = 5.0) -> bool:
        """Wait until every event published so far has been handed to the callbacks, at most
        ``timeout`` [s]; whether they all were (a warning is logged when not)."""
        done = threading.Event()
        self._pending.put(_Marker(done))
        if done.wait(timeout):
            return True
        log.warning("the event bus did not deliver its events within %.1f s: a listener is slow or stuck", timeout)
        return False

    def _remove(self, subscription: Subscription) -> None:
        with self._lock:
            if subscription in self._subscriptions:
                self._subscriptions.remove(subscription)

    def _dispatch(self) -> None:
        while True:
            event = self._pending.get()
            if isinstance(event, _Marker):
                event.done.set()
                continue
            with self._lock:
                callbacks = list(self._callbacks)
            for callback in callbacks:
                try:
                    callback(event)
                except Exception:
                    log.exception("event callback %r failed on %s", callback, event.kind)


@dataclass
class _Marker:
    done: threading.Event
