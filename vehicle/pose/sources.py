"""Built-in pose sources: sitl-truth (PX4 SITL ground truth as motion capture) and udp-pose."""
from __future__ import annotations

import asyncio
import json
import math
import socket
import time

import numpy as np

from ..mavsdk_sync import sync_system
from ..px4 import MAV_CMD_REQUEST_MESSAGE, MAV_FRAME_LOCAL_NED, MSG_ID
from .base import PoseSource, PoseSourceError, cov21, euler_to_quat, geodetic_to_ned, quat_to_euler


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
        self._mocap = Mocap(sync_system(system))  # synchronous: forward() runs on MAVSDK's callback thread

    def forward_odometry(self, link, p_ned, rpy, v_ned, sigma_v_m_s: float) -> None:
        """Position + attitude + velocity as one ODOMETRY message through the raw link: pose and
        velocity both in local NED (frame_id = child_frame_id = MAV_FRAME_LOCAL_NED), estimator type
        VISION. Why not MAVSDK's Mocap.set_odometry: it can only say MOCAP_NED or LOCAL_FRD, and PX4
        routes estimator type MOCAP to vehicle_mocap_odometry, which EKF2 never reads. With the
        velocity fused (EKF2_EV_CTRL bit 2) EKF2's velocity follows the truth instead of the noisy
        IMU integral, which is what PX4's velocity loop acts on: without it SIH hovers 10-30 cm off."""
        vp, va, vv = self.sigma_m ** 2, self.sigma_rad ** 2, sigma_v_m_s ** 2
        q, pc, vc = euler_to_quat(rpy), cov21((vp, vp, vp, va, va, va)), cov21((vv, vv, vv, 0.0, 0.0, 0.0))
        fields = {"time_usec": 0, "frame_id": MAV_FRAME_LOCAL_NED, "child_frame_id": MAV_FRAME_LOCAL_NED,
                  "x": float(p_ned[0]), "y": float(p_ned[1]), "z": float(p_ned[2]), "q": q,
                  "vx": float(v_ned[0]), "vy": float(v_ned[1]), "vz": float(v_ned[2]),
                  "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": 0.0,
                  "pose_covariance": pc, "velocity_covariance": vc, "reset_counter": 0,
                  "estimator_type": 2, "quality": 100}
        self._send(lambda: link.send_now("ODOMETRY", fields))

    def _send(self, send) -> None:
        try:
            send()
        except Exception:  # noqa: BLE001 - a dropped pose is reported in stats, the next one follows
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
        est = VisionPositionEstimate(t_usec, PositionBody(*(float(x) for x in p_ned)),
                                     AngleBody(*(float(x) for x in rpy)), Covariance(cov21((vp, vp, vp, va, va, va))), 0)
        self._send(lambda: self._mocap.set_vision_position_estimate(est))

    def stats(self) -> dict:
        rate = (self.sent - 1) / (self.t_last_s - self.t_first_s) if self.sent > 1 and self.t_last_s > self.t_first_s else 0.0
        return {"source": self.name, "poses_sent": self.sent, "rate_hz": round(rate, 1), "errors": self.errors,
                "sigma_m": self.sigma_m}

    async def stop(self) -> None:
        m, self._mocap = self._mocap, None
        if m is not None:
            m.destroy()


# PX4 multicopter gains for SIH with a mocap-grade estimate (see SitlTruth); stock in brackets
SIH_PRECISION_TUNING: dict[str, float] = {
    "MPC_XY_P": 2.5, "MPC_XY_VEL_P_ACC": 6.0, "MPC_XY_VEL_I_ACC": 4.0, "MPC_XY_VEL_D_ACC": 0.2,  # [0.95, 1.8, 0.4, 0.2]
    "MC_ROLL_P": 9.0, "MC_PITCH_P": 9.0, "MC_ROLLRATE_P": 0.2, "MC_PITCHRATE_P": 0.2,          # [4 (SIH), 0.15]
    "MPC_Z_P": 2.0, "MPC_Z_VEL_P_ACC": 6.0,                                                    # [1.0, 4.0]
}


def _untruncate(v: float) -> float:
    """PX4 fills HIL_STATE_QUATERNION's integer fields by truncation toward zero: half a unit back
    (the stored value is biased by -0.5 unit on average: 5.6 mm north / 3.8 mm east in lat/lon)."""
    return v + 0.5 if v > 0 else v - 0.5 if v < 0 else v


class SitlTruth(_MocapForwarder):
    """PX4 SITL's ground truth (HIL_STATE_QUATERNION, asked for at rate_hz) + white noise of sigma_m /
    sigma_rad, forwarded as motion capture. The frame is local NED about SIH's origin
    (SIH_LOC_LAT0/LON0/H0), where the vehicle starts: home = the lab frame.

    HIL_STATE_QUATERNION carries lat/lon in 1e-7 deg (1.1 cm north, 0.75 cm east at SIH's latitude)
    and altitude in mm, truncated: half a unit is added back (else the fix is biased 5.6 mm south /
    3.8 mm west); the remaining quantisation (~3 mm rms) adds to the noise; the EKF smooths both."""

    name = "sitl-truth"

    def __init__(self, sigma_m: float = 0.002, sigma_rad: float = 0.005, rate_hz: float = 100.0, seed: int | None = None,
                 velocity: bool = True, sigma_v_m_s: float = 0.01, ev_delay_ms: float | None = None):
        super().__init__(sigma_m, sigma_rad)
        self.velocity, self.sigma_v_m_s = velocity, sigma_v_m_s
        # the velocity noise told to EKF2 is twice what is added (plus HIL's 1 cm/s quantisation): declared
        # exactly, the innovation test ratio sits at PX4's pre-arm limit (COM_ARM_EKF_VEL 0.5) so often that
        # arming is a coin toss (seen: "not ready to arm after 10 s")
        self.sigma_v_declared = max(2.0 * sigma_v_m_s, 0.02)
        # SIH's IMU is noisy when armed, per axis (accelerometer x/y/z ~0.4/1.3-1.7/1.0 m/s^2, gyro
        # 0.22/0.07/0.02 rad/s measured in the air; on the ground 0.07 / 0.007): EKF2's defaults
        # (0.35 / 0.015) trust it too much and its tilt drifts 1-3 degrees off the truth, which PX4's
        # position loop then flies as a 0.2-0.4 m/s^2 push. The output predictor integrates that IMU
        # between fusions and is pulled back to the fused state with time constants TAU: at 0.1 s the
        # published east velocity was 0.029 m/s rms off the truth (north 0.009) and PX4's velocity loop
        # turned it into roll jitter (2.2 deg rms) that swings the gripper 0.35 m below; at 0.03 / 0.05 s
        # 0.021 m/s and 1.5-1.9 deg (0.015 s: quieter still, but releases 2.6-3.3 cm off in 2 of 3)
        self.ekf2_params = {**self.ekf2_params, "EKF2_ACC_NOISE": 1.5, "EKF2_GYR_NOISE": 0.1,
                            "EKF2_TAU_VEL": 0.03, "EKF2_TAU_POS": 0.05}
        if velocity:
            self.ekf2_params.update({"EKF2_EV_CTRL": 15, "EKF2_EVV_NOISE": self.sigma_v_declared})  # + velocity
        # SIH's position/attitude tuning is a GPS vehicle's: with a mocap-grade estimate the loops can be
        # stiffer, and they must be - the residual tilt error of EKF2 on SIH's IMU (0.5-0.9 deg in roll)
        # is a 0.1-0.25 m/s^2 push that the stock gains let wander +-10-15 cm (measured: hold rms 12-14 cm
        # stock, 1.5-2.5 cm with these). The velocity D term back at stock (0.2; 0.4 amplified the same
        # east-velocity noise). z stiffer: with stock MPC_Z_P / MPC_Z_VEL_P_ACC the vehicle trailed the
        # 0.25 m/s descent by 4-5 cm, sagged 3-4 cm below the release point when it stopped and took
        # 2.3-3.3 s to come back within 1 cm (the release gate waited 2-4 s); with these ~1 s
        # (measured per change in 3-flight batches of scripts/bench_px4.py, docs/vehicle.md)
        self.ekf2_params.update(SIH_PRECISION_TUNING)
        # EKF2 fuses at a delayed-time horizon EKF2_DELAY_MAX behind now (200 ms stock; measured 150 ms on
        # SIH) and its output predictor integrates the IMU across it: with SIH's IMU that put the published
        # velocity 0.05 m/s and the position 1.5 cm (max 4 cm) off the fused vision. The vision here is
        # stamped on arrival (EKF2_EV_DELAY 10 ms): a 30 ms horizon covers it. EKF2_ASP_DELAY (airspeed,
        # unused) first: PX4 raises EKF2_DELAY_MAX to the largest sensor delay on every parameter change.
        self.boot_params = {"EKF2_ASP_DELAY": 0.0, "EKF2_DELAY_MAX": 30.0}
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
        self._link = link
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
        for attempt in range(4):
            if attempt == 2 and self.origin is not None:
                # no origin: PX4 booted with GPS off (the lab configuration after the setup's reboot).
                # Without one it has no global position and refuses to arm ("global position
                # estimate", "system" health); a lab sets the EKF origin by hand - here SIH's
                await link.send("SET_GPS_GLOBAL_ORIGIN", {
                    "target_system": link.target_system, "latitude": int(round(self.origin[0] * 1e7)),
                    "longitude": int(round(self.origin[1] * 1e7)), "altitude": int(round(self.origin[2] * 1e3)),
                    "time_usec": 0})
                await asyncio.sleep(0.3)
            try:
                await link.command_long(MAV_CMD_REQUEST_MESSAGE, (MSG_ID["GPS_GLOBAL_ORIGIN"],), timeout_s=1.0)
            except Exception:  # noqa: BLE001 - no origin yet
                pass
            for _ in range(10):
                if got:
                    return got[-1]
                await asyncio.sleep(0.05)
        return 0.0

    def _on_truth(self, f: dict) -> None:
        lat0, lon0, h0 = self.origin
        ned = np.array(geodetic_to_ned(_untruncate(f["lat"]) * 1e-7, _untruncate(f["lon"]) * 1e-7,
                                       _untruncate(f["alt"]) * 1e-3, lat0, lon0, h0))
        rpy = quat_to_euler(f["attitude_quaternion"])
        self.truth_ned, self.truth_rpy, self.t_truth_s = ned, rpy, f["_t_rx_s"]
        p = ned + self._rng.normal(0.0, self.sigma_m, 3) + (0.0, 0.0, self.z_shift)
        a = np.asarray(rpy) + self._rng.normal(0.0, self.sigma_rad, 3)
        if not self.velocity:
            self.forward(p, a)
            return
        v_ned = np.array([_untruncate(f[k]) for k in ("vx", "vy", "vz")], float) * 0.01 + \
            self._rng.normal(0.0, self.sigma_v_m_s, 3)
        self.forward_odometry(self._link, p, a, v_ned, self.sigma_v_declared)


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
