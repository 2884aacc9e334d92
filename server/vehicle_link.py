"""The one vehicle connection the console owns: the existing MAVSDK `Executor`, which job holds it,
its telemetry fanned out to every subscriber, and (with --demo) the simulated vehicle as a child
process that dies with the server."""
from __future__ import annotations

import asyncio
import ctypes
import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .domain_errors import InvalidInput, NoProfile, NotConnected, PositionQualityRefused, VehicleBusy
from .hub import VEHICLE, EventHub

log = logging.getLogger("aermani.console.vehicle")

# executor events worth keeping in a job's history (telemetry is streamed, not stored)
PERSISTED_KINDS = {"phase", "release", "outcome", "link", "armed", "flight_mode", "gripper", "gates", "position_quality",
                   "setpoint_stall"}


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _die_with_parent() -> None:
    """preexec_fn: the child gets SIGTERM when the server dies, even by kill -9 (Linux)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class SimChild:
    """`python -m vehicle.sim` on a free 127.0.0.1 UDP port, hovering, events to a file; with
    `camera`, carrying its RGB-D camera (`camera_port` from its `camera` event)."""

    def __init__(self, data_dir: Path, port: int = 0, start: str = "hover", camera: bool = False):
        self.port = port or _free_udp_port()
        self.events_path = Path(data_dir) / "sim-events.jsonl"
        self.start_mode = start
        self.camera = camera
        self.proc: subprocess.Popen | None = None

    @property
    def camera_port(self) -> int | None:
        ev = next((e for e in self.events() if e.get("event") == "camera"), None)
        return None if ev is None else int(ev["port"])

    def start(self, timeout_s: float = 15.0) -> "SimChild":
        if self.camera:
            timeout_s += 25.0   # the camera's process imports open3d and builds its world first
        self.events_path.parent.mkdir(parents=True, exist_ok=True)
        self.events_path.write_text("")
        root = Path(__file__).resolve().parents[1]
        env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        self.proc = subprocess.Popen([sys.executable, "-m", "vehicle.sim", "--port", str(self.port), "--start", self.start_mode,
                                      "--events", str(self.events_path)] + (["--camera"] if self.camera else []), cwd=root, env=env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=_die_with_parent)
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace")[-500:] if self.proc.stderr else ""
                raise RuntimeError(f"the simulated vehicle exited at start: {err}")
            if any(e.get("event") == "ready" for e in self.events()):
                return self
            time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"the simulated vehicle did not start within {timeout_s:.0f} s")

    def events(self) -> list[dict]:
        try:
            return [json.loads(x) for x in self.events_path.read_text().splitlines() if x.strip()]
        except (OSError, ValueError):
            return []

    @property
    def url(self) -> str:
        return f"udpin://127.0.0.1:{self.port}"

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


class VehicleManager:
    """The console's one vehicle link. Its executor's configuration comes from the vehicle profile
    (`serve --vehicle-profile`; the demo: sim.toml) through vehicle.profile.executor_config, with
    the URL, the timeout and `serve --abort-action` as overrides. Without a profile a real vehicle
    plans but does not fly (reserve: 409 naming the fix)."""

    def __init__(self, hub: EventHub, abort_action: str | None = None, is_simulated: bool = False, profile=None):
        from .vehicle_profile import LinkSupervisor
        self.hub = hub
        self.profile = profile
        self._abort_override = abort_action
        self.executor = None
        self._pending = None                 # the executor while it connects (heartbeat, pose source...)
        self.url: str | None = None
        self.holder_job_id: str | None = None
        self.is_simulated = is_simulated
        self._forward: asyncio.Task | None = None
        self._battery: dict[str, float] | None = None
        self._rate: dict[str, float] | None = None
        self._listeners: list[Callable[[dict], None]] = []
        self._lock = asyncio.Lock()
        self.last_error: str | None = None
        self.t_connected_s = -math.inf
        # boot-time parameters set on this autopilot since it last went silent (a restart): a second
        # connection finds them at their value already, but they are not in effect before a reboot
        self.boot_pending: set[str] = set()
        self._boot_url: str | None = None
        self._t_boot_ms: float | None = None
        self.autopilot_restarted = False
        self.supervisor = LinkSupervisor(self)
        self._plan_checker = None
        self.moves = None                   # server/moves.py's Moves: the pending / flying move, in status()
        self.poses = self._pose_buffer()   # the vehicle's own pose stream: where a camera frame was taken

    @property
    def connecting(self) -> bool:
        return self._pending is not None

    @property
    def busy(self) -> bool:
        """A connect, setup or disconnect holds the link now."""
        return self._lock.locked()

    def _pose_buffer(self):
        from vehicle import frames
        from vehicle.camera.pose_buffer import PoseBuffer
        f = self._profile().frame
        return PoseBuffer(T_world_home=frames.home_pose(f.home_world_m, f.home_yaw_deg))

    def _profile(self):
        from vehicle.profile import default_profile
        return self.profile if self.profile is not None else default_profile()

    def _config(self, url: str, timeout_s: float | None):
        from vehicle.profile import ProfileError, executor_config

        from .vehicle_profile import connection_overrides
        try:
            return executor_config(self._profile(), connection_overrides(url, timeout_s, self._abort_override))
        except ProfileError as e:
            raise InvalidInput(e.message, field="url") from None

    @property
    def abort_action(self) -> str:
        return self._abort_override or self._profile().abort.action

    # ------------------------------------------------------------------ connection
    async def connect(self, url: str, timeout_s: float | None = None, simulated: bool | None = None,
                      keep_trying: bool = False, supervised: bool = False) -> None:
        """Listen on `url` and bring the vehicle up (the profile's pose source and its parameters).
        The supervisor then keeps the link: it reconnects by itself when the autopilot comes back
        after a loss (`keep_trying`: also when this first attempt fails)."""
        from vehicle.executor import Executor
        from vehicle.safety import VehicleError

        if keep_trying:
            self.supervisor.want(url)
        async with self._lock:
            if self.holder_job_id is not None:
                raise VehicleBusy(f"job {self.holder_job_id} is flying: abort it or wait before reconnecting",
                                  holder_job_id=self.holder_job_id)
            if url != self._boot_url:   # another autopilot: nothing of the last one's boot applies
                self.boot_pending, self._boot_url = set(), url
            await self._disconnect()
            ex = Executor(self._config(url, timeout_s))
            self._pending, self.url = ex, url
            try:
                await ex.connect()
            except VehicleError as e:
                await ex.close()
                self.last_error = e.message
                raise NotConnected(e.message, field="url") from None
            except Exception as e:  # noqa: BLE001 - a malformed URL surfaces from MAVSDK as anything
                await ex.close()
                self.last_error = str(e)
                raise InvalidInput(f"cannot connect to {url!r}: {e}", field="url") from None
            finally:
                self._pending = None
            self.boot_pending |= set(ex.reboot_required)
            self._t_boot_ms, self.autopilot_restarted = None, False
            # a restart seen on this link (MAVSDK takes a restarted autopilot up again by itself, the
            # bring-up it needs is not redone): its boot clock goes back
            ex.link.watch_in_mavsdk_thread("LOCAL_POSITION_NED", self._on_boot_clock)
            # on MAVSDK's thread as it arrives: a capture waits for the pose after its frame
            ex.link.watch_in_mavsdk_thread("ODOMETRY", self.poses.on_odometry)
            self.executor, self.url, self.last_error = ex, url, None
            self.t_connected_s = time.monotonic()
            if simulated is not None:
                self.is_simulated = simulated
            self._forward = asyncio.create_task(self._forward_events(ex))
            self.hub.publish(VEHICLE, {"kind": "vehicle", "data": self.status()})
        if not supervised:
            self.supervisor.want(url)

    def _on_boot_clock(self, f: dict) -> None:
        """MAVSDK's thread: LOCAL_POSITION_NED's time_boot_ms, to see the autopilot restart."""
        t = f.get("time_boot_ms")
        if not isinstance(t, (int, float)):
            return
        if self._t_boot_ms is not None and t + 1000 < self._t_boot_ms:
            self.autopilot_restarted = True
        self._t_boot_ms = t

    async def drop_link(self, reason: str) -> None:
        """The supervisor's: the autopilot went silent while no job flies - drop the executor (its
        stream, pose source and MAVSDK) so a fresh one takes the link up again."""
        async with self._lock:
            if self.holder_job_id is not None or self.executor is None:
                return
            url = self.url
            await self._disconnect()
            self.url, self.last_error = url, reason
            self.boot_pending = set()   # silent: restarted (or gone); what it reads at boot is read again
            self.hub.publish(VEHICLE, {"kind": "vehicle", "data": self.status()})

    async def setup(self) -> dict[str, Any]:
        """POST /vehicle/setup: the profile's vehicle setup - the pose source's EKF2 parameters, set on
        a fresh connection (as `execute --setup-only`); those the autopilot reads at boot are listed."""
        from .vehicle_profile import setup_message
        if self.url is None:
            raise NotConnected("no vehicle to set up: start the console with --vehicle URL or POST /api/v1/vehicle/connect")
        prof = self._profile()
        await self.connect(self.url)
        ex = self.executor
        src = ex.pose_source
        params = sorted(src.ekf2_params) if src is not None and prof.pose_source.set_ekf2_params else []
        boot = sorted(src.boot_params) if src is not None and prof.pose_source.set_ekf2_params else []
        need = sorted(self.boot_pending)
        return {"profile": prof.name, "pose_source": prof.pose_source.name, "params_set": params, "boot_params": boot,
                "reboot_required": need, "message": setup_message(need)}

    async def disconnect(self) -> None:
        if self.holder_job_id is None:
            await self.supervisor.stop()   # the operator's disconnect: no reconnecting by itself
        async with self._lock:
            if self.holder_job_id is not None:
                raise VehicleBusy(f"job {self.holder_job_id} is flying: abort it before disconnecting",
                                  holder_job_id=self.holder_job_id)
            await self._disconnect()
            self.hub.publish(VEHICLE, {"kind": "vehicle", "data": self.status()})

    async def _disconnect(self) -> None:
        if self._forward is not None:
            self._forward.cancel()
            await asyncio.gather(self._forward, return_exceptions=True)
            self._forward = None
        if self.executor is not None:
            await self.executor.close()
        self.executor, self.url = None, None

    async def close(self) -> None:
        await self.supervisor.stop()
        if self.executor is not None:
            self.executor.abort("console shutting down")
        await self._disconnect()

    # ------------------------------------------------------------------ telemetry
    def add_listener(self, fn: Callable[[dict], None]) -> None:
        self._listeners.append(fn)

    async def _forward_events(self, ex) -> None:
        try:
            async for ev in ex.events():
                d = ev.to_dict()
                if d["kind"] == "battery":
                    self._battery = {"voltage_v": d["voltage_v"], "remaining_percent": d["remaining_percent"]}
                elif d["kind"] == "setpoint_rate":
                    self._rate = {"rate_hz": d["rate_hz"], "max_gap_ms": d["max_gap_ms"]}
                self.hub.publish(VEHICLE, {"kind": d["kind"], "data": d})
                for fn in list(self._listeners):
                    try:
                        fn(d)
                    except Exception:  # noqa: BLE001 - a listener must not stop the telemetry
                        log.exception("vehicle event listener failed")
        except asyncio.CancelledError:
            raise

    @property
    def connected(self) -> bool:
        ex = self.executor or self._pending
        return ex is not None and ex._system is not None

    def gripper_world(self) -> np.ndarray | None:
        from vehicle import frames
        ex = self.executor
        if ex is None or ex.p_body_world is None or not ex._position_fresh():
            return None
        return frames.body_to_gripper(ex.p_body_world, ex.cfg.p_body_gripper)

    def plan_start_world(self) -> np.ndarray | None:
        """Where a new plan starts: the gripper where it is when the vehicle flies; on the ground (or
        unknown) the planner's default start - the executor adds the takeoff and the move to it, as
        `place` + `execute` do (a gripper below the floor is no start for a collision-free path)."""
        ex = self.executor
        if ex is None or ex.landed_state in (None, "ON_GROUND", "UNKNOWN", "LANDING"):
            return None
        pg = self.gripper_world()
        return None if pg is None or pg[2] < 0.1 else pg

    def status(self) -> dict[str, Any]:
        from .vehicle_profile import profile_status
        ex = self.executor or self._pending
        r = lambda a: None if a is None else [round(float(x), 4) for x in a]  # noqa: E731
        fresh = ex is not None and ex._position_fresh()
        age = None if ex is None or not math.isfinite(ex.t_position_s) else round(time.monotonic() - ex.t_position_s, 3)
        pg = self.gripper_world()
        return {"connected": self.connected, "url": self.url, "simulated": self.is_simulated,
                "link_ok": bool(ex is not None and ex.link_ok and fresh), "telemetry_age_s": age,
                "armed": None if ex is None else ex.armed, "flight_mode": None if ex is None else ex.flight_mode,
                "landed_state": None if ex is None else ex.landed_state,
                "p_body_world": r(ex.p_body_world) if ex is not None and fresh else None,
                "p_gripper_world": r(pg), "battery": self._battery, "setpoint": self._rate,
                "holder_job_id": self.holder_job_id, "abort_action": self.abort_action, "last_error": self.last_error,
                "ready": self.executor is not None and not self.connecting,
                "reconnects": self.supervisor.reconnects,
                "move": None if self.moves is None else self.moves.current,
                **profile_status(self.profile, ex, self.is_simulated, sorted(self.boot_pending))}

    # ------------------------------------------------------------------ flying
    def reserve(self, job_id: str) -> None:
        """Called under the engine's confirm lock: one job holds the vehicle at a time."""
        if self.holder_job_id is not None and self.holder_job_id != job_id:
            what = self.holder_job_id.replace("move-", "move ", 1) if self.holder_job_id.startswith("move-") \
                else f"job {self.holder_job_id}"
            raise VehicleBusy(f"the vehicle is flying {what}: wait for it or abort it first",
                              holder_job_id=self.holder_job_id)
        from .vehicle_profile import fly_refusal, position_refusal
        if self.executor is None or self.connecting:
            raise NotConnected("no vehicle is connected" + (" yet (it is connecting)" if self.connecting else "") +
                               ": connect one (POST /api/v1/vehicle/connect) or start the console with --demo / --vehicle URL")
        refusal = fly_refusal(self.profile, self.is_simulated)
        if refusal is not None:
            raise NoProfile(refusal)
        refusal = position_refusal(self._profile(), self.executor)
        if refusal is not None:
            raise PositionQualityRefused(refusal)
        if not self.executor._position_fresh():
            raise NotConnected("the vehicle's telemetry is stale (no position for more than "
                               f"{self.executor.cfg.stale_telemetry_s:.1f} s): check the link before flying")
        self.holder_job_id = job_id
        self.hub.publish(VEHICLE, {"kind": "vehicle", "data": self.status()})

    def release_hold(self, job_id: str) -> None:
        if self.holder_job_id == job_id:
            self.holder_job_id = None
            self.hub.publish(VEHICLE, {"kind": "vehicle", "data": self.status()})

    def check_plan(self, trajectory) -> None:
        """The profile's fence + speed before anything is reserved, connected or not (raises
        vehicle.safety.VehicleError)."""
        ex = self.executor
        if ex is None:
            if self._plan_checker is None:
                from vehicle.executor import Executor
                self._plan_checker = Executor(self._config(self.url or "udpin://0.0.0.0:14540", None))  # no I/O
            ex = self._plan_checker
        ex.check_plan(trajectory)

    async def execute(self, trajectory):
        return await self.executor.execute(trajectory)

    async def load_next_object(self) -> None:
        """The simulated vehicle only: DO_GRIPPER grab after a placement - its next object is in the
        gripper (as a person loads a real one), so a second placement can follow."""
        from vehicle import px4
        ex = self.executor
        if not self.is_simulated or ex is None or ex.link is None or self.holder_job_id is not None:
            return
        try:
            await ex.link.command_long(px4.MAV_CMD_DO_GRIPPER, (ex.cfg.gripper_instance, px4.GRIPPER_ACTION_GRAB),
                                       timeout_s=2.0)
        except Exception as e:  # noqa: BLE001 - the next flight then releases nothing new; said in the log
            log.warning("the simulated vehicle did not take the next object: %s", e)

    def abort(self, reason: str) -> bool:
        if self.executor is None or self.holder_job_id is None:
            return False
        self.executor.abort(reason)
        return True
