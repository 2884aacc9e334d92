"""The one door to the 3D view: viser's client page and its WebSocket reached only through the
console's own origin and its token.

viser has no authentication and checks no Origin, and any web page may open a WebSocket to
127.0.0.1, so viser itself listens on loopback and refuses every connection that lacks a secret only
this process knows (`View3D(upstream_secret=...)`); the browser reaches it through this relay:

    page --POST /api/v1/view3d/ticket (bearer)--> ticket (short-lived, in memory)
    iframe  GET  /view3d/t/<ticket>/     viser's client page (static; no data in it)
            WS   /view3d/t/<ticket>      Origin = the console's own (or a listed one) and a live
                                         ticket, else refused before the upgrade completes;
                                         relayed to viser with the secret; size and rate limits.

The ticket sits in the path because viser's client derives its WebSocket URL from the page's own
URL without the query. Clicks in the scene never reach viser: the relay takes them out of the
stream and hands them, with the ticket's session, to `on_click` - so a plan changed from the 3D
view is always attributed to an authenticated operator session ("3d" in the job's history)."""
from __future__ import annotations

import asyncio
import logging
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable
from urllib.parse import urlsplit

from fastapi import WebSocket
from starlette.websockets import WebSocketDisconnect

from .view3d import UPSTREAM_SECRET_HEADER

log = logging.getLogger("aermani.view3d.door")

TICKET_TTL_S = 60.0          # a ticket opens connections for this long after it was issued ...
RECONNECT_GRACE_S = 30.0     # ... and, once used, while a connection is open and this long after
MAX_CONNECTIONS = 8          # open 3D views at once (every tab of every operator)
MAX_MESSAGE_BYTES = 64 * 1024      # a camera move is ~0.2 kB, a GUI update less; nothing the client sends is big
MESSAGES_PER_S, MESSAGE_BURST = 120.0, 240    # camera moves stream at the display rate while dragging
CLICKS_PER_S, CLICK_BURST = 2.0, 3            # each click re-plans the job: a human's pace, not a flood

# (ray_origin_world, ray_direction_world, session) on the event loop; it must return at once (it
# schedules the ray cast and the override itself)
ClickHandler = Callable[[tuple[float, float, float], tuple[float, float, float], str], None]


@dataclass
class Ticket:
    secret: str
    session: str                      # short public id, recorded with what the session does
    issued_at: float
    open_connections: int = 0
    last_closed_at: float | None = None

    def valid(self, now: float) -> bool:
        if now - self.issued_at <= TICKET_TTL_S:
            return True
        if self.open_connections > 0:
            return True
        return self.last_closed_at is not None and now - self.last_closed_at <= RECONNECT_GRACE_S


class TicketBook:
    """Tickets in memory (a restart voids them all; the page asks again). Event-loop only."""

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self._clock = clock
        self._by_secret: dict[str, Ticket] = {}

    def issue(self) -> Ticket:
        self._sweep()
        t = Ticket(secrets.token_urlsafe(24), secrets.token_hex(4), self._clock())
        self._by_secret[t.secret] = t
        return t

    def check(self, secret: str) -> Ticket | None:
        for known, t in self._by_secret.items():   # constant-time per comparison
            if secrets.compare_digest(known.encode(), secret.encode()):
                return t if t.valid(self._clock()) else None
        return None

    def opened(self, t: Ticket) -> None:
        t.open_connections += 1

    def closed(self, t: Ticket) -> None:
        t.open_connections = max(0, t.open_connections - 1)
        t.last_closed_at = self._clock()

    def _sweep(self) -> None:
        now = self._clock()
        for k in [k for k, t in self._by_secret.items() if not t.valid(now)]:
            del self._by_secret[k]

    def __len__(self) -> int:
        return len(self._by_secret)


class Bucket:
    """Token bucket: `take()` is False when the caller is over its rate (the message is dropped)."""

    def __init__(self, rate_per_s: float, burst: int, clock: Callable[[], float] = time.monotonic):
        self.rate, self.burst, self._clock = rate_per_s, float(burst), clock
        self.tokens, self._t = float(burst), clock()

    def take(self) -> bool:
        now = self._clock()
        self.tokens = min(self.burst, self.tokens + (now - self._t) * self.rate)
        self._t = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


def origin_allowed(origin: str | None, host: str | None, extra: list[str]) -> bool:
    """The console's own origin (the page's scheme://host:port is what the browser's Host header
    names), or one the operator listed (a reverse proxy's public origin). No Origin: refused - every
    browser sends one on a WebSocket, and a non-browser client has no reason to omit it."""
    if not origin or origin == "null":
        return False
    if origin.rstrip("/") in {o.rstrip("/") for o in extra}:
        return True
    parts = urlsplit(origin)
    return parts.scheme in ("http", "https") and bool(host) and parts.netloc.lower() == host.lower()


@dataclass
class DoorStats:
    refused: dict[str, int] = field(default_factory=dict)
    dropped_messages: int = 0
    dropped_clicks: int = 0
    clicks: int = 0

    def refuse(self, why: str) -> None:
        self.refused[why] = self.refused.get(why, 0) + 1


class View3DDoor:
    """The relay. `upstream_port` and `upstream_secret` are the loopback viser server's."""

    def __init__(self, upstream_port: int, upstream_secret: str, on_click: ClickHandler,
                 allowed_origins: list[str] | None = None):
        self.upstream_port = upstream_port
        self.upstream_secret = upstream_secret
        self.on_click = on_click
        self.allowed_origins = list(allowed_origins or [])
        self.tickets = TicketBook()
        self.stats = DoorStats()
        self._open = 0
        self._page: bytes | None = None

    def client_page(self) -> bytes:
        if self._page is None:
            import viser
            self._page = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()
        return self._page

    async def _refuse(self, websocket: WebSocket, why: str, code: int = 1008) -> None:
        self.stats.refuse(why)
        log.warning("3D view connection refused: %s (origin %r)", why, websocket.headers.get("origin"))
        await websocket.close(code=code, reason=why)   # before accept: the handshake answers 403

    async def relay(self, websocket: WebSocket, ticket_secret: str) -> None:
        if not origin_allowed(websocket.headers.get("origin"), websocket.headers.get("host"), self.allowed_origins):
            return await self._refuse(websocket, "origin")
        ticket = self.tickets.check(ticket_secret)
        if ticket is None:
            return await self._refuse(websocket, "ticket")
        if self._open >= MAX_CONNECTIONS:
            return await self._refuse(websocket, "too_many_views", 1013)
        offered = [p.strip() for p in websocket.headers.get("sec-websocket-protocol", "").split(",") if p.strip()]
        proto = next((p for p in offered if p.startswith("viser-v")), None)
        if proto is None:
            return await self._refuse(websocket, "protocol")
        import websockets
        try:
            upstream = await websockets.connect(
                f"ws://127.0.0.1:{self.upstream_port}", subprotocols=[proto], compression=None, max_size=None,
                additional_headers={UPSTREAM_SECRET_HEADER: self.upstream_secret}, open_timeout=5)
        except Exception as e:  # noqa: BLE001 - viser gone: say so, never hang the page
            log.warning("3D view upstream unavailable: %s", e)
            return await self._refuse(websocket, "upstream", 1011)
        await websocket.accept(subprotocol=proto)
        self._open += 1
        self.tickets.opened(ticket)
        try:
            await self._pump(websocket, upstream, ticket)
        finally:
            self._open -= 1
            self.tickets.closed(ticket)
            await upstream.close()

    async def _pump(self, websocket: WebSocket, upstream, ticket: Ticket) -> None:
        async def down():   # viser -> browser, as is (the scene, zstd batches)
            async for msg in upstream:
                if isinstance(msg, bytes):
                    await websocket.send_bytes(msg)
                else:
                    await websocket.send_text(msg)

        async def up():     # browser -> viser, checked
            bucket, clicks = Bucket(MESSAGES_PER_S, MESSAGE_BURST), Bucket(CLICKS_PER_S, CLICK_BURST)
            while True:
                m = await websocket.receive()
                if m["type"] == "websocket.disconnect":
                    return
                data = m.get("bytes")
                if data is None:
                    data = (m.get("text") or "").encode()
                if len(data) > MAX_MESSAGE_BYTES:
                    self.stats.refuse("message_too_big")
                    await websocket.close(code=1009, reason="message too big")
                    return
                if not bucket.take():
                    self.stats.dropped_messages += 1
                    continue
                kind, ray = classify(data)
                if kind == "bad":
                    self.stats.refuse("not_viser")
                    await websocket.close(code=1003, reason="not a viser message")
                    return
                if kind == "pointer":
                    continue
                if kind == "click":      # never forwarded: viser's own click path changes nothing
                    if not clicks.take():
                        self.stats.dropped_clicks += 1
                        continue
                    self.stats.clicks += 1
                    self.on_click(ray[0], ray[1], ticket.session)
                    continue
                await upstream.send(data)

        tasks = [asyncio.ensure_future(down()), asyncio.ensure_future(up())]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        except WebSocketDisconnect:
            pass
        finally:
            for t in tasks:
                t.cancel()
            for t in tasks:
                try:
                    await t
                except (asyncio.CancelledError, WebSocketDisconnect):
                    pass
                except Exception as e:  # noqa: BLE001 - a closed socket on either side ends the relay
                    log.debug("3D view relay ended: %s", e)


def classify(data: bytes) -> tuple[str, tuple | None]:
    """What a client's message is: ("click", (ray_origin, ray_direction)), ("pointer", None) for
    other scene-pointer gestures (rectangle selection: the console uses none), ("viser", None) for
    any other viser message (forwarded), ("bad", None) for bytes that are no viser message (a msgpack
    map with a `type`)."""
    import msgspec
    try:
        msg = msgspec.msgpack.decode(data)
    except msgspec.DecodeError:
        return "bad", None
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        return "bad", None
    if msg["type"] != "ScenePointerMessage":
        return "viser", None
    if msg.get("event_type") != "click":
        return "pointer", None
    try:
        o = tuple(float(x) for x in msg["ray_origin"])
        d = tuple(float(x) for x in msg["ray_direction"])
    except (KeyError, TypeError, ValueError):
        return "bad", None
    if len(o) != 3 or len(d) != 3:
        return "bad", None
    return "click", (o, d)
