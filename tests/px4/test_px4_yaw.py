"""A placement with a turn on stock PX4 SITL (issue #23), judged by PX4's own flight log: the true
heading (vehicle_attitude_groundtruth) at PX4's ACCEPTED ack of the release is the plan's release yaw
within 3 deg, and the gripper point by the true position (as scripts/bench_px4.py judges it).

Instance 8 (tests/px4/test_px4_sitl.py uses 1..7, the console tests 9)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.plan import plan_top_down
from pipeline.scene_model import HeightMap
from vehicle.status import VehicleStatus

pytestmark = [pytest.mark.px4, pytest.mark.timeout(180)]
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

INSTANCE = 8


def _table(z=0.25, n=400):
    return HeightMap(x0=-2.0, y0=-2.0, cell_m=0.01, height=np.full((n, n), z, np.float32), count=np.ones((n, n), np.int32))


async def test_turned_placement_on_px4_released_at_the_planned_yaw_by_its_log(px4, px4_executor):
    from bench_px4 import judge
    p = px4(INSTANCE)
    # gates as test_px4_sitl.test_placement_on_sitl_truth_mocap (a PX4 not rebooted for EKF2_DELAY_MAX)
    ex = await px4_executor(p, pose_source="sitl-truth", placement_tolerance_m=0.5, approach_tolerance_m=0.3,
                            approach_max_speed_m_s=0.5, settle_wait_s=10.0, release_tolerance_m=0.15,
                            release_max_speed_m_s=0.2, release_wait_s=10.0, tracking_error_max_m=0.5)
    yaw_goal = 90.0 + 70.0
    plan = plan_top_down(np.array([0.6, 0.2, 0.25]), 0.035, _table(), start_p_world=(0.0, 0.0, 1.0),
                         yaw_deg=yaw_goal, start_yaw_deg=90.0).trajectory
    res = await ex.execute(plan)
    assert p.alive(), "PX4 died"
    assert res.status == VehicleStatus.DONE, res.message
    # the echo check survived the turn: PX4 echoed our coded yaws all the way
    assert res.setpoint_measured_at == "vehicle" and res.setpoint_rate_hz >= 15.0 and res.max_gap_ms < 500, res.to_json()
    assert res.release_yaw_error_deg is not None and res.release_yaw_error_deg <= 3.0, res.to_json()
    p.stop_cleanly()
    logs = sorted(p.workdir.glob("log/*/*.ulg"))
    assert logs, "PX4 wrote no flight log"
    truth = judge(logs[-1], plan.release_p_world, release_yaw_deg=plan.release_yaw_deg)
    assert truth["judged"], truth
    print(f"PX4 log: release {truth['release_error_m'] * 100:.1f} cm, yaw {truth['release_yaw_deg']:.2f} deg "
          f"({truth['release_yaw_error_deg']:.2f} deg from the plan's {plan.release_yaw_deg:.1f})")
    assert truth["release_yaw_error_deg"] <= 3.0, truth
    assert truth["release_error_m"] <= 0.15, truth   # this test's release gate (the 3 cm figure: bench_px4.py)
