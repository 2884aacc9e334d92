"""What the simulated vehicle tells the ground station, as PX4 does: heartbeat with PX4 custom
modes, AUTOPILOT_VERSION, HOME_POSITION, EXTENDED_SYS_STATE, SYS_STATUS, its estimate (with noise
that wanders like a GPS vehicle's) as LOCAL_POSITION_NED / ATTITUDE / ODOMETRY, GLOBAL_POSITION_INT,
GPS and battery. A mixin of SimVehicle (vehicle_sim.py): it reads the vehicle's state and sends."""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from pipeline.pose_stream import matrix_to_quat

from .. import px4
from ..px4 import LAND, MAIN_OFFBOARD, TAKEOFF

HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0  # PX4 SITL's default home
_M_PER_DEG_LAT = 111_320.0


class SimTelemetry:
    def send_statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode()[:50]))

    def send_heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                            px4.custom_mode(self.mode), state))

    def send_autopilot_version(self) -> None:
        caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
        sw = (1 << 24) | (15 << 16) | (0 << 8) | 255  # "1.15.0 release"
        self.send(self.mav.autopilot_version_encode(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x11, 0x5131A,
                                                    [0] * 18))

    def send_home(self) -> None:
        self.send(self.mav.home_position_encode(int(HOME_LAT_DEG * 1e7), int(HOME_LON_DEG * 1e7), int(HOME_ALT_M * 1000),
                                                0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0))

    def send_extended_sys_state(self) -> None:
        if self.landed:
            ls = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif self.mode == TAKEOFF:
            ls = mavlink.MAV_LANDED_STATE_TAKEOFF
        elif self.mode == LAND:
            ls = mavlink.MAV_LANDED_STATE_LANDING
        else:
            ls = mavlink.MAV_LANDED_STATE_IN_AIR
        self.send(self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, ls))

    def send_sys_status(self) -> None:
        sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        # --deny-arming leaves the pre-arm bit healthy: the refusal comes at the arm command, like a
        # late PX4 check (e.g. "Arming denied: geofence"), so the executor's arm path is exercised.
        self.send(self.mav.sys_status_encode(sensors, sensors, sensors, 300, 16000, 5000, 85, 0, 0, 0, 0, 0, 0))

    def est_p_ned(self) -> np.ndarray:
        return self.body.s.p_ned + self.est_err_ned

    def step_estimate(self, dt: float) -> None:
        """The reported estimate's error: a first-order Gauss-Markov walk (tau 2 s) of the set sigma."""
        sig = self.cfg.estimate_noise_m
        if sig <= 0:
            return
        tau = 2.0
        a = math.exp(-dt / tau)
        self.est_err_ned = a * self.est_err_ned + self._rng.normal(0.0, sig * math.sqrt(1 - a * a), 3)

    def send_state(self) -> None:
        s = self.body.s
        tb = int(self.now() * 1000)
        p = self.est_p_ned()
        self.send(self.mav.local_position_ned_encode(tb, *p, *s.v_ned))
        roll, pitch, yaw = self.body.euler_rad()
        self.send(self.mav.attitude_encode(tb, roll, pitch, yaw, 0.0, 0.0, 0.0))
        var = max(self.cfg.estimate_noise_m, self.cfg.reported_sigma_m) ** 2
        cov = [math.nan] * 21
        for i, v in zip((0, 6, 11, 15, 18, 20), (var, var, var, 1e-4, 1e-4, 1e-4)):
            cov[i] = v
        # stamped with the state's own time and carrying its attitude: a camera frame is placed with it
        q = [float(v) for v in matrix_to_quat(self.R_ned_frd())]
        self.send(self.mav.odometry_encode(int(self.t_state_s * 1e6), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                                           *p, q, *s.v_ned, 0.0, 0.0, 0.0, cov, [math.nan] * 21,
                                           0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100))
        if self.mode[0] == MAIN_OFFBOARD:  # what PX4 streams as the setpoint it tracks
            self.send(self.mav.position_target_local_ned_encode(tb, mavlink.MAV_FRAME_LOCAL_NED, 0b0000110111000000,
                                                                *self.sp_p_ned, *self.sp_v_ned, 0.0, 0.0, 0.0,
                                                                self.sp_yaw, 0.0))

    def send_global(self) -> None:
        s = self.body.s
        lat = HOME_LAT_DEG + s.p_ned[0] / _M_PER_DEG_LAT
        lon = HOME_LON_DEG + s.p_ned[1] / (_M_PER_DEG_LAT * math.cos(math.radians(HOME_LAT_DEG)))
        tb = int(self.now() * 1000)
        self.send(self.mav.global_position_int_encode(tb, int(lat * 1e7), int(lon * 1e7), int((HOME_ALT_M - s.p_ned[2]) * 1000),
                                                      int(-s.p_ned[2] * 1000), int(s.v_ned[0] * 100), int(s.v_ned[1] * 100),
                                                      int(s.v_ned[2] * 100), 0))

    def send_gps_battery(self) -> None:
        tb = int(self.now() * 1e6)
        self.send(self.mav.gps_raw_int_encode(tb, mavlink.GPS_FIX_TYPE_3D_FIX, int(HOME_LAT_DEG * 1e7), int(HOME_LON_DEG * 1e7),
                                              int(HOME_ALT_M * 1000), 80, 100, 0, 0, 12))
        self.send(self.mav.battery_status_encode(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 2500,
                                                 [4000, 4000, 4000, 4000] + [65535] * 6, 500, -1, -1, 85))

    # ---------------------------------------------------------------- control
