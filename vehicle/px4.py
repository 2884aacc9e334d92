"""PX4 and MAVLink numbers the project uses, in one place: the executor and the link send them, the
simulated vehicle (vehicle/sim) answers with them. Pure constants; no I/O, no MAVSDK.

PX4 packs its flight mode into HEARTBEAT.custom_mode: main mode in bits 16..23, sub mode in bits
24..31 (px4_custom_mode.h); a mode below is the (main, sub) pair.
"""
from __future__ import annotations

# --- PX4 custom modes
MAIN_POSCTL, MAIN_AUTO, MAIN_OFFBOARD = 3, 4, 6
SUB_NONE, SUB_TAKEOFF, SUB_LOITER, SUB_LAND = 0, 2, 3, 6

POSCTL = (MAIN_POSCTL, SUB_NONE)
TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
HOLD = (MAIN_AUTO, SUB_LOITER)        # PX4 calls AUTO.LOITER "Hold"
LAND = (MAIN_AUTO, SUB_LAND)
OFFBOARD = (MAIN_OFFBOARD, SUB_NONE)
MODE_NAMES = {POSCTL: "POSCTL", TAKEOFF: "TAKEOFF", HOLD: "HOLD", LAND: "LAND", OFFBOARD: "OFFBOARD"}

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

# --- PX4 defaults the simulated vehicle imitates
COM_OF_LOSS_T_S = 1.0        # offboard setpoints missing this long -> PX4's offboard-loss failsafe

# --- MAV_CMD ids (MAVLink common.xml)
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_GRIPPER = 211
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512

GRIPPER_ACTION_RELEASE, GRIPPER_ACTION_GRAB = 0, 1

# --- MAV_RESULT (COMMAND_ACK.result)
MAV_RESULT = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
              5: "IN_PROGRESS", 6: "CANCELLED", 7: "COMMAND_LONG_ONLY", 8: "COMMAND_INT_ONLY",
              9: "COMMAND_UNSUPPORTED_MAV_FRAME"}
RESULT_ACCEPTED, RESULT_IN_PROGRESS = 0, 5

# --- MAVLink message ids (for SET_MESSAGE_INTERVAL / REQUEST_MESSAGE)
MSG_ID = {"LOCAL_POSITION_NED": 32, "GPS_GLOBAL_ORIGIN": 49, "POSITION_TARGET_LOCAL_NED": 85,
          "HIL_STATE_QUATERNION": 115, "ESTIMATOR_STATUS": 230, "ODOMETRY": 331}

# MAVLink frame of SET_POSITION_TARGET_LOCAL_NED / its echo
MAV_FRAME_LOCAL_NED = 1


def custom_mode(mode: tuple[int, int]) -> int:
    """HEARTBEAT.custom_mode of a (main, sub) PX4 mode."""
    main, sub = mode
    return (main << 16) | (sub << 24)


def set_mode_params(mode: tuple[int, int]) -> tuple[float, float, float]:
    """DO_SET_MODE's param1..3 for a PX4 mode: base mode 'custom', then main and sub mode."""
    main, sub = mode
    return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)
