"""The executor against stock PX4 SITL (SIH quadrotor): each of issue 12's failures as a
regression test, the safety cases, and a placement on the ground-truth motion-capture source.

Instance numbers are fixed per test (1..6; PX4 gives instances above 9 one shared port) so the tests can run in parallel."""
from __future__ import annotations

import asyncio
import os
import time

import numpy as np
import pytest

from vehicle.demo_plan import simple_placement_plan
from vehicle.events import LinkEvent, SetpointStallEvent
from vehicle.safety import Geofence
from vehicle.status import VehicleStatus

from tests.vehicle.conftest import StallingSend

pytestmark = [pytest.mark.px4, pytest.mark.timeout(150)]

# a low, short placement: takeoff to 1.35 m (body), 0.6 m across, 0.4 m descent
PLAN_KW = dict(start_world=(0.0, 0.0, 1.0))
P_STAR = (0.6, 0.2, 0.25)
# abort / link / stall tests are about what happens in the descent, not about precision: a
# looser settle gate gets there on SIH's wandering hover
REACH_DESCENT = dict(approach_tolerance_m=0.3, approach_max_speed_m_s=0.5, settle_wait_s=10.0,
                     tracking_error_max_m=0.5)


def armed_in_log(px4) -> bool:
    return "Armed by external command" in px4.log()


async def wait_phase(ex, name: str, task, timeout_s: float = 60.0) -> None:
    t_end = time.monotonic() + timeout_s
    while name not in ex.phases:
        if task.done():
            pytest.fail(f"flight ended before {name!r}: {task.result().status} {task.result().message}")
        assert time.monotonic() < t_end, f"phase {name!r} never reached; phases {ex.phases}"
        await asyncio.sleep(0.02)


async def test_gps_grade_estimate_refused_before_arming(px4, px4_executor):
    """Issue 12, item 1 and 4: SIH's GPS-grade EKF cannot place within 3 cm - refuse on the ground,
    naming what would fix it; and its landed height drift does not trip the fence floor first."""
    p = px4(1)
    ex = await px4_executor(p)  # pose source: the vehicle's own (GPS) estimate
    res = await ex.execute(simple_placement_plan(P_STAR, **PLAN_KW))
    assert res.status == VehicleStatus.POSITION_QUALITY, res.message
    for words in ("motion capture", "VIO", "RTK", "Nothing was armed"):
        assert words in res.message, res.message
    assert res.position_quality["sigma_xy_m"] > 0.05
    assert res.setpoints_sent == 0
    await asyncio.sleep(0.5)
    assert not armed_in_log(p)


async def test_plan_outside_fence_refused_before_anything_moves(px4, px4_executor):
    p = px4(2)
    ex = await px4_executor(p, pose_source="sitl-truth", geofence=Geofence((-1, -1, -0.1), (1, 1, 3)))
    res = await ex.execute(simple_placement_plan((1.5, 0.0, 0.4), **PLAN_KW))
    assert res.status == VehicleStatus.GEOFENCE_VIOLATION and "geofence" in res.message
    assert res.setpoints_sent == 0
    await asyncio.sleep(0.5)
    assert not armed_in_log(p)


async def test_placement_on_sitl_truth_mocap(px4, px4_executor):
    """Issue 12, items 2, 3, 5: through takeoff (PX4's ramp), the settle and release gates from the
    estimate's covariance, the gripper's IN_PROGRESS then ACCEPTED (no crash), setpoints verified
    at the vehicle; the release judged by PX4's ground truth at the instant the gripper was accepted."""
    p = px4(3)
    # this test is about the path through takeoff, gates, gripper and stream on a PX4 that was not
    # rebooted for EKF2_DELAY_MAX (its published estimate is 1.5 cm rms off, max 4) and shares the
    # CI host with the other test groups, so its gates are decimetric; the 3 cm figure with the lab's
    # one-time setup + reboot is scripts/bench_px4.py's (docs/vehicle.md: 10 of 10 within 3 cm)
    ex = await px4_executor(p, pose_source="sitl-truth", placement_tolerance_m=0.5, approach_tolerance_m=0.3,
                            approach_max_speed_m_s=0.5, settle_wait_s=10.0, release_tolerance_m=0.15,
                            release_max_speed_m_s=0.2, release_wait_s=10.0, tracking_error_max_m=0.5)
    truth: list[tuple[float, np.ndarray]] = []
    src = ex.pose_source
    plan = simple_placement_plan(P_STAR, **PLAN_KW)

    async def record():
        while True:
            truth.append((src.t_truth_s, src.truth_ned.copy()))
            await asyncio.sleep(0.02)

    rec = asyncio.create_task(record())
    res = await ex.execute(plan)
    rec.cancel()
    assert p.alive(), "PX4 died"
    g = res.gates
    assert g["quality_source"].startswith("ODOMETRY") and g["sigma_xy_m"] < 0.02  # mocap-grade, not GPS
    assert res.phases[:4] == ["health", "arm", "offboard", "takeoff"]
    # about the 20 Hz it streams, never stalled (not >= 19 Hz: a loaded CI host reads 18-19, see tests/server/test_live.py)
    assert res.setpoint_measured_at == "vehicle" and res.setpoint_rate_hz >= 15.0 and res.max_gap_ms < 500, res.to_json()
    assert res.status == VehicleStatus.DONE, res.message
    assert res.gripper["in_progress_after_s"] is not None and res.gripper["accepted_after_s"] > 0.5
    # ground truth (HIL_STATE_QUATERNION, NED about SIH's origin = the world here) at the acceptance
    t_rel = res.release_t_s
    t_s = np.array([t for t, _ in truth])
    ned = np.stack([q for _, q in truth])
    i = int(np.argmin(np.abs(t_s - t_rel)))
    body_world = np.array([ned[i, 1], ned[i, 0], -ned[i, 2]])
    err = np.linalg.norm(body_world + np.array([0, 0, -0.35]) - plan.release_p_world)
    # judged against the 15 cm release gate this test flies with, plus the drift in the ~1.07 s the
    # gripper takes (seen 0.3-2 cm with the lab configuration)
    assert err <= 0.15, f"released {err * 100:.1f} cm from the plan by the ground truth"


async def test_abort_during_descent_holds(px4, px4_executor):
    p = px4(4)
    ex = await px4_executor(p, pose_source="sitl-truth", **REACH_DESCENT)
    plan = simple_placement_plan(P_STAR, **PLAN_KW)
    task = asyncio.create_task(ex.execute(plan))
    await wait_phase(ex, "descent", task)
    await asyncio.sleep(0.3)
    z_abort = ex.p_body_world[2]
    t_abort = time.monotonic()
    ex.abort("test abort")
    res = await asyncio.wait_for(task, 20)
    assert res.status == VehicleStatus.ABORTED and "test abort" in res.message
    # two steps with their own clocks: the executor stops where it is (0.1 s of the frozen setpoint)
    # and asks PX4 to leave offboard; PX4 then reports Hold in its next HEARTBEAT, which it sends at
    # 1 Hz - so the mode is seen up to ~1 s after PX4 switched. One bound over both (1.5 s) was met
    # with 0.0002 s to spare on a loaded CI host (1.50 s).
    leave = next(e for e in ex.bus.log if e.kind == "phase" and e.phase == "hold" and e.t_s > t_abort)
    assert leave.t_s - t_abort <= 1.0, f"left offboard {leave.t_s - t_abort:.2f} s after the abort"
    hold = next(e for e in ex.bus.log if e.kind == "flight_mode" and e.mode == "HOLD" and e.t_s > t_abort)
    assert hold.t_s - leave.t_s <= 2.0, f"PX4 reported Hold {hold.t_s - leave.t_s:.2f} s after it was asked"
    assert res.gripper is None  # never opened
    await asyncio.sleep(1.0)
    assert ex.flight_mode == "HOLD" and abs(ex.p_body_world[2] - z_abort) < 0.2


async def test_link_loss_px4_killed_reported_within_1s(px4, px4_executor):
    """Also issue 12 item 5: during the loss no tracking decision is taken on stale positions."""
    p = px4(5)
    ex = await px4_executor(p, pose_source="sitl-truth", **REACH_DESCENT)
    task = asyncio.create_task(ex.execute(simple_placement_plan(P_STAR, **PLAN_KW)))
    await wait_phase(ex, "descent", task)
    p.kill()
    t_kill = time.monotonic()
    res = await asyncio.wait_for(task, 10.0)
    assert res.status == VehicleStatus.LINK_LOST, res.message
    lost = next(e for e in ex.bus.log if isinstance(e, LinkEvent) and not e.ok)
    assert lost.t_s - t_kill <= 1.0, f"link loss reported {lost.t_s - t_kill:.2f} s after PX4 died"
    phases_after = [e.phase for e in ex.bus.log if e.kind == "phase" and e.t_s > t_kill]
    assert "abort" not in phases_after, phases_after


async def test_injected_setpoint_stall_detected_and_held(px4, px4_executor):
    """Issue 12 item 3: the send calls go on returning, nothing reaches PX4 (MAVSDK's own resend of
    the last setpoint goes on, like in the stall seen). Seen at the vehicle once its newest echo is 0.5 s old, before PX4's 1 s failsafe, then Hold."""
    p = px4(6)
    send = StallingSend()
    ex = await px4_executor(p, pose_source="sitl-truth", wrap_send=send.wrap, **REACH_DESCENT)
    task = asyncio.create_task(ex.execute(simple_placement_plan(P_STAR, **PLAN_KW)))
    await wait_phase(ex, "transit", task)
    await asyncio.sleep(0.5)
    send.stall()
    t_stall = time.monotonic()
    res = await asyncio.wait_for(task, 10.0)
    assert res.status == VehicleStatus.SETPOINT_STALL, res.message
    stall = next(e for e in ex.bus.log if isinstance(e, SetpointStallEvent))
    # what the executor promises: the stall is called once the newest echo is stall_detect_s (0.5 s)
    # old, within a tick of that; and PX4's own offboard-loss failsafe (COM_OF_LOSS_T, 1 s) is beaten.
    # From the injection it also takes the echo's own lag, which a loaded host stretches (0.64 s seen)
    assert stall.age_s <= 0.5 + 0.1, f"stall called with the newest echo {stall.age_s:.2f} s old"
    assert stall.t_s - t_stall < 1.0, f"stall seen {stall.t_s - t_stall:.2f} s after it began: PX4's failsafe would act first"
    t_end = time.monotonic() + 3
    while ex.flight_mode != "HOLD" and time.monotonic() < t_end:
        await asyncio.sleep(0.05)
    assert ex.flight_mode == "HOLD" and ex.armed
    assert res.gripper is None


async def test_boot_time_parameters_are_saved_and_applied_by_a_restart(px4, px4_executor):
    """EKF2_DELAY_MAX (the fusion horizon the output predictor bridges with the IMU) is read at boot
    only: the pose source sets it, the executor reports it as needing a reboot; after a restart in
    the same working directory (PX4 SITL's reboot) it is in place and nothing is reported."""
    p = px4(7)
    ex = await px4_executor(p, pose_source="sitl-truth")
    assert ex.reboot_required == ["EKF2_ASP_DELAY", "EKF2_DELAY_MAX"]
    await ex.close()
    await asyncio.sleep(1.0)  # PX4 saves changed parameters shortly after the change
    p.kill()
    p.start(ready="Startup script returned successfully")
    assert "30" in p.cmd("param", "show", "EKF2_DELAY_MAX")
    ex2 = await px4_executor(p, pose_source="sitl-truth")
    assert ex2.reboot_required == []
    assert ex2.pose_source.stats()["source"] == "sitl-truth"
