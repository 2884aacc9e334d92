"""The control loop's tick: stream a profile on a monotonic schedule, and what is watched at every
tick of a flight (link, the vehicle's echo of the setpoints, the flight mode, an abort request).

Absolute deadlines on time.monotonic(): a late tick runs late, a missed one is skipped, never
bursted (sleep(dt) accumulation drifts, and PX4 leaves offboard below 2 Hz).
"""
from __future__ import annotations

import asyncio
import time
from typing import Callable

from .events import EventBus, LinkEvent, SetpointRateEvent, SetpointStallEvent
from .flight import AbortRequested, Flight, FlightStop, SetpointStall
from .result import interval_stats
from .status import VehicleStatus
from .streamer import next_deadline
from .telemetry import Telemetry


class FlightWatch:
    """The checks of every tick; each raises what ends the flight (FlightStop, SetpointStall)."""

    def __init__(self, cfg, telemetry: Telemetry, bus: EventBus, set_phase: Callable[[str], None],
                 teardown_stream: Callable[[Flight], None]):
        self.cfg, self.tel, self.bus = cfg, telemetry, bus
        self._set_phase, self._teardown = set_phase, teardown_stream

    def check(self, fl: Flight, now: float) -> None:
        tel = self.tel
        if not tel.position_fresh():
            tel.link_ok = False
            age = tel.position_age_s()
            self._teardown(fl)
            self._set_phase("link_lost")
            self.bus.publish(LinkEvent(ok=False, detail=f"no position for {age:.2f} s"))
            raise FlightStop(VehicleStatus.LINK_LOST, f"link lost: no position from the vehicle for {age:.2f} s; "
                                                      "the executor stopped and will not resume on its own")
        self._check_stall(fl, now)
        if tel.flight_mode is not None and tel.flight_mode != "OFFBOARD" and now - fl.t_offboard_s > 1.0:
            self._teardown(fl)
            raise FlightStop(VehicleStatus.OFFBOARD_LOST,
                             f"the vehicle left offboard (now {tel.flight_mode}): failsafe or pilot takeover; "
                             "not fighting it, leaving it holding")

    def _check_stall(self, fl: Flight, now: float) -> None:
        """Once the vehicle has echoed our setpoints, a code that stops changing for stall_detect_s
        means they no longer arrive (whatever our send calls say)."""
        if not self.cfg.verify_setpoints or self.tel.flight_mode != "OFFBOARD" or fl.streamer is None:
            return
        age = fl.echo.new_stall_s()
        if age is None:
            return
        sent_recent = sum(1 for t in fl.sends if t >= now - age)
        self.bus.publish(SetpointStallEvent(age_s=round(age, 3), detail=f"{sent_recent} sent meanwhile"))
        raise SetpointStall(age, sent_recent, fl.phase)

    def publish_rate(self, fl: Flight, now: float) -> None:
        """The last second's setpoint rate: at the vehicle (its echo) once it echoes, else our sends."""
        if len(fl.echo.t_ms) > 2:
            rate, gap = fl.echo.recent()
            self.bus.publish(SetpointRateEvent(rate_hz=round(rate, 2), max_gap_ms=round(gap, 1), at="vehicle"))
        else:
            rate, _, gap = interval_stats([s for s in fl.sends if s >= now - 1.0])
            self.bus.publish(SetpointRateEvent(rate_hz=round(rate, 2), max_gap_ms=round(gap, 1)))


async def stream(fl: Flight, watch: FlightWatch, profile, until, period_s: float, on_tick=None) -> None:
    """Stream profile(t) (t: seconds since the call) to the flight's streamer until until(t), with
    on_tick(t, p) after each target is set. An abort request is raised after the tick's sleep."""
    t0 = time.monotonic()
    k = 0
    last_rate_pub = t0
    while True:
        now = time.monotonic()
        watch.check(fl, now)
        t = now - t0
        if until(t):
            return
        p, v, *more = profile(t)  # a profile may add an acceleration feed-forward, then a world yaw (deg)
        a = more[0] if more else None
        yaw = more[1] if len(more) > 1 else None
        fl.last_setpoint = (p, v)
        if on_tick is not None:
            on_tick(t, p)
        if fl.streamer is not None:
            fl.streamer.set_target(p, v, a, yaw)
        if now - last_rate_pub >= 1.0 and len(fl.sends) > 2:
            last_rate_pub = now
            watch.publish_rate(fl, now)
        now = time.monotonic()
        k, t_next = next_deadline(t0, period_s, k + 1, now)  # overran: the next future tick, no burst
        await asyncio.sleep(t_next - now)
        if fl.abort_reason is not None and not fl.aborting:
            raise AbortRequested(fl.abort_reason)
