"""The console started for a benchmark or a test, one way for both: `aermani-place serve` as a child
process on a free port, waited for until its API answers (ConsoleProcess), or the demo console in
this process with its simulated vehicle up (demo_console).

It lives in the package (like fastapi.testclient) so that scripts/bench_*.py and tests/ import the
same launcher as `server.testing`: tests need not import from scripts/, nor scripts from tests/."""
from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx

from pipeline.errors import AermaniError

ROOT = Path(__file__).resolve().parents[1]


class ConsoleStartError(AermaniError):
    """The console exited, or did not answer, before it was up; the message carries its log's tail."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ConsoleProcess:
    """`python -m cli serve --port P --data DATA_DIR *serve_args` with a fresh token, its output in
    `log_path`, in its own session (stop() ends everything it started)."""

    def __init__(self, data_dir: Path, log_path: Path, serve_args: list[str]):
        self.data_dir, self.log_path, self.serve_args = Path(data_dir), Path(log_path), list(serve_args)
        self.proc: subprocess.Popen | None = None
        self._log_file = None

    def start(self, timeout_s: float = 90.0) -> "ConsoleProcess":
        """Start it and wait until GET /api/v1/info answers 200; ConsoleStartError (and the process
        stopped) when it exits first or does not answer within `timeout_s`."""
        port = free_port()
        self.token = secrets.token_urlsafe(16)
        self.base = f"http://127.0.0.1:{port}"
        path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
        env = {**os.environ, "PYTHONPATH": path, "AERMANI_SERVE_TOKEN": self.token}
        self._log_file = open(self.log_path, "w")
        self.proc = subprocess.Popen([sys.executable, "-m", "cli", "serve", "--port", str(port), "--data", str(self.data_dir),
                                      *self.serve_args], cwd=ROOT, env=env, stdout=self._log_file,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        self.http = httpx.Client(base_url=self.base, headers={"Authorization": f"Bearer {self.token}"}, timeout=60.0)
        t_end = time.monotonic() + timeout_s
        while True:
            try:
                if self.http.get("/api/v1/info").status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None or time.monotonic() > t_end:
                why = (f"exited (rc {self.proc.returncode})" if self.proc.poll() is not None
                       else f"did not answer /api/v1/info in {timeout_s:.0f} s")
                self.stop()
                raise ConsoleStartError(f"the console {why}; its log {self.log_path}:\n{self.log()[-3000:]}")
            time.sleep(0.3)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        """Ctrl-C to its process group (the console stops what it started), SIGKILL after 15 s."""
        if self.alive():
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None

    def vehicle(self) -> dict:
        return self.http.get("/api/v1/vehicle").json()

    def job(self, job_id: str) -> dict:
        return self.http.get(f"/api/v1/jobs/{job_id}").json()


def wait_demo_ready(c, timeout_s: float = 60.0, pose_samples_min: int = 0) -> None:
    """Until the demo's simulated vehicle is READY and (pose_samples_min > 0) its pose stream has
    fed the camera at least that many samples (a capture needs the pose at the image's time)."""
    def up() -> bool:
        return bool(c.get("/api/v1/vehicle").json()["ready"]
                    and (pose_samples_min <= 0 or c.get("/api/v1/camera").json()["pose_samples"] >= pose_samples_min))
    t_end = time.monotonic() + timeout_s
    while not up():
        if time.monotonic() > t_end:
            raise ConsoleStartError(f"the demo vehicle or its pose stream did not come up in {timeout_s:.0f} s")
        time.sleep(0.2)


@contextmanager
def demo_console(prefix: str, token: str = "bench", pose_samples_min: int = 0) -> Iterator:
    """The demo console in this process (TestClient, lifespan included) on a fresh demo library in a
    temporary folder (removed after), authorised with `token`, its vehicle up (wait_demo_ready)."""
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.demo import ensure_demo_library
    from server.settings import ServerSettings
    tmp = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        ensure_demo_library(tmp / "scenes")
        settings = ServerSettings(data_dir=tmp / "data", scenes_dir=tmp / "scenes", token=token, view3d=False,
                                  demo=True, cpu_processes=False)
        with TestClient(create_app(settings), raise_server_exceptions=False) as c:
            c.headers["Authorization"] = f"Bearer {token}"
            wait_demo_ready(c, pose_samples_min=pose_samples_min)
            yield c
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
