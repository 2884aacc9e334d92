"""Built-in pose sources: sitl-truth (PX4 SITL ground truth as motion capture) and udp-pose."""
from __future__ import annotations

import asyncio
import json
import math
import socket
import time

import numpy as np

from .base import PoseSource, PoseSourceError, VehicleEstimate, geodetic_to_ned, quat_to_euler
from .registry import register

register("vehicle")(VehicleEstimate)


class _MocapForwarder(PoseSource):
    """Shared part: send one pose (NED, rad) to PX4 as VISION_POSITION_ESTIMATE via MAVSDK Mocap."""

    def __init__(self, sigma_m: float, sigma_rad: float):
        self.sigma_m, self.sigma_rad = float(sigma_m), float(sigma_rad)
        self._mocap = None
        self.sent = 0
        self.errors = 0
        self.t_first_s: float | None = None
        self.t_last_s: float | None = None

    def _open(self, system) -> None:
        from mavsdk.plugins.mocap import Mocap
        self._mocap = Mocap(system._system)

    def forward_odometry(self, p_ned, rpy, v_body_frd, sigma_v_m_s: float, t_usec: int = 0) -> None:
        """Position + attitude + velocity (body FRD) as ODOMETRY (frame MOCAP_NED): EKF2 fuses the
        velocity too (EKF2_EV_CTRL bit 2), which steadies the position loop."""
        from mavsdk.plugins.mocap import (AngularVelocityBody, Covariance, Odometry, PositionBody, Quaternion,
                                          SpeedBody)
        if self._mocap is None:
            return
        r, pch, y = (float(x) for x in rpy)
        cr, sr, cp, sp, cy, sy = math.cos(r / 2), math.sin(r / 2), math.cos(pch / 2), math.sin(pch / 2), math.cos(y / 2), math.sin(y / 2)
        q = Quaternion(cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                       cr * cp * sy - sr * sp * cy)
        vp, va, vv = self.sigma_m ** 2, self.sigma_rad ** 2, sigma_v_m_s ** 2
        pc, vc = [0.0] * 21, [0.0] * 21
        for i, v in zip((0, 6, 11, 15, 18, 20), (vp, vp, vp, va, va, va)):
            pc[i] = v
        for i, v in zip((0, 6, 11, 15, 18, 20), (vv, vv, vv, math.nan, math.nan, math.nan)):
            vc[i] = v
        od = Odometry(t_usec, Odometry.MavFrame.MOCAP_NED, PositionBody(*(float(x) for x in p_ned)), q,
                      SpeedBody(*(float(x) for x in v_body_frd)), AngularVelocityBody(math.nan, math.nan, math.nan),
                      Covariance(pc), Covariance(vc), 0, Odometry.MavEstimatorType.MOCAP, 100)
        try:
            self._mocap.set_odometry(od)
        except Exception:  # noqa: BLE001
            self.errors += 1
            return
        now = time.monotonic()
        self.t_first_s = self.t_first_s or now
        self.t_last_s = now
        self.sent += 1

    def forward(self, p_ned, rpy, t_usec: int = 0) -> None:
        from mavsdk.plugins.mocap import AngleBody, Covariance, PositionBody, VisionPositionEstimate
        if self._mocap is None:
            return
        vp, va = self.sigma_m ** 2, self.sigma_rad ** 2
        # upper triangle of the 6x6 pose covariance, row-major: diagonal at 0, 6, 11, 15, 18, 20
        cov = [0.0] * 21
        for i, v in zip((0, 6, 11, 15, 18, 20), (vp, vp, vp, va, va, va)):
            cov[i] = v
        est = VisionPositionEstimate(t_usec, PositionBody(*(float(x) for x in p_ned)),
                                     AngleBody(*(float(x) for x in rpy)), Covariance(cov), 0)
        try:
            self._mocap.set_vision_position_estimate(est)
        except Exception:  # noqa: BLE001 - a dropped pose is reported in stats, the next one follows
            self.errors += 1
            return
        now = time.monotonic()
        self.t_first_s = self.t_first_s or now
        self.t_last_s = now
        self.sent += 1

    def stats(self) -> dict:
        rate = (self.sent - 1) / (self.t_last_s - self.t_first_s) if self.sent > 1 and self.t_last_s > self.t_first_s else 0.0
        return {"source": self.name, "poses_sent": self.sent, "rate_hz": round(rate, 1), "errors": self.errors,
                "sigma_m": self.sigma_m}

    async def stop(self) -> None:
        m, self._mocap = self._mocap, None
        if m is not None:
            m.destroy()


@register("sitl-truth")
class SitlTruth(_MocapForwarder):
    """PX4 SITL's ground truth (HIL_STATE_QUATERNION, asked for at rate_hz) + white noise of sigma_m /
    sigma_rad, forwarded as motion capture. The frame is local NED about SIH's origin
    (SIH_LOC_LAT0/LON0/H0), where the vehicle starts: home = the lab frame.

    HIL_STATE_QUATERNION carries lat/lon in 1e-7 deg (1.1 cm north, 0.75 cm east at SIH's latitude)
    and altitude in mm: that quantisation (~3 mm rms) adds to the noise; the EKF smooths both."""

    name = "sitl-truth"

    def __init__(self, sigma_m: float = 0.002, sigma_rad: float = 0.005, rate_hz: float = 50.0, seed: int | None = None,
                 velocity: bool = False, sigma_v_m_s: float = 0.02, ev_delay_ms: float | None = None):
        super().__init__(sigma_m, sigma_rad)
        self.velocity, self.sigma_v_m_s = velocity, sigma_v_m_s
        self.ekf2_params = dict(self.ekf2_params)
        if velocity:
            self.ekf2_params["EKF2_EV_CTRL"] = 15  # + velocity
        if ev_delay_ms is not None:
            self.ekf2_params["EKF2_EV_DELAY"] = float(ev_delay_ms)
        self.rate_hz = rate_hz
        self._rng = np.random.default_rng(seed)
        self.origin: tuple[float, float, float] | None = None
        self.truth_ned: np.ndarray | None = None   # latest ground truth, NED about the origin
        self.truth_rpy: tuple[float, float, float] | None = None
        self.t_truth_s = -math.inf
        self.z_shift = 0.0
        self.misalignment_m = None

    async def prepare(self, system, link) -> None:
        from mavsdk.asyncio.plugins.param import ParamAsync
        par = ParamAsync(system)
        try:
            self.origin = tuple([float(await asyncio.wait_for(par.get_param_float(n), 5.0))
                                 for n in ("SIH_LOC_LAT0", "SIH_LOC_LON0", "SIH_LOC_H0")])
        except Exception as e:  # noqa: BLE001 - ParamError / timeout: not a SIH vehicle
            raise PoseSourceError(f"sitl-truth needs PX4 SITL with SIH (reading SIH_LOC_LAT0 failed: {e}); on a real "
                                  "vehicle use a real pose source (motion capture / VIO, e.g. --pose-source udp-pose)") from None
        finally:
            par.destroy()
        self.z_shift = -await self._origin_altitude(link)

    async def start(self, system, link) -> None:
        if self.origin is None:
            await self.prepare(system, link)
        self._open(system)
        # forwarded from MAVSDK's own thread the moment the truth arrives: through the event loop a
        # loaded host adds tens of ms of latency, which EKF2 sees as a lagging, jumpy vision fix
        link.watch_in_mavsdk_thread("HIL_STATE_QUATERNION", self._on_truth)
        await link.set_message_interval("HIL_STATE_QUATERNION", self.rate_hz)
        t_end = time.monotonic() + 3.0
        while self.truth_ned is None:
            if time.monotonic() > t_end:
                raise PoseSourceError("sitl-truth: no HIL_STATE_QUATERNION from the vehicle in 3 s; on PX4 SITL start it "
                                      "with `px4-cmd WORKDIR mavlink stream -u 14580 -s HIL_STATE_QUATERNION -r 50`")
            await asyncio.sleep(0.02)

    def align(self, p_est_ned) -> bool:
        """True once the vehicle's estimate (local NED) is within 5 cm of the truth on every axis."""
        if self.truth_ned is None:
            return False
        self.misalignment_m = np.asarray(p_est_ned, float) - self.truth_ned
        return bool(np.all(np.abs(self.misalignment_m) < 0.05))

    async def _origin_altitude(self, link) -> float:
        """PX4 (main, 2025) with EKF2_HGT_REF = vision takes the vision height as an altitude above
        mean sea level, and its local z is measured from the EKF origin's altitude (set from GPS at
        boot, ~489 m here). Sending heights offset by that altitude from the first message on makes
        the EKF's local frame the lab frame (checked by align())."""
        got: list[float] = []
        link.watch("GPS_GLOBAL_ORIGIN", lambda f: got.append(f["altitude"] * 1e-3))
        for _ in range(3):
            try:
                await link.command_long(512, (49,), timeout_s=1.0)  # REQUEST_MESSAGE(GPS_GLOBAL_ORIGIN)
            except Exception:  # noqa: BLE001 - no origin (never had GPS): no offset
                pass
            for _ in range(10):
                if got:
                    return got[-1]
                await asyncio.sleep(0.05)
        return 0.0

    def _on_truth(self, f: dict) -> None:
        lat0, lon0, h0 = self.origin
        ned = np.array(geodetic_to_ned(f["lat"] * 1e-7, f["lon"] * 1e-7, f["alt"] * 1e-3, lat0, lon0, h0))
        rpy = quat_to_euler(f["attitude_quaternion"])
        self.truth_ned, self.truth_rpy, self.t_truth_s = ned, rpy, f["_t_rx_s"]
        p = ned + self._rng.normal(0.0, self.sigma_m, 3) + (0.0, 0.0, self.z_shift)
        a = np.asarray(rpy) + self._rng.normal(0.0, self.sigma_rad, 3)
        if not self.velocity:
            self.forward(p, a)
            return
        v_ned = np.array([f["vx"], f["vy"], f["vz"]], float) * 0.01 + self._rng.normal(0.0, self.sigma_v_m_s, 3)
        self.forward_odometry(p, a, _ned_to_body(v_ned, rpy), self.sigma_v_m_s)


def _ned_to_body(v_ned, rpy) -> np.ndarray:
    """Rotate a NED vector into body FRD (ZYX Euler)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    R_ned_body = np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                           [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                           [-sp, sr * cp, cr * cp]])
    return R_ned_body.T @ np.asarray(v_ned, float)


@register("udp-pose")
class UdpPose(_MocapForwarder):
    """A motion-capture / VIO bridge sends JSON datagrams to 127.0.0.1:port (default 14600):
    {"p_ned": [n, e, d], "rpy": [roll, pitch, yaw]} (metres / rad, the lab frame as local NED)
    and optionally "sigma_m". Each is forwarded to PX4 as it arrives; the bridge sets the rate."""

    name = "udp-pose"

    def __init__(self, port: int = 14600, host: str = "127.0.0.1", sigma_m: float = 0.002, sigma_rad: float = 0.005):
        super().__init__(sigma_m, sigma_rad)
        self.addr = (host, int(port))
        self._sock: socket.socket | None = None
        self.last_rx_s = -math.inf

    async def start(self, system, link) -> None:
        self._open(system)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(self.addr)
        self._sock.setblocking(False)
        asyncio.get_running_loop().add_reader(self._sock.fileno(), self._on_datagram)
        t_end = time.monotonic() + 3.0
        while self.sent == 0:
            if time.monotonic() > t_end:
                await self.stop()
                raise PoseSourceError(f"udp-pose: no pose on udp://{self.addr[0]}:{self.addr[1]} in 3 s; is the "
                                      "motion-capture / VIO bridge running and sending there?")
            await asyncio.sleep(0.02)

    def _on_datagram(self) -> None:
        while True:
            try:
                data = self._sock.recv(4096)
            except (BlockingIOError, OSError):
                return
            try:
                d = json.loads(data)
                p, rpy = [float(x) for x in d["p_ned"]], [float(x) for x in d.get("rpy", (0.0, 0.0, 0.0))]
                if "sigma_m" in d:
                    self.sigma_m = float(d["sigma_m"])
            except (ValueError, KeyError, TypeError):
                self.errors += 1
                continue
            self.last_rx_s = time.monotonic()
            self.forward(p, rpy)

    async def stop(self) -> None:
        if self._sock is not None:
            try:
                asyncio.get_running_loop().remove_reader(self._sock.fileno())
            except RuntimeError:
                pass
            self._sock.close()
            self._sock = None
        await super().stop()
