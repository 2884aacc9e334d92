"""The setpoint stream: a dedicated thread sending offboard setpoints on absolute monotonic deadlines.

Why a thread and not an asyncio task: on a loaded 2-core machine the event loop (telemetry
callbacks, event fan-out, command awaits) adds tens of ms of wake-up jitter; a thread that only
sleeps to its next deadline and calls MAVSDK's synchronous setter keeps the interval tight. It
asks for SCHED_FIFO (falling back to a lower nice value) so other processes cannot starve it, and
spins (yielding) through the last few ms before each deadline: measured here, a bare 20 Hz sleeping
thread wakes up to 30 ms late at p99 on an idle VM, and < 1 ms late with a 5 ms spin (~10 % of one core).

The control loop (asyncio) sets the target (position + velocity, world frame, body point) at
its own pace; the thread extrapolates it along the velocity to the send instant, so a target
that is one control tick old is still sent where the plan is *now*.
"""
from __future__ import annotations

import os
import threading
import time
from typing import Callable

import numpy as np

# Every setpoint carries a sequence code in its yaw (0, 0.01, ... 0.07 deg, harmless): PX4 echoes the
# setpoint it tracks (POSITION_TARGET_LOCAL_NED), so a change of code there is one setpoint of ours
# received, and a code that stops changing is a stream that stopped at the vehicle - even when
# every setpoint is the same position (hover, gates).
YAW_CODES = 8
YAW_CODE_STEP_DEG = 0.01
# A planned yaw (issue #23) is quantised to multiples of YAW_CODES steps (0.08 deg) and carries the
# code on top, shifted by a quarter step so that no round PX4 yaw of its own (0.5 deg) reads as ours;
# the code is the residue mod YAW_CODES (a turn of 360 deg is 36000 steps: the residue survives wrapping).
YAW_CODE_OFFSET_STEPS = 0.25


def next_deadline(t0_s: float, period_s: float, k: int, now_s: float) -> tuple[int, float]:
    """(k, t0 + k * period): the k-th tick of a schedule fixed at t0 (absolute deadlines do not drift
    the way sleep(period) accumulation does), or - when that tick has passed (overran, descheduled) -
    the first tick still ahead: a late tick is skipped, never sent in a burst."""
    t_next = t0_s + k * period_s
    if t_next < now_s:
        k = int((now_s - t0_s) / period_s) + 1
        t_next = t0_s + k * period_s
    return k, t_next


def _raise_priority() -> str:
    tid = threading.get_native_id()
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(10))
        return "SCHED_FIFO"
    except (AttributeError, PermissionError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, tid, -10)
        return "nice -10"
    except (AttributeError, PermissionError, OSError):
        return "default"


class SetpointStreamer:
    def __init__(self, send: Callable[[np.ndarray, np.ndarray, int, np.ndarray | None], None], rate_hz: float,
                 p_world, v_world=(0.0, 0.0, 0.0), realtime: bool = True, max_extrapolation_s: float = 0.2,
                 spin_s: float = 0.005):
        self._send = send            # send(p_body_world, v_world, seq, a_world): converts to NED and calls MAVSDK
        self.period_s = 1.0 / rate_hz
        self._lock = threading.Lock()
        # (position, velocity, when set, acceleration feed-forward or None = not sent, world yaw deg or
        # None = PX4 yaw 0): one tuple under the lock, so the thread never mixes two targets
        self._target = (np.asarray(p_world, float), np.asarray(v_world, float), time.monotonic(), None, None)
        self._stop = threading.Event()
        self._realtime = realtime
        self._max_extrap_s = max_extrapolation_s
        self._spin_s = spin_s
        self.send_times: list[float] = []
        self.wake_lateness_s: list[float] = []   # diagnostics: scheduling vs time spent in MAVSDK
        self.send_duration_s: list[float] = []
        self.errors: list[str] = []
        self.priority = "not started"
        self._thread = threading.Thread(target=self._run, name="setpoint-stream", daemon=True)

    def start(self) -> "SetpointStreamer":
        self._send_now()  # the first setpoint goes out before anyone asks for offboard
        self._thread.start()
        return self

    def set_target(self, p_world, v_world, a_world=None, yaw_world_deg: float | None = None) -> None:
        with self._lock:
            self._target = (np.asarray(p_world, float), np.asarray(v_world, float), time.monotonic(),
                            None if a_world is None else np.asarray(a_world, float),
                            None if yaw_world_deg is None else float(yaw_world_deg))

    def target_now(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(position extrapolated along the velocity to now, velocity, acceleration or None)."""
        with self._lock:
            p, v, t, a, _ = self._target
        dt = min(max(time.monotonic() - t, 0.0), self._max_extrap_s)
        return p + v * dt, v, a

    @property
    def yaw_target_deg(self) -> float | None:
        with self._lock:
            return self._target[4]

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(2.0)

    def _send_now(self) -> None:
        p, v, a = self.target_now()
        yaw = self.yaw_target_deg
        t = time.monotonic()
        try:
            if yaw is None:
                self._send(p, v, len(self.send_times), a)
            else:
                self._send(p, v, len(self.send_times), a, yaw)
        except Exception as e:  # noqa: BLE001 - keep the schedule; the control loop sees the errors
            self.errors.append(repr(e))
            return
        self.send_times.append(t)

    def _run(self) -> None:
        if self._realtime:
            self.priority = _raise_priority()
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            now = time.monotonic()
            k, t_next = next_deadline(t0, self.period_s, k + 1, now)
            # Sleep to just before the deadline, then yield-spin the rest: an idle (halted) vCPU
            # of a virtual machine can take tens of ms to wake from a timed sleep, a busy one does not.
            if self._stop.wait(max(t_next - now - self._spin_s, 0.0)):
                break
            while time.monotonic() < t_next and not self._stop.is_set():
                time.sleep(0)  # releases the GIL each turn
            self.wake_lateness_s.append(time.monotonic() - t_next)
            self._send_now()
            self.send_duration_s.append(time.monotonic() - self.send_times[-1] if self.send_times else 0.0)


def raise_thread_priority() -> None:
    """nice -10 for this thread (and the MAVSDK threads it creates after), when allowed.
    Why: the SCHED_FIFO setpoint thread still needs the GIL, and a normal-priority thread of this
    process holding it while preempted by other processes is a priority inversion: on this 2-core
    host at load 6-10 it showed as 200+ ms gaps in the stream and in the vision feed."""
    import os
    try:
        os.setpriority(os.PRIO_PROCESS, 0, min(os.getpriority(os.PRIO_PROCESS, 0), -10))
    except (AttributeError, PermissionError, OSError):
        pass
