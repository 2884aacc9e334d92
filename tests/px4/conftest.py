"""Stock PX4 SITL (SIH quadrotor) from ../shared/tools/px4-sitl, one instance per test.

Each test names its own instance number N in 1..9 (PX4 sends to UDP 14540+N on 127.0.0.1; above 9
every instance shares 14549), so tests can run
in parallel; every PX4 process group is killed at teardown. Skipped, with the reason, when the
PX4 folder is absent."""
from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PX4_DIR = Path(os.environ.get("AERMANI_PX4_SITL", ROOT.parent / "shared" / "tools" / "px4-sitl"))


class Px4:
    def __init__(self, instance: int, workdir: Path):
        self.instance, self.workdir = instance, workdir
        self.port = 14540 + instance
        self.url = f"udpin://127.0.0.1:{self.port}"
        self.pid: int | None = None

    def start(self, ready_timeout_s: float = 40.0, ready: str = "Ready for takeoff") -> "Px4":
        """`ready`: the log line to wait for (a PX4 restarted with GPS off never says "Ready for
        takeoff" before a pose source feeds it: "Startup script returned successfully")."""
        out = subprocess.run([str(PX4_DIR / "start"), "-i", str(self.instance), str(self.workdir)],
                             capture_output=True, text=True, check=True, timeout=30).stdout.split()
        self.pid = int(out[0])
        t_end = time.monotonic() + ready_timeout_s
        while ready not in self.log():
            if time.monotonic() > t_end:
                raise RuntimeError(f"PX4 instance {self.instance} not ready in {ready_timeout_s:.0f} s:\n{self.log()[-2000:]}")
            if not self.alive():
                raise RuntimeError(f"PX4 instance {self.instance} exited at start:\n{self.log()[-2000:]}")
            time.sleep(0.2)
        return self

    def log(self) -> str:
        p = self.workdir / "px4.log"
        return p.read_text(errors="replace") if p.exists() else ""

    def cmd(self, *args: str) -> str:
        a = list(args)
        if self.instance:
            a[1:1] = ["--instance", str(self.instance)]
        return subprocess.run([str(PX4_DIR / "px4-cmd"), str(self.workdir), *a], capture_output=True, text=True,
                              timeout=20).stdout

    def alive(self) -> bool:
        if self.pid is None:
            return False
        try:
            pid, _ = os.waitpid(self.pid, os.WNOHANG)
        except ChildProcessError:
            pid = 0
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        return pid == 0

    def stop_cleanly(self) -> None:
        """SIGINT: PX4 shuts down and closes its flight log (ULog), as scripts/bench_px4.py stops it."""
        if self.pid is None:
            return
        try:
            os.killpg(self.pid, signal.SIGINT)
        except ProcessLookupError:
            return
        t_end = time.monotonic() + 5
        while self.alive() and time.monotonic() < t_end:
            time.sleep(0.05)
        self.kill()

    def kill(self) -> None:
        if self.pid is None:
            return
        try:
            os.killpg(self.pid, signal.SIGKILL)  # `start` runs PX4 under setsid: its own group
        except ProcessLookupError:
            pass
        t_end = time.monotonic() + 5
        while self.alive() and time.monotonic() < t_end:
            time.sleep(0.05)


@pytest.fixture
def px4(tmp_path):
    if not (PX4_DIR / "start").exists():
        pytest.skip(f"stock PX4 SITL not found at {PX4_DIR} (../shared/tools/px4-sitl)")
    made: list[Px4] = []

    def start(instance: int) -> Px4:
        p = Px4(instance, tmp_path / f"px4-{instance}")
        made.append(p)
        return p.start()

    yield start
    for p in made:
        p.kill()


@pytest.fixture
def px4_executor(connected_executor):
    """`await make(p, wrap_send=None, **cfg)`: an executor connected to the PX4 `p`."""
    return lambda p, wrap_send=None, **cfg: connected_executor(p.url, 20.0, wrap_send, **cfg)
