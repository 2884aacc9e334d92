"""vehicle/setpoints.py's echo check on its own: which echoes count as our setpoints, the stall,
and the figures on the vehicle's clock. Messages as vehicle.link delivers them; no vehicle."""
from __future__ import annotations

import math

import pytest

from vehicle.setpoints import SetpointEcho
from vehicle.streamer import YAW_CODE_STEP_DEG, YAW_CODES


def ours(t_ms: float, seq: int) -> dict:
    return {"time_boot_ms": t_ms, "coordinate_frame": 1, "yaw": math.radians((seq % YAW_CODES) * YAW_CODE_STEP_DEG)}


def px4_own(t_ms: float) -> dict:  # e.g. PX4 tracking its own takeoff setpoint: a yaw that is no code
    return {"time_boot_ms": t_ms, "coordinate_frame": 1, "yaw": math.radians(1.3)}


def test_each_new_code_is_one_setpoint_received_repeats_are_not():
    echo = SetpointEcho(stall_detect_s=0.5)
    for k, t in enumerate(range(0, 500, 50)):          # a new setpoint every 50 ms...
        echo.on_message(ours(t, k), "transit")
        echo.on_message(ours(t + 8, k), "transit")     # ...echoed at every 8 ms controller cycle
        echo.on_message(ours(t + 16, k), "transit")
    assert echo.t_ms == [float(t) for t in range(0, 500, 50)]
    rate, p99, gap, worst = echo.figures()
    assert rate == pytest.approx(20.0) and p99 == pytest.approx(50.0) and gap == pytest.approx(50.0)
    assert len(worst) == 3 and worst[0]["phase"] == "transit"


def test_a_code_that_stops_changing_is_a_stall_once_past_the_bound():
    echo = SetpointEcho(stall_detect_s=0.5)
    for k in range(5):
        echo.on_message(ours(50.0 * k, k), "descent")
    for t in range(208, 700, 8):                        # echoes go on, the code does not change
        echo.on_message(ours(t, 4), "descent")
        assert echo.new_stall_s() is None               # at most 0.496 s without a new one: within the bound
    echo.on_message(ours(720, 4), "descent")
    assert echo.new_stall_s() == pytest.approx(0.52) and echo.stalled
    assert echo.new_stall_s() is None                   # reported once per flight


def test_no_stall_is_judged_while_px4_tracks_its_own_setpoint_and_the_gap_is_a_break():
    echo = SetpointEcho(stall_detect_s=0.5)
    echo.on_message(ours(0, 0), "takeoff")
    for t in range(8, 3000, 8):                         # PX4's takeoff ramp: 3 s of its own setpoint
        echo.on_message(px4_own(t), "takeoff")
        assert echo.new_stall_s() is None
    for k, t in enumerate(range(3000, 3500, 50), start=1):
        echo.on_message(ours(t, k), "transit")
    assert echo.breaks == [1]
    rate, p99, gap, worst = echo.figures()
    assert gap == pytest.approx(50.0)                   # the 3 s of PX4's own setpoint is not a stream gap
    assert rate == pytest.approx(20.0)


def test_other_frames_and_foreign_yaws_are_not_ours():
    echo = SetpointEcho(stall_detect_s=0.5)
    echo.on_message({"time_boot_ms": 0, "coordinate_frame": 8, "yaw": 0.0}, "transit")
    echo.on_message({"time_boot_ms": 8, "coordinate_frame": 1, "yaw": float("nan")}, "transit")
    echo.on_message(px4_own(16), "transit")
    assert echo.t_ms == [] and echo.figures() is None and echo.new_stall_s() is None
