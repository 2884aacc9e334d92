"""In-process fan-out of events to SSE clients: one channel per job, one for the vehicle.

Each subscriber has its own bounded queue; a client too slow to keep up loses the oldest
telemetry (never a state change: those are persisted and every state event carries the whole
job, so a late or lossy client catches up from the next one or from a reconnect)."""
from __future__ import annotations

import asyncio
from collections import defaultdict
from typing import Any

VEHICLE = "vehicle"


class EventHub:
    def __init__(self, queue_size: int = 1000):
        self._subs: dict[str, set[asyncio.Queue]] = defaultdict(set)
        self._queue_size = queue_size
        self._loop: asyncio.AbstractEventLoop | None = None

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop

    def publish(self, channel: str, event: dict[str, Any]) -> None:
        """Call on the event loop."""
        for q in list(self._subs.get(channel, ())):
            if q.full():
                try:
                    q.get_nowait()
                except asyncio.QueueEmpty:
                    pass
            q.put_nowait(event)

    def publish_threadsafe(self, channel: str, event: dict[str, Any]) -> None:
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self.publish, channel, event)

    def subscribe(self, channel: str) -> asyncio.Queue:
        q: asyncio.Queue = asyncio.Queue(self._queue_size)
        self._subs[channel].add(q)
        return q

    def unsubscribe(self, channel: str, q: asyncio.Queue) -> None:
        self._subs.get(channel, set()).discard(q)
        if not self._subs.get(channel):
            self._subs.pop(channel, None)

    def close_all(self) -> None:
        for qs in self._subs.values():
            for q in qs:
                try:
                    q.put_nowait(None)
                except asyncio.QueueFull:
                    pass
