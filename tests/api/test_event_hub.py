"""The event hub: publishing never waits on a client; a client that falls behind is told what it lost."""

from __future__ import annotations

import asyncio
import threading

from rig.api.events import CLOSED_KIND, QUEUE_LENGTH, EventHub


def test_a_stalled_subscriber_loses_its_oldest_events_and_is_told_how_many():
    hub = EventHub()
    extra = 44

    async def scenario():
        with hub.subscribe() as subscription:
            publisher = threading.Thread(target=lambda: [hub.publish("progress", {"done": n}) for n in range(QUEUE_LENGTH + extra)])
            publisher.start()
            publisher.join(5)
            assert not publisher.is_alive()
            await asyncio.sleep(0.05)
            notice = await subscription.next(1.0)
            assert (notice.kind, notice.data) == ("dropped", {"events_lost": extra})
            received = [(await subscription.next(1.0)).data["done"] for _ in range(QUEUE_LENGTH)]
            assert received == list(range(extra, QUEUE_LENGTH + extra))
            assert await subscription.next(0.01) is None
        assert hub.subscriber_count == 0

    asyncio.run(scenario())
    assert hub.latest("progress").data == {"done": QUEUE_LENGTH + extra - 1}


def test_closing_the_hub_ends_every_subscription():
    hub = EventHub()

    async def scenario():
        first, second = hub.subscribe(), hub.subscribe()
        threading.Thread(target=hub.close).start()
        assert (await first.next(1.0)).kind == CLOSED_KIND
        assert (await second.next(1.0)).kind == CLOSED_KIND
        assert hub.closed

    asyncio.run(scenario())
