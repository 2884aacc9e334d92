"""Fixtures for the console: a demo scene library generated once per session (copied per test),
the app through its ASGI interface (TestClient runs the lifespan), and real `aermani-place
serve` processes on 127.0.0.1."""
from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "test-token-0123456789"


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def demo_library(tmp_path_factory) -> Path:
    from server.demo import ensure_demo_library
    root = tmp_path_factory.mktemp("demo-lib") / "scenes"
    ensure_demo_library(root)
    return root


@pytest.fixture
def scenes_dir(demo_library, tmp_path) -> Path:
    dst = tmp_path / "scenes"
    shutil.copytree(demo_library, dst)
    return dst


def make_settings(tmp_path: Path, scenes_dir: Path, **kw):
    from server.settings import ServerSettings
    return ServerSettings(data_dir=tmp_path / "data", scenes_dir=scenes_dir, token=TOKEN, view3d=kw.pop("view3d", False), **kw)


@pytest.fixture
def client_factory(tmp_path, scenes_dir):
    """TestClient over the ASGI app (lifespan included)."""
    from fastapi.testclient import TestClient

    from server.app import create_app
    made = []

    def make(**kw):
        app = create_app(make_settings(tmp_path, scenes_dir, **kw))
        c = TestClient(app, raise_server_exceptions=False)
        c.__enter__()
        c.headers["Authorization"] = f"Bearer {TOKEN}"
        made.append(c)
        return c

    yield make
    for c in made:
        c.__exit__(None, None, None)


@pytest.fixture
def client(client_factory):
    return client_factory()


def wait_state(c, job_id: str, states, timeout_s: float = 30.0) -> dict:
    """Poll the job: every 50 ms for its first second, then every 250 ms. Why not 50 ms throughout:
    with the console in this process (TestClient) a GET of a planned job (~40 KB of JSON) holds the
    GIL 12-20 ms on this host, so 20 polls a second through a flight took a quarter to a half of a
    core from the executor's setpoint thread - a loaded CI host read it as setpoint stalls."""
    states = {states} if isinstance(states, str) else set(states)
    t0 = time.monotonic()
    t_end = t0 + timeout_s
    while True:
        j = c.get(f"/api/v1/jobs/{job_id}").json()
        if j["state"] in states:
            return j
        assert time.monotonic() < t_end, f"job {job_id} stayed {j['state']} (wanted {states}): {j.get('message')}"
        time.sleep(0.05 if time.monotonic() - t0 < 1.0 else 0.25)


class ServeProcess:
    """`aermani-place serve` as a real process; its output is kept for the tests to read."""

    def __init__(self, tmp_path: Path, scenes_dir: Path | None, args: list[str], env: dict | None = None):
        self.port = free_port()
        self.data = tmp_path / "data"
        self.log = tmp_path / f"serve-{self.port}.log"
        self.args = ["--port", str(self.port), "--data", str(self.data)] + (["--scenes", str(scenes_dir)] if scenes_dir else []) + args
        self.env = {**os.environ, "AERMANI_SERVE_TOKEN": TOKEN, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.proc: subprocess.Popen | None = None
        self.base = f"http://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 90.0) -> "ServeProcess":
        self._fh = open(self.log, "ab")
        self.proc = subprocess.Popen([sys.executable, "-m", "cli", "serve", *self.args], cwd=ROOT, env=self.env,
                                     stdout=self._fh, stderr=subprocess.STDOUT, start_new_session=True)
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            assert self.proc.poll() is None, f"serve exited: {self.output()[-3000:]}"
            if "Ctrl-C stops" in self.output():
                return self
            time.sleep(0.1)
        raise AssertionError(f"serve did not start: {self.output()[-3000:]}")

    def output(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.base, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30)

    def kill9(self) -> None:
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def stop(self, sig=signal.SIGINT) -> int | None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        if getattr(self, "_fh", None):
            self._fh.close()
        return None if self.proc is None else self.proc.returncode


@pytest.fixture
def serve_factory(tmp_path, scenes_dir):
    made: list[ServeProcess] = []

    def make(*args: str, env: dict | None = None, scenes: Path | None | bool = True, path: Path | None = None) -> ServeProcess:
        sp = ServeProcess(path or tmp_path, scenes_dir if scenes is True else (scenes or None), list(args), env)
        made.append(sp)
        return sp.start()

    yield make
    for sp in made:
        sp.stop()


def children_of(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    out = subprocess.run(["ps", "-o", "stat=", "-p", str(pid)], capture_output=True, text=True).stdout.strip()
    return bool(out) and not out.startswith("Z")


TOKEN_RE = re.compile(r"#token=(\S+)")


def gt_pixel(scene_dir: Path) -> list[float]:
    """The ground-truth goal projected into the scene image (what a perfect click would be)."""
    from pipeline.bench.localizers import gt_pixel as _gt
    from pipeline.task import load_task
    return [round(float(x), 2) for x in _gt(load_task(scene_dir))]


@pytest.fixture
def demo(client_factory):
    """The demo console in process (TestClient), its simulated vehicle and camera up."""
    from server.testing import wait_demo_ready
    c = client_factory(demo=True, cpu_processes=False)
    wait_demo_ready(c, pose_samples_min=6)
    return c
