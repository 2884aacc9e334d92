"""A simulated PX4 quadrotor speaking real MAVLink 2 over UDP (pymavlink for the wire).

It sends from its own socket to the ground station's port (like PX4 SITL sends to 14540), so
MAVSDK connects with `udpin://...:PORT` exactly as to PX4. What it emulates of PX4:
heartbeat with PX4 custom modes, AUTOPILOT_VERSION / HOME_POSITION on request, COMMAND_ACKs,
arming, NAV_TAKEOFF / NAV_LAND, DO_SET_MODE with PX4's offboard rule (refused unless setpoints
already stream; falls back to Hold when they stop for 1 s), DO_GRIPPER, LOCAL_POSITION_NED,
ATTITUDE, GLOBAL_POSITION_INT, SYS_STATUS (health, pre-arm), EXTENDED_SYS_STATE, BATTERY_STATUS,
ODOMETRY with the estimate's covariance, POSITION_TARGET_LOCAL_NED (the setpoint it tracks).
Like stock PX4 SITL (measured, ../shared/tools/px4-sitl): DO_GRIPPER is acked IN_PROGRESS at once
and ACCEPTED ~1.07 s later; in offboard on the ground the thrust ramps for MPC_TKO_RAMP_T (3 s)
before it lifts off; optionally the reported estimate wanders like a GPS vehicle's (--estimate-noise).
Events (ready, armed, mode, offboard_lost, released + rest position) go out as JSON lines.
With a world (vehicle/sim/camera.py: --camera) the released object stays in it as a mesh and the
vehicle carries an RGB-D camera rendering that world from its true pose.
"""
from __future__ import annotations

import json
import math
import os
import select
import socket
import sys
import time
from typing import Callable

os.environ.setdefault("MAVLINK20", "1")
import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from .. import frames, px4  # noqa: E402
from ..px4 import COM_OF_LOSS_T_S, HOLD, LAND, MAIN_OFFBOARD, MODE_NAMES, OFFBOARD, TAKEOFF  # noqa: E402
from .config import SimConfig  # noqa: E402
from .dynamics import Multirotor  # noqa: E402
from .outcome import GroundModel, drop  # noqa: E402
from .telemetry import HOME_ALT_M, SimTelemetry  # noqa: E402

OFFBOARD_STREAM_FRESH_S = 0.5  # setpoints this recent count as "streaming" for the mode switch


def _i(x: float) -> int:
    """MAVLink float param -> int; MAVSDK sends NaN for unused params."""
    return int(x) if math.isfinite(x) else 0


class SimVehicle(SimTelemetry):
    def __init__(self, cfg: SimConfig, ground: GroundModel | None = None,
                 on_event: Callable[[dict], None] | None = None, world=None, camera=None):
        self.cfg = cfg
        self.world = world   # a camera.SimWorld: what the camera sees, and where released objects stay
        self.camera = camera  # a camera.CameraProcess (or None): gets the true pose and the released objects
        if ground is None and world is not None:
            ground = world.ground_model()
        self.ground = ground or GroundModel(floor_z_world=0.0)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((cfg.host, 0))
        self.sock.setblocking(False)
        self.gcs_addr = (cfg.host, cfg.port)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.body = Multirotor(cfg.params, ground_down_m=0.0)
        self.t0 = time.monotonic()
        self.armed = False
        self.mode = HOLD
        self.hold_p_ned = np.zeros(3)
        self.sp_p_ned = np.zeros(3)
        self.sp_v_ned = np.zeros(3)
        self.sp_a_ned = np.zeros(3)  # acceleration feed-forward (PX4 adds it to its velocity loop's output)
        self._saw_accel = False
        self.last_sp_t = -math.inf
        self.sp_times: list[float] = []
        self.takeoff_target_down = -2.5
        self.released = False
        self.n_placed = 0              # objects released so far (each stays in the camera's world)
        self.sp_yaw = 0.0
        self.vision_count = 0
        self.gripper_due: tuple | None = None   # (t, instance, sysid, compid) of the pending final ack
        self.t_ramp_start: float | None = None
        self.est_err_ned = np.zeros(3)
        self._rng = np.random.default_rng(0)
        self._events_file = open(cfg.events_path, "a", buffering=1) if cfg.events_path else None
        self._on_event = on_event
        if cfg.start == "hover":
            self.body.place([0.0, 0.0, -cfg.hover_alt_m], on_ground=False)
            self.armed = True
        self.hold_p_ned = self.body.s.p_ned.copy()
        self.t_state_s = self.now()   # the time of the physics state (what ODOMETRY is stamped with)
        self._truth = self._snapshot()
        self.running = True

    # ---------------------------------------------------------------- helpers
    def now(self) -> float:
        return time.monotonic() - self.t0

    def emit(self, event: str, **kw) -> None:
        d = {"event": event, "t_s": round(self.now(), 4), **kw}
        if self._events_file:
            self._events_file.write(json.dumps(d) + "\n")
        if self._on_event:
            self._on_event(d)

    def send(self, msg) -> None:
        try:
            self.sock.sendto(msg.pack(self.mav), self.gcs_addr)
        except OSError:
            pass  # nobody listening yet (ICMP port unreachable): keep going like a real vehicle

    def ned_to_world(self, p_ned) -> np.ndarray:
        # the sim's own side of the frame convention (PX4 lives in NED; the scene in world ENU)
        return np.array([p_ned[1], p_ned[0], -p_ned[2]]) + np.asarray(self.cfg.home_world, float)

    def world_to_ned(self, v_world) -> np.ndarray:
        return np.array([v_world[1], v_world[0], -v_world[2]])

    def p_gripper_world(self) -> np.ndarray:
        return self.ned_to_world(self.body.s.p_ned) + np.asarray(self.cfg.p_body_gripper, float)

    def R_ned_frd(self) -> np.ndarray:
        return frames.R_ned_frd(*self.body.euler_rad())

    def _snapshot(self) -> tuple[float, np.ndarray]:
        """(t_s, true T_world_body) of the current physics state; body FLU, world ENU."""
        return self.t_state_s, frames.T_world_body_flu(self.ned_to_world(self.body.s.p_ned), self.R_ned_frd())

    def true_pose(self) -> tuple[float, np.ndarray]:
        """The camera's exposure: the latest physics state (set by the loop; read from the camera thread)."""
        return self._truth

    def set_mode(self, mode: tuple[int, int]) -> None:
        if mode != self.mode:
            self.mode = mode
            self.emit("mode", mode=MODE_NAMES.get(mode, f"{mode[0]}.{mode[1]}"))

    def hold_here(self) -> None:
        self.hold_p_ned = self.body.s.p_ned.copy()
        self.set_mode(HOLD)

    @property
    def landed(self) -> bool:
        return self.body.s.on_ground

    # ---------------------------------------------------------------- inbound
    def poll(self, timeout_s: float) -> None:
        r, _, _ = select.select([self.sock], [], [], max(timeout_s, 0.0))
        while r:
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, ConnectionRefusedError):
                break
            except OSError:
                break
            try:
                msgs = self.mav.parse_buffer(data) or []
            except mavlink.MAVError:
                msgs = []
            for m in msgs:
                try:
                    self.handle(m)
                except Exception as e:  # noqa: BLE001 - a bad message must not take the vehicle down
                    print(f"sim-vehicle: error handling {m.get_type()}: {e!r}", file=sys.stderr)
            r, _, _ = select.select([self.sock], [], [], 0)

    def handle(self, m) -> None:
        t = m.get_type()
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            self.on_setpoint(m)
        elif t == "COMMAND_LONG":
            self.on_command(m.command, [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7],
                            m.get_srcSystem(), m.get_srcComponent())
        elif t == "VISION_POSITION_ESTIMATE":  # external positioning (mocap / VIO): recorded, not fused
            self.vision_count += 1
            if self.vision_count == 1:
                self.emit("vision", p_ned=[round(float(v), 5) for v in (m.x, m.y, m.z)])
        elif t == "COMMAND_INT":
            self.on_command(m.command, [m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z],
                            m.get_srcSystem(), m.get_srcComponent())

    def on_setpoint(self, m) -> None:
        if m.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            return
        mask = m.type_mask
        if not mask & 0b111:
            self.sp_p_ned = np.array([m.x, m.y, m.z])
        if not mask & (1 << 10):
            self.sp_yaw = float(m.yaw)
        self.sp_v_ned = np.zeros(3) if mask & 0b111000 else np.array([m.vx, m.vy, m.vz])
        has_accel = not mask & 0b111000000
        self.sp_a_ned = np.array([m.afx, m.afy, m.afz]) if has_accel else np.zeros(3)
        if has_accel and not self._saw_accel and np.linalg.norm(self.sp_a_ned) > 1e-3:
            self._saw_accel = True  # once: tests check the feed-forward arrived
            self.emit("accel_ff", a_ned=[round(float(x), 4) for x in self.sp_a_ned])
        now = self.now()
        self.last_sp_t = now
        self.sp_times.append(now)

    def ack(self, command: int, result: int, sysid: int, compid: int) -> None:
        self.send(self.mav.command_ack_encode(command, result, 0, 0, sysid, compid))

    def on_command(self, cmd: int, p: list[float], sysid: int, compid: int) -> None:
        if cmd in self.cfg.ignore_commands:
            return
        p = [x if math.isfinite(x) else math.nan for x in p]
        ok, denied, unsupported = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED,
                                   mavlink.MAV_RESULT_UNSUPPORTED)
        res = ok
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            msg_id = _i(p[0])
            if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self.ack(cmd, ok, sysid, compid)
                self.send_autopilot_version()
                return
            if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
                self.ack(cmd, ok, sysid, compid)
                self.send_home()
                return
            if msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
                self.ack(cmd, ok, sysid, compid)
                self.send_extended_sys_state()
                return
            res = unsupported
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.ack(cmd, ok, sysid, compid)
            self.send_autopilot_version()
            return
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            res = ok
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            res = self.cmd_arm(p[0] >= 0.5, force=_i(p[1]) == 21196)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            res = self.cmd_set_mode(_i(p[1]), _i(p[2]))
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                res = denied
            else:
                rel = 2.5 if not math.isfinite(p[6]) else p[6] - HOME_ALT_M
                self.takeoff_target_down = -max(rel, 1.0)
                self.set_mode(TAKEOFF)
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            self.set_mode(LAND)
        elif cmd == mavlink.MAV_CMD_DO_GRIPPER:
            if self.gripper_due is not None:
                res = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            else:  # like PX4's payload_deliverer: IN_PROGRESS now, the final ack when the servo is done
                self.gripper_due = (self.now() + self.cfg.gripper_delay_s, _i(p[0]), _i(p[1]), sysid, compid)
                res = mavlink.MAV_RESULT_IN_PROGRESS
        else:
            res = unsupported
        self.ack(cmd, res, sysid, compid)

    def cmd_arm(self, arm: bool, force: bool) -> int:
        if arm:
            if self.cfg.deny_arming and not force:
                self.send_statustext("Arming denied: pre-arm checks failed (simulated)", mavlink.MAV_SEVERITY_CRITICAL)
                return mavlink.MAV_RESULT_DENIED
            if not self.armed:
                self.armed = True
                self.hold_p_ned = self.body.s.p_ned.copy()
                self.emit("armed", armed=True)
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            return mavlink.MAV_RESULT_DENIED  # PX4 refuses to disarm in the air
        if self.armed:
            self.armed = False
            self.emit("armed", armed=False)
        return mavlink.MAV_RESULT_ACCEPTED

    def cmd_set_mode(self, main: int, sub: int) -> int:
        if main == MAIN_OFFBOARD:
            fresh = self.now() - self.last_sp_t < OFFBOARD_STREAM_FRESH_S
            if self.cfg.refuse_offboard or not fresh:
                why = "refused (simulated)" if self.cfg.refuse_offboard else "no setpoints streaming"
                self.send_statustext(f"Switching to Offboard is currently not available: {why}",
                                     mavlink.MAV_SEVERITY_CRITICAL)
                return mavlink.MAV_RESULT_DENIED
            self.set_mode(OFFBOARD)
            return mavlink.MAV_RESULT_ACCEPTED
        if (main, sub) == HOLD or main == px4.MAIN_POSCTL:
            self.hold_here()
            return mavlink.MAV_RESULT_ACCEPTED
        if (main, sub) == LAND:
            self.set_mode(LAND)
            return mavlink.MAV_RESULT_ACCEPTED
        if (main, sub) == TAKEOFF:
            if not self.armed:
                return mavlink.MAV_RESULT_DENIED
            self.set_mode(TAKEOFF)
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_UNSUPPORTED

    def cmd_gripper(self, instance: int, action: int) -> int:
        if action == mavlink.GRIPPER_ACTION_RELEASE:
            p = self.p_gripper_world()
            rest = drop(self.ground, p)
            # the drop keeps the heading it was released at: world ENU yaw; held at PX4 yaw 0 (= 90 world)
            yaw_world = (90.0 - math.degrees(self.body.s.yaw_rad) + 180.0) % 360.0 - 180.0
            turn = (yaw_world - 90.0 + 180.0) % 360.0 - 180.0
            if not self.released:
                self.released = True
                self.n_placed += 1
                if self.world is not None:  # the drop stays in the world: seen by the next frame, landed on by the next drop
                    name = f"placed{self.n_placed}"
                    self.world.add_object(name, rest, self.cfg.held_object_size_m, yaw_deg=turn)
                    self.ground = self.world.ground_model()
                    if self.camera is not None:
                        self.camera.add_object(name, rest, self.cfg.held_object_size_m, yaw_deg=turn)
                self.emit("released", instance=instance, p_gripper_world=[round(float(x), 5) for x in p],
                          v_world=[round(float(x), 4) for x in self.ned_to_world(self.body.s.v_ned) - self.ned_to_world(np.zeros(3))],
                          rest_p_world=[round(float(x), 5) for x in rest], rest_yaw_world_deg=round(yaw_world, 3))
            self.send_statustext(f"Gripper {instance} released at {p[0]:.3f} {p[1]:.3f} {p[2]:.3f}")
        elif action == px4.GRIPPER_ACTION_GRAB and self.released:
            self.released = False   # the next object is in the gripper (loaded by hand): a second placement can follow
            self.emit("grabbed", instance=instance)
        return mavlink.MAV_RESULT_ACCEPTED

    def finish_gripper(self) -> None:
        if self.gripper_due is None or self.now() < self.gripper_due[0]:
            return
        _, instance, action, sysid, compid = self.gripper_due
        self.gripper_due = None
        if self.cfg.gripper_result == "denied":
            self.ack(mavlink.MAV_CMD_DO_GRIPPER, mavlink.MAV_RESULT_DENIED, sysid, compid)
            return
        self.ack(mavlink.MAV_CMD_DO_GRIPPER, self.cmd_gripper(instance, action), sysid, compid)

    # ---------------------------------------------------------------- outbound
    def target(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.body.s
        if self.mode[0] == MAIN_OFFBOARD:
            if self.now() - self.last_sp_t > COM_OF_LOSS_T_S:  # PX4's offboard-loss failsafe -> Hold
                self.hold_here()
                self.send_statustext("Offboard signal lost, switching to Hold", mavlink.MAV_SEVERITY_WARNING)
                self.emit("offboard_lost")
                return self.hold_p_ned, np.zeros(3)
            # the setpoints are in the estimate's frame: the controller tracks the estimate
            return self.sp_p_ned - self.est_err_ned, self.sp_v_ned
        if self.mode == TAKEOFF:
            p = self.hold_p_ned.copy()
            p[2] = max(self.takeoff_target_down, s.p_ned[2] - 1.0)  # climb at ~1 m/s
            if abs(s.p_ned[2] - self.takeoff_target_down) < 0.1:
                self.hold_p_ned = np.array([self.hold_p_ned[0], self.hold_p_ned[1], self.takeoff_target_down])
                self.set_mode(HOLD)
            return p, np.zeros(3)
        if self.mode == LAND:
            p = s.p_ned.copy()
            p[2] += 0.7
            if self.landed and self.armed:
                self.armed = False
                self.emit("armed", armed=False)
                self.hold_here()
            return p, np.array([0.0, 0.0, 0.7])
        return self.hold_p_ned, np.zeros(3)

    def ramping(self, p_sp) -> bool:
        """PX4's takeoff in offboard: on the ground with a setpoint above it, thrust ramps up over
        MPC_TKO_RAMP_T and the vehicle leaves the ground near the end of it (measured ~2.8 s of 3)."""
        if not (self.armed and self.landed and self.mode[0] == MAIN_OFFBOARD and p_sp[2] < self.body.s.p_ned[2] - 0.2):
            self.t_ramp_start = None
            return False
        if self.t_ramp_start is None:
            self.t_ramp_start = self.now()
        return self.now() - self.t_ramp_start < 0.93 * self.cfg.takeoff_ramp_s

    def wind_ned(self) -> np.ndarray:
        w = np.asarray(self.cfg.wind_world, float)
        if self.p_gripper_world()[2] < self.cfg.gust_below_z_world and self.mode[0] == MAIN_OFFBOARD:
            w = w + np.asarray(self.cfg.gust_world, float)
        return self.world_to_ned(w)

    def run(self, duration_s: float = math.inf) -> None:
        dt = 1.0 / self.cfg.physics_rate_hz
        periods = {"hb": 0.5, "sys": 0.5, "ext": 0.5, "state": 1.0 / self.cfg.position_rate_hz,
                   "global": 0.1, "gps": 1.0, "home": 2.0}
        due = {k: 0.0 for k in periods}
        t_phys = self.now()
        self.emit("ready", port=self.cfg.port, start=self.cfg.start)
        try:
            while self.running and self.now() < duration_s:
                now = self.now()
                steps = 0
                while t_phys + dt <= now and steps < 50:  # fixed-step physics, catching up on wall time
                    p_sp, v_sp = self.target()
                    a_ff = self.sp_a_ned if self.mode[0] == MAIN_OFFBOARD else np.zeros(3)
                    ramp = self.ramping(p_sp)
                    if ramp:
                        p_sp, v_sp, a_ff = self.body.s.p_ned.copy(), np.zeros(3), np.zeros(3)
                    yaw_sp = self.sp_yaw if self.mode[0] == MAIN_OFFBOARD and not ramp else None
                    self.body.step(dt, p_sp, v_sp, self.armed, self.wind_ned(), a_ff_ned=a_ff, yaw_sp_rad=yaw_sp)
                    self.step_estimate(dt)
                    t_phys += dt
                    steps += 1
                if t_phys + dt <= now:  # fell far behind (machine stalled): drop the backlog
                    t_phys = now
                if steps:
                    self.t_state_s = t_phys
                    self._truth = self._snapshot()
                    if self.camera is not None:
                        self.camera.publish_pose(*self._truth)
                self.finish_gripper()
                for k, per in periods.items():
                    if now >= due[k]:
                        due[k] = now + per
                        {"hb": self.send_heartbeat, "sys": self.send_sys_status, "ext": self.send_extended_sys_state,
                         "state": self.send_state, "global": self.send_global, "gps": self.send_gps_battery,
                         "home": self.send_home}[k]()
                self.poll(min(t_phys + dt, min(due.values())) - self.now())
        finally:
            self.emit("stopped", **self.setpoint_stats())

    def setpoint_stats(self) -> dict:
        t = np.asarray(self.sp_times)
        if len(t) < 2:
            return {"setpoints": int(len(t))}
        d = np.diff(t)
        return {"setpoints": int(len(t)), "rate_hz": round(float((len(t) - 1) / (t[-1] - t[0])), 2),
                "interval_p99_ms": round(float(np.percentile(d, 99) * 1000), 2),
                "max_gap_ms": round(float(d.max() * 1000), 2)}

    def close(self) -> None:
        self.running = False
        self.sock.close()
        if self._events_file:
            self._events_file.close()
