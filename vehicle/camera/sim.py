"""The simulated vehicle's camera, read over its local TCP port (`python -m vehicle.sim --camera`
prints the port in its `camera` event)."""
from __future__ import annotations

import socket

from .base import CameraError, CameraFrame
from .wire import GRAB, read_frame


class SimCamera:
    name = "sim"

    def __init__(self, port: int, host: str = "127.0.0.1", connect_timeout_s: float = 2.0):
        self.host, self.port = host, int(port)
        try:
            self._sock = socket.create_connection((host, self.port), timeout=connect_timeout_s)
        except OSError as e:
            raise CameraError(f"no simulated camera at {host}:{self.port} ({e}): start the sim with --camera "
                              "and use the port from its `camera` event") from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def grab(self, timeout_s: float = 2.0) -> CameraFrame:
        """A frame rendered now from the vehicle's current true pose (the simulator's exposure)."""
        self._sock.settimeout(timeout_s)
        try:
            self._sock.sendall(GRAB)
            return read_frame(self._sock)
        except socket.timeout:
            raise CameraError(f"the simulated camera sent no frame within {timeout_s:.1f} s") from None
        except OSError as e:
            raise CameraError(f"simulated camera link failed: {e}") from None

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> "SimCamera":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
