"""The pose-source interface."""
from __future__ import annotations

import math

from pipeline.errors import AermaniError

# EKF2 for external vision as the only position/height/yaw reference (PX4 main, 2025):
#   EKF2_EV_CTRL 11   fuse vision horizontal position (1) + vertical position (2) + yaw (8)
#   EKF2_GPS_CTRL 0   no GPS fusion (it would fight the lab frame; indoors there is none)
#   EKF2_HGT_REF 3    height reference = vision
#   EKF2_BARO_CTRL 0  no barometer fusion (drifts by decimetres; vision gives height)
#   EKF2_EV_NOISE_MD 0  take the measurement noise from the message's covariance
#   EKF2_EVP_NOISE / EKF2_EVA_NOISE  floor for that noise (m, rad)
#   EKF2_EV_DELAY     latency of the vision data relative to the IMU (ms)
#   EKF2_MAG_TYPE 5   no magnetometer heading (vision yaw instead)
EKF2_VISION_PARAMS: dict[str, int | float] = {
    "EKF2_EV_CTRL": 11, "EKF2_GPS_CTRL": 0, "EKF2_HGT_REF": 3, "EKF2_BARO_CTRL": 0,
    "EKF2_EV_NOISE_MD": 0, "EKF2_EVP_NOISE": 0.01, "EKF2_EVA_NOISE": 0.05, "EKF2_EV_DELAY": 10.0,
    "EKF2_MAG_TYPE": 5, "EKF2_RNG_CTRL": 0,  # range-finder height would fight the vision height
}


class PoseSourceError(AermaniError):
    """The pose source cannot run (no data, wrong vehicle, bad options); the message says what to do."""


class PoseSource:
    """Feeds the vehicle's estimator from an external positioning system.

    start(system, link) begins forwarding (MAVSDK system + vehicle.link.MavLink); stop() ends it.
    `ekf2_params` are set on the vehicle before the flight (with the vehicle tuning the source's
    precision allows), `boot_params` too but they need a reboot; `stats()` is diagnostics for the report.
    """

    name = "base"
    feeds_vehicle = True
    ekf2_params: dict[str, int | float] = EKF2_VISION_PARAMS
    # parameters the autopilot reads only at boot (set in this order, saved on the vehicle; they take
    # effect at its next boot - the executor reports which ones still need it)
    boot_params: dict[str, int | float] = {}

    async def prepare(self, system, link) -> None:
        """Read what the source needs from the vehicle before its EKF2 parameters change."""

    async def start(self, system, link) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    async def stop(self) -> None:
        pass

    def stats(self) -> dict:
        return {"source": self.name}


class VehicleEstimate(PoseSource):
    """The autopilot's own estimate: nothing to send, no parameters to change."""

    name = "vehicle"
    feeds_vehicle = False
    ekf2_params: dict[str, int | float] = {}

    async def start(self, system, link) -> None:
        pass


EARTH_RADIUS_M = 6371000.0  # PX4's map projection radius (its ground truth local frame uses it)


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float,
                    lat0_deg: float, lon0_deg: float, alt0_m: float) -> tuple[float, float, float]:
    """Local NED of a geodetic point about an origin; azimuthal equidistant like PX4's MapProjection
    (identical to micrometres over a lab's few metres)."""
    la, la0 = math.radians(lat_deg), math.radians(lat0_deg)
    dlon = math.radians(lon_deg - lon0_deg)
    cos_c = math.sin(la0) * math.sin(la) + math.cos(la0) * math.cos(la) * math.cos(dlon)
    cos_c = min(max(cos_c, -1.0), 1.0)
    c = math.acos(cos_c)
    k = 1.0 if c == 0.0 else c / math.sin(c)
    n = k * (math.cos(la0) * math.sin(la) - math.sin(la0) * math.cos(la) * math.cos(dlon)) * EARTH_RADIUS_M
    e = k * math.cos(la) * math.sin(dlon) * EARTH_RADIUS_M
    return n, e, -(alt_m - alt0_m)


def quat_to_euler(q) -> tuple[float, float, float]:
    """(w, x, y, z) -> roll, pitch, yaw (rad), aerospace ZYX."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_quat(rpy) -> list[float]:
    """roll, pitch, yaw (rad), aerospace ZYX -> (w, x, y, z); the inverse of quat_to_euler."""
    r, p, y = (float(v) / 2 for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def cov21(diag6) -> list[float]:
    """A MAVLink 6x6 covariance's upper triangle, row-major (21 entries), with this diagonal."""
    out = [0.0] * 21
    for i, v in zip((0, 6, 11, 15, 18, 20), diag6):
        out[i] = float(v)
    return out
