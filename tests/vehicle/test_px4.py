"""vehicle/px4.py: the numbers the executor sends and the simulated vehicle answers are MAVLink's
and PX4's (checked against pymavlink's generated enums, the wire library the sim speaks)."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from vehicle import px4


def test_command_and_message_ids_are_mavlinks():
    assert px4.MAV_CMD_DO_SET_MODE == mavlink.MAV_CMD_DO_SET_MODE
    assert px4.MAV_CMD_DO_GRIPPER == mavlink.MAV_CMD_DO_GRIPPER
    assert px4.MAV_CMD_SET_MESSAGE_INTERVAL == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    assert px4.MAV_CMD_REQUEST_MESSAGE == mavlink.MAV_CMD_REQUEST_MESSAGE
    assert px4.GRIPPER_ACTION_RELEASE == mavlink.GRIPPER_ACTION_RELEASE
    assert px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert px4.MAV_FRAME_LOCAL_NED == mavlink.MAV_FRAME_LOCAL_NED
    for name, msg_id in px4.MSG_ID.items():
        assert getattr(mavlink, f"MAVLINK_MSG_ID_{name}") == msg_id, name
    known = [(code, name) for code, name in px4.MAV_RESULT.items() if hasattr(mavlink, f"MAV_RESULT_{name}")]
    assert len(known) >= 7  # this pymavlink lacks only the newest (CANCELLED, COMMAND_UNSUPPORTED_MAV_FRAME)
    for code, name in known:
        assert getattr(mavlink, f"MAV_RESULT_{name}") == code, name


def test_px4_custom_modes():
    # what MAVSDK reads as OFFBOARD / HOLD from the heartbeat (px4_custom_mode.h)
    assert px4.custom_mode(px4.OFFBOARD) == 6 << 16
    assert px4.custom_mode(px4.HOLD) == (4 << 16) | (3 << 24)
    # DO_SET_MODE to Hold: what MAVSDK's Offboard.stop() sends (custom, AUTO, LOITER)
    assert px4.set_mode_params(px4.HOLD) == (1.0, 4.0, 3.0)
    assert px4.MODE_NAMES[px4.HOLD] == "HOLD" and px4.MODE_NAMES[px4.OFFBOARD] == "OFFBOARD"
