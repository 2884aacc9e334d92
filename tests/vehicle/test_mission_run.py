"""vehicle/mission_run.py without a vehicle: a telemetry stand-in that is exactly where the streamed
profile puts it, ticked by hand (no clock, no sleeps), and a gripper answered when the test says."""
from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from vehicle.config import ExecutorConfig
from vehicle.demo_plan import simple_placement_plan
from vehicle.events import EventBus
from vehicle.flight import Flight, TrackingAbort
from vehicle.link import CommandFailed, CommandOutcome
from vehicle.mission import build_mission
from vehicle.mission_run import MissionRun
from vehicle.quality import derive_gates

DT = 0.05


class Tracking:
    """Telemetry that follows the streamed setpoint exactly (plus an optional offset)."""

    def __init__(self):
        self.p_body_world, self.v_world, self.t_position_s = None, np.zeros(3), -np.inf

    def follow(self, p, v, offset=(0.0, 0.0, 0.0)):
        self.p_body_world, self.v_world = np.asarray(p, float) + offset, np.asarray(v, float)
        self.t_position_s = time.monotonic()


class Gripper:
    def __init__(self, fail: bool = False):
        self.answer = asyncio.Event()
        self.fail = fail
        self.calls = 0

    async def __call__(self):
        self.calls += 1
        t_sent = time.monotonic()
        await self.answer.wait()
        if self.fail:
            raise CommandFailed(211, "DENIED")
        return CommandOutcome(211, "ACCEPTED", t_sent, t_sent, time.monotonic())


def make_run(gripper, cfg=None):
    cfg = cfg or ExecutorConfig()
    plan = simple_placement_plan((0.4, 0.2, 0.4))
    m = build_mission(plan, plan.p_world[0] + (0.0, 0.0, 0.35), landed=False)
    g = derive_gates(None, approach_tolerance_m=cfg.approach_tolerance_m, approach_max_speed_m_s=cfg.approach_max_speed_m_s,
                     release_tolerance_m=cfg.release_tolerance_m, release_max_speed_m_s=cfg.release_max_speed_m_s,
                     placement_tolerance_m=cfg.placement_tolerance_m, k_sigma=cfg.gate_sigma_k)
    phases: list[str] = []
    set_phase = lambda ph: phases.append(ph) if not phases or phases[-1] != ph else None  # noqa: E731
    tel = Tracking()
    fl = Flight(cfg.stall_detect_s)
    return plan, m, MissionRun(m, cfg, g, tel, EventBus(), fl, set_phase, gripper), tel, fl, phases


async def fly(run, tel, gripper, answer_after_s=1.0, offset_in=lambda ph: (0.0, 0.0, 0.0), t_max=60.0):
    """Tick the run to its end; the gripper answers answer_after_s after it was sent. Returns the
    stream times at which the gripper was sent and answered."""
    t, t_sent, t_answer = 0.0, None, None
    while not run.finished(t):
        assert t < t_max, "the mission never finished"
        p, v, _ = run.profile(t)
        tel.follow(p, v, offset_in(run.phase))
        run.on_tick(t, p)
        await asyncio.sleep(0)  # the gripper task runs
        if run.gripper_task is not None and t_sent is None:
            t_sent = t
        if t_sent is not None and t_answer is None and t - t_sent >= answer_after_s:
            gripper.answer.set()
            t_answer = t
        await asyncio.sleep(0)
        t += DT
    return t_sent, t_answer


async def test_release_holds_for_the_dwell_then_waits_at_the_point_for_the_gripper():
    gripper = Gripper()
    plan, m, run, tel, fl, phases = make_run(gripper)
    t_sent, t_answer = await fly(run, tel, gripper, answer_after_s=1.0)
    assert gripper.calls == 1 and run.gripper_error is None
    # sent only after the release dwell (0.3 s) at the release point, never on arrival
    assert t_sent >= m.t_release_s + 0.3 - 1e-9
    # the clock stood at the release point until the answer: the whole wait shows in the shift
    assert run.clock.shift_s >= (t_answer - m.t_release_s) - DT
    assert fl.release_p_world == pytest.approx(plan.release_p_world, abs=1e-3)
    assert fl.gripper_info["accepted_after_s"] >= 0.0 and fl.release_t_s is not None
    assert phases == ["transit", "settle", "descent", "release", "retract"]


async def test_a_refused_gripper_passes_the_gate_and_the_mission_retracts():
    gripper = Gripper(fail=True)
    _, _, run, tel, fl, phases = make_run(gripper)
    await fly(run, tel, gripper, answer_after_s=0.2)
    assert isinstance(run.gripper_error, CommandFailed) and run.gripper_error.result == "DENIED"
    assert fl.release_p_world is None and phases[-1] == "retract"


async def test_drifting_off_the_line_in_the_descent_aborts():
    gripper = Gripper()
    _, _, run, tel, fl, _ = make_run(gripper, ExecutorConfig(tracking_error_max_m=0.1))
    with pytest.raises(TrackingAbort, match="tracking error 0.120 m during descent"):
        await fly(run, tel, gripper, offset_in=lambda ph: (0.12, 0.0, 0.0) if ph == "descent" else (0.0, 0.0, 0.0))
    assert gripper.calls == 0 and fl.max_tracking_error_m == pytest.approx(0.12)


async def test_lagging_above_a_descending_setpoint_is_not_an_abort():
    gripper = Gripper()
    _, _, run, tel, fl, _ = make_run(gripper, ExecutorConfig(tracking_error_max_m=0.1))
    await fly(run, tel, gripper, offset_in=lambda ph: (0.0, 0.0, 0.12) if ph == "descent" else (0.0, 0.0, 0.0))
    assert gripper.calls == 1 and fl.max_tracking_error_m == 0.0
