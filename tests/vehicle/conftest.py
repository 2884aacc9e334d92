"""Fixtures: a simulated PX4 vehicle in a subprocess on a free 127.0.0.1 port, and a connected
executor. MAVSDK runs for real against it over UDP."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class SimProcess:
    def __init__(self, port: int, events_path: Path, args: list[str]):
        self.port, self.events_path, self.args = port, events_path, args
        self.proc: subprocess.Popen | None = None

    def start(self) -> "SimProcess":
        self.proc = subprocess.Popen([sys.executable, "-m", "vehicle.sim", "--port", str(self.port),
                                      "--events", str(self.events_path), *self.args],
                                     cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
        # a sim with its camera imports open3d and builds its world first: ~3 s on a quiet host, >10 s seen
        # on a loaded one (a bound on starting at all, not a speed figure)
        t_end = time.monotonic() + 40
        while not any(e["event"] == "ready" for e in self.events()):
            assert self.proc.poll() is None, "sim-vehicle exited at start"
            assert time.monotonic() < t_end, "sim-vehicle did not start"
            time.sleep(0.05)
        return self

    def events(self) -> list[dict]:
        if not self.events_path.exists():
            return []
        return [json.loads(line) for line in self.events_path.read_text().splitlines() if line.strip()]

    def event(self, name: str) -> dict | None:
        return next((e for e in self.events() if e["event"] == name), None)

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()


@pytest.fixture
def sim_factory(tmp_path):
    sims: list[SimProcess] = []
    port = free_udp_port()

    def make(*args: str, port_: int | None = None) -> SimProcess:
        s = SimProcess(port_ or port, tmp_path / f"sim{len(sims)}.jsonl", list(args))
        sims.append(s)
        return s.start()

    make.port = port
    yield make
    for s in sims:
        s.stop()


class StallingSend:
    """A setpoint send path that stalls on demand: after stall(), every call still returns, nothing
    is sent (the failure seen on PX4 in issue 12; MAVSDK's own resend of the last setpoint goes on).
    Pass `wrap` as Executor(wrap_send=...)."""

    def __init__(self):
        self.stalled = False
        self.dropped = 0

    def stall(self) -> None:
        self.stalled = True

    def wrap(self, send):
        def stalling_send(*args, **kwargs):
            if self.stalled:
                self.dropped += 1
                return
            send(*args, **kwargs)
        return stalling_send


@pytest.fixture
def executor_factory(connected_executor):
    """`await make(port, wrap_send=None, **cfg)`: an executor connected to the simulated vehicle on `port`."""
    return lambda port, wrap_send=None, **cfg: connected_executor(f"udpin://127.0.0.1:{port}", 10.0, wrap_send, **cfg)
