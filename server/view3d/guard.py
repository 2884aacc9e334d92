"""viser's listening socket, answering only the console's relay (server/view3d_door.py)."""
from __future__ import annotations

import threading
from contextlib import contextmanager

_SERVE_PATCH_LOCK = threading.Lock()
UPSTREAM_SECRET_HEADER = "X-Aermani-View3d-Secret"


@contextmanager
def only_with_secret(secret: str):
    """While a ViserServer is constructed inside this block, its listening socket answers only
    WebSocket upgrades that carry `secret` in UPSTREAM_SECRET_HEADER; every other request (viser's
    own page included) gets 403. viser offers no hook for this, so the websockets `serve` it calls
    is wrapped for the duration of the construction (viser binds before its constructor returns);
    the lock keeps two constructions from interleaving. tests/server/test_view3d_door.py checks
    that the guard holds with the pinned viser/websockets versions."""
    import hmac
    from http import HTTPStatus

    import websockets.asyncio.server as ws_server

    original = ws_server.serve

    def guarded_serve(handler, *args, process_request=None, **kwargs):
        def check(connection, request):
            given = request.headers.get(UPSTREAM_SECRET_HEADER, "")
            if request.headers.get("Upgrade", "").lower() != "websocket" or not hmac.compare_digest(
                    given.encode(), secret.encode()):
                return connection.respond(HTTPStatus.FORBIDDEN, "the 3D view is reached through the console\n")
            return process_request(connection, request) if process_request is not None else None
        return original(handler, *args, process_request=check, **kwargs)

    with _SERVE_PATCH_LOCK:
        ws_server.serve = guarded_serve
        try:
            yield
        finally:
            ws_server.serve = original
