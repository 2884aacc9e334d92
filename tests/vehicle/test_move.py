"""A move to a viewpoint as a mission (vehicle/move.py): jerk-limited, rest to rest, held at the
target, its only gate the settle there; outside the fence it is refused naming the fence."""
from __future__ import annotations

import numpy as np
import pytest

from vehicle.executor import Executor
from vehicle.gates import ApproachGate, mission_gates
from vehicle.move import move_mission
from vehicle.quality import derive_gates
from vehicle.safety import VehicleError

OFF = np.array([0.0, 0.0, -0.35])


def test_a_move_is_rest_to_rest_jerk_limited_and_ends_held_at_the_target():
    m = move_mission([0, 0, 2], [1.0, 0.5, 2.5], False, p_body_gripper=OFF, yaw_from_world_deg=10.0,
                     yaw_to_world_deg=350.0)
    assert m.kind == "move" and set(m.phase) == {"move"}
    assert np.allclose(m.p_body_world[0], [0, 0, 2]) and np.allclose(m.p_body_world[-1], [1.0, 0.5, 2.5])
    assert np.allclose(m.v_world[0], 0) and np.allclose(m.v_world[-1], 0)
    assert np.all(np.diff(m.t_s) > 0)
    speed = np.linalg.norm(m.v_world, axis=1)
    assert speed.max() <= 0.5 + 1e-6
    acc = np.diff(m.v_world, axis=0) / np.diff(m.t_s)[:, None]
    assert np.linalg.norm(acc, axis=1).max() <= 0.25 * np.sqrt(3) + 0.02   # per-axis limit
    assert m.yaw_world_deg[0] == pytest.approx(10.0) and m.yaw_world_deg[-1] == pytest.approx(-10.0)  # the short way
    assert len(m.yaw_world_deg) == len(m.t_s)
    # held at the target for the dwell before the flight ends
    assert m.t_s[-1] - m.t_s[-2] >= 1.0 and np.allclose(m.p_body_world[-2], m.p_body_world[-1])


def test_a_landed_move_takes_off_first_and_keeps_its_heading_without_a_target_yaw():
    m = move_mission([0, 0, 0.1], [0.5, 0, 2.0], True, p_body_gripper=OFF, yaw_from_world_deg=30.0)
    assert m.phase[0] == "takeoff" and m.phase[-1] == "move"
    assert np.allclose(m.yaw_world_deg, 30.0) and len(m.yaw_world_deg) == len(m.t_s)
    assert np.allclose(m.p_body_world[-1], [0.5, 0, 2.0])


def test_a_move_has_one_gate_the_settle_at_its_end():
    m = move_mission([0, 0, 2], [0.3, 0, 2], False, p_body_gripper=OFF)
    g = derive_gates(None, approach_tolerance_m=0.05, approach_max_speed_m_s=0.1, release_tolerance_m=0.02,
                     release_max_speed_m_s=0.1, placement_tolerance_m=0.03, k_sigma=3.0)
    gates = mission_gates(m, g, liftoff_wait_s=10, liftoff_height_m=0.3, settle_wait_s=6, release_wait_s=4,
                          release_dwell_s=0.5)
    assert len(gates) == 1 and isinstance(gates[0], ApproachGate) and gates[0].t_s == m.t_s[-1]
    assert m.yaw_world_deg is None   # no heading known, none asked: PX4's yaw as before


def test_a_move_outside_the_fence_is_refused_naming_the_fence():
    ex = Executor()   # no I/O until connect()
    with pytest.raises(VehicleError) as e:
        ex.move_mission([0.0, 0.0, 50.0], p_from_body_world=[0.0, 0.0, 2.0])
    assert "geofence" in e.value.message and ex.cfg.geofence.describe() in e.value.message
    assert ex.move_mission([0.5, 0.0, 2.0], p_from_body_world=[0.0, 0.0, 2.0]).duration_s > 1.0
