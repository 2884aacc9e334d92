"""The console's side of the vehicle profile: what it shows (GET /api/v1/vehicle), what it refuses
(a flight on a real vehicle without a profile; an estimate that cannot meet the tolerance), and the
link supervisor that reconnects by itself when the autopilot restarts.

The executor's configuration comes from `vehicle.profile.executor_config` like the CLI's; the
console only overrides the connection (its URL and timeout) and, when `serve --abort-action` is
given, the abort action.
"""
from __future__ import annotations

import asyncio
import logging
import time
from pathlib import Path
from typing import Any

log = logging.getLogger("aermani.console.vehicle")


def load_console_profile(path: str | Path | None, demo: bool):
    """`serve --vehicle-profile FILE`; the demo's default is sim.toml; None: no profile (plans only
    on a real vehicle). Raises vehicle.profile.ProfileError naming the field."""
    from vehicle.profile import load_profile
    if path is not None:
        return load_profile(path)
    return load_profile("sim") if demo else None


def connection_overrides(url: str, timeout_s: float | None, abort_action: str | None) -> dict[str, Any]:
    out: dict[str, Any] = {"connection.url": url}
    if timeout_s is not None:
        out["connection.connect_timeout_s"] = float(timeout_s)
    if abort_action is not None:
        out["abort.action"] = abort_action
    return out


def fly_refusal(profile, simulated: bool) -> str | None:
    """Why a vehicle may not fly from this console, or None. Planning is never refused for this."""
    if profile is None and not simulated:
        return ("no vehicle profile: this console knows nothing of the vehicle's fence, frame, pose source or "
                "tolerance, so it plans but does not fly. Restart it with --vehicle-profile FILE (PX4 SITL: "
                "vehicle/profiles/px4-sitl.toml; a lab: a copy of vehicle/profiles/lab-mocap.example.toml, checked "
                "with `aermani-place vehicle-profile check FILE`)")
    return None


def setup_message(reboot_required: list[str]) -> str:
    if reboot_required:
        return (f"reboot the autopilot: {', '.join(reboot_required)} (set now, read at boot only; PX4 SITL: restart "
                "it in the same working directory). The console reconnects by itself when it is back")
    return "the profile's vehicle parameters are set; nothing needs a reboot"


def profile_status(profile, executor, simulated: bool, reboot_required: list[str]) -> dict[str, Any]:
    """The profile's part of GET /api/v1/vehicle: the profile, the position quality against its
    tolerance, the setup still needed, and whether this console may fly the vehicle."""
    from vehicle.profile import default_profile
    from vehicle.readiness import position_report
    prof = profile if profile is not None else default_profile()
    quality = age = None
    if executor is not None:
        tel = executor.telemetry
        if tel.quality is not None:
            quality, age = tel.quality, time.monotonic() - tel.t_quality_s
    report = position_report(quality, prof, age)
    reboot = list(reboot_required)
    refusal = fly_refusal(profile, simulated)
    return {"profile": None if profile is None else prof.summary(),
            "position_quality": report,
            "setup": {"reboot_required": reboot, "message": setup_message(reboot) if executor is not None else None},
            "reboot_required": reboot,
            "can_fly": refusal is None, "fly_refusal": refusal}


class LinkSupervisor:
    """Keeps the console's vehicle link: when the autopilot goes silent (no position for
    `lost_after_s`) or restarted (its boot clock went back) while no job flies, the executor is
    dropped and the URL is tried again until the autopilot answers - a fresh executor, so a restarted autopilot gets the
    profile's setup again and nothing of the old link resumes. A job in flight is left to the
    executor's own link check (`link_lost`); the link is taken up again after it ended."""

    def __init__(self, manager, lost_after_s: float = 2.0, poll_s: float = 0.1, retry_timeout_s: float = 3.0):
        self.m = manager
        self.lost_after_s, self.poll_s, self.retry_timeout_s = lost_after_s, poll_s, retry_timeout_s
        self.url: str | None = None          # what the operator asked to be connected to
        self.reconnects = 0
        self.t_link_lost: float | None = None
        self._task: asyncio.Task | None = None

    def want(self, url: str | None) -> None:
        self.url = url
        if url is not None and (self._task is None or self._task.done()):
            self._task = asyncio.create_task(self._run(), name="vehicle-link-supervisor")

    async def stop(self) -> None:
        self.url = None
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None

    def _silent(self) -> bool:
        ex = self.m.executor
        if ex is None:
            return True
        tel = ex.telemetry
        # never heard a position on this link (an autopilot that lost it at a restart) counts from connect
        return time.monotonic() - max(tel.t_position_s, self.m.t_connected_s) > self.lost_after_s

    async def _run(self) -> None:
        while self.url is not None:
            await asyncio.sleep(self.poll_s)
            if self.m.holder_job_id is not None or self.m.connecting or self.m.busy:
                continue   # a job flies, or a connect / setup / disconnect is under way
            restarted = self.m.executor is not None and self.m.autopilot_restarted
            if not (restarted or self._silent()):
                continue
            if self.m.executor is not None:
                why = ("the autopilot restarted (its boot clock went back)" if restarted else
                       f"no position from the vehicle for {self.lost_after_s:.1f} s")
                log.warning("vehicle link: %s: reconnecting to %s", why, self.url)
                self.t_link_lost = time.monotonic()
                await self.m.drop_link(f"{why}: reconnecting")
            try:
                await self.m.connect(self.url, self.retry_timeout_s, supervised=True)
                self.reconnects += 1
                log.warning("vehicle link back on %s", self.url)
            except asyncio.CancelledError:
                raise
            except Exception as e:  # noqa: BLE001 - not there yet: try again
                log.debug("reconnect to %s: %s", self.url, e)


def position_refusal(profile, executor) -> str | None:
    """Before a flight is reserved: an estimate the vehicle reported that cannot support the
    profile's tolerance is refused with what to fix. None when it does, when the profile does not
    require it, or when nothing was reported yet (the executor then waits for it and decides)."""
    from vehicle.readiness import position_report
    if not profile.placement.require_position_quality or executor is None:
        return None
    tel = executor.telemetry
    if not tel.quality_fresh(2.0):
        return None
    r = position_report(tel.quality, profile)
    return None if r["supports_tolerance"] else r["fix"] + ". Nothing was armed."
