"""Fan-out of rig events from the engine's threads to the server's live clients.

The engine publishes from any thread and never waits: each subscriber has a bounded
queue on the server's event loop, and a subscriber that falls behind loses its oldest
events (it is told how many in a ``dropped`` event) instead of slowing the publisher.
"""

from __future__ import annotations

import asyncio
import itertools
import threading
import time
from dataclasses import dataclass, field
from typing import Any

QUEUE_LENGTH = 256
CLOSED_KIND = "closed"


@dataclass(frozen=True)
class RigEvent:
    """One event: ``kind`` names it (``trial_started``, ``progress``, ...), ``data`` is JSON-ready.

    ``seq`` increases by one per published event; ``time_s`` is the wall-clock time
    (s since the epoch) at publication.
    """

    seq: int
    kind: str
    data: dict[str, Any]
    time_s: float = field(default_factory=time.time)


class _Subscriber:
    """One client's queue, fed only on the event loop's thread."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.queue: asyncio.Queue[RigEvent] = asyncio.Queue(maxsize=QUEUE_LENGTH)
        self.dropped = 0

    def offer(self, event: RigEvent) -> None:
        """Enqueue, dropping the oldest event when the client is behind."""
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(event)


class EventHub:
    """Thread-safe publish, asyncio subscribe; remembers the latest event of each kind."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subscribers: set[_Subscriber] = set()
        self._latest: dict[str, RigEvent] = {}
        self._seq = itertools.count(1)
        self._closed = False

    def close(self) -> None:
        """End every subscription (the server is shutting down); later ones end at once."""
        with self._lock:
            self._closed = True
            subscribers = tuple(self._subscribers)
        self._deliver(subscribers, RigEvent(0, CLOSED_KIND, {}))

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has been called."""
        return self._closed

    def publish(self, kind: str, data: dict[str, Any]) -> RigEvent:
        """Send ``data`` as a ``kind`` event to every subscriber; never blocks."""
        with self._lock:
            event = RigEvent(next(self._seq), kind, dict(data))
            self._latest[kind] = event
            subscribers = tuple(self._subscribers)
        self._deliver(subscribers, event)
        return event

    def _deliver(self, subscribers: tuple[_Subscriber, ...], event: RigEvent) -> None:
        """Hand ``event`` to each subscriber's loop; one whose loop has closed is dropped."""
        for subscriber in subscribers:
            try:
                subscriber.loop.call_soon_threadsafe(subscriber.offer, event)
            except RuntimeError:
                self._discard(subscriber)

    def latest(self, kind: str) -> RigEvent | None:
        """The most recent event of ``kind``, or None."""
        with self._lock:
            return self._latest.get(kind)

    def subscribe(self) -> "Subscription":
        """A new subscription bound to the running event loop (call from the loop)."""
        subscriber = _Subscriber(asyncio.get_running_loop())
        with self._lock:
            self._subscribers.add(subscriber)
        return Subscription(self, subscriber)

    @property
    def subscriber_count(self) -> int:
        """How many clients are listening now."""
        with self._lock:
            return len(self._subscribers)

    def _discard(self, subscriber: _Subscriber) -> None:
        with self._lock:
            self._subscribers.discard(subscriber)


class Subscription:
    """An async source of events for one client; close it when the client leaves."""

    def __init__(self, hub: EventHub, subscriber: _Subscriber) -> None:
        self._hub = hub
        self._subscriber = subscriber
        self._reported_dropped = 0

    async def next(self, timeout_s: float) -> RigEvent | None:
        """The next event, a ``dropped`` notice after an overflow, or None after ``timeout_s``."""
        subscriber = self._subscriber
        if subscriber.dropped != self._reported_dropped:
            lost = subscriber.dropped - self._reported_dropped
            self._reported_dropped = subscriber.dropped
            return RigEvent(0, "dropped", {"events_lost": lost})
        try:
            return await asyncio.wait_for(subscriber.queue.get(), timeout_s)
        except asyncio.TimeoutError:
            return None

    def close(self) -> None:
        """Stop receiving events."""
        self._hub._discard(self._subscriber)

    def __enter__(self) -> "Subscription":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
