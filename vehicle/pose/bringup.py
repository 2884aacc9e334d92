"""Bringing a pose source up on a connected vehicle: its EKF2 parameters (boot-time ones reported
for a reboot), then its poses, then the wait until the vehicle's estimate follows it."""
from __future__ import annotations

import asyncio
import time

import numpy as np

from .. import frames
from ..events import EventBus, PhaseEvent
from ..safety import VehicleError
from ..status import VehicleStatus
from .base import PoseSource, PoseSourceError
from .registry import make


class PoseSourceBringup:
    """Runs once per connection. `source`, `reboot_required` and `home_shift_ned` are what it left
    behind (also when it failed part way: the caller stops a source it started)."""

    def __init__(self, cfg, bus: EventBus, telemetry):
        self.cfg, self.bus, self.telemetry = cfg, bus, telemetry
        self.source: PoseSource | None = None
        self.reboot_required: list[str] = []   # boot-time parameters set now (they take effect at reboot)
        self.home_shift_ned: np.ndarray | None = None

    async def run(self, system, link) -> None:
        try:
            src = make(self.cfg.pose_source, **self.cfg.pose_source_options)
        except (PoseSourceError, TypeError) as e:
            raise VehicleError(VehicleStatus.POSE_SOURCE_FAILED, str(e)) from None
        if not src.feeds_vehicle:
            self.source = src
            return
        self.bus.publish(PhaseEvent(phase="pose_source", detail=src.name))
        # EKF2 first, then the poses: with GPS off and no other aiding when the first vision fix
        # arrives, EKF2 resets its position onto it; started the other way round it can keep its
        # GPS-era position and fuse vision with a bias state, centimetres off for many seconds
        try:
            await src.prepare(system, link)
            if self.cfg.set_ekf2_params and src.boot_params:
                self.reboot_required = await self._set_boot_params(system, src.boot_params)
                if self.reboot_required:
                    self.bus.publish(PhaseEvent(phase="pose_source", detail=(
                        f"set {', '.join(self.reboot_required)} on the vehicle: read at boot only - reboot the "
                        "autopilot before the next flight (this one flies with the old values)")))
            if self.cfg.set_ekf2_params and src.ekf2_params:
                await self._set_params(system, src.ekf2_params)
            await src.start(system, link)
        except PoseSourceError as e:
            await src.stop()
            raise VehicleError(VehicleStatus.POSE_SOURCE_FAILED, str(e)) from None
        self.source = src
        await self._wait_estimate_follows(src)

    async def _set_boot_params(self, system, params: dict) -> list[str]:
        """Parameters the autopilot reads at boot: those not already at the wanted value are set (saved
        on the vehicle) and returned - they take effect at the next boot."""
        from mavsdk.asyncio.plugins.param import ParamAsync
        par = ParamAsync(system)
        changed = []
        try:
            for name, value in params.items():
                try:
                    get = par.get_param_int if isinstance(value, int) else par.get_param_float
                    now = await asyncio.wait_for(get(name), self.cfg.command_timeout_s)
                except Exception:  # noqa: BLE001 - unknown on this vehicle: set it below (or fail there)
                    now = None
                if now is not None and abs(float(now) - float(value)) < 1e-6:
                    continue
                changed.append(name)
        finally:
            par.destroy()
        if changed:
            await self._set_params(system, {k: v for k, v in params.items() if k in changed})
        return changed

    async def _set_params(self, system, params: dict) -> None:
        from mavsdk.asyncio.plugins.param import ParamAsync
        par = ParamAsync(system)
        try:
            for name, value in params.items():
                try:
                    if isinstance(value, int):
                        await asyncio.wait_for(par.set_param_int(name, value), self.cfg.command_timeout_s)
                    else:
                        await asyncio.wait_for(par.set_param_float(name, float(value)), self.cfg.command_timeout_s)
                except Exception as e:  # noqa: BLE001 - ParamError / timeout
                    raise VehicleError(VehicleStatus.POSE_SOURCE_FAILED,
                                       f"could not set {name}={value} on the vehicle ({e}); set the pose source's EKF2 "
                                       "parameters by hand (docs/vehicle.md) and pass set_ekf2_params=False") from None
        finally:
            par.destroy()

    async def _wait_estimate_follows(self, src, timeout_s: float = 15.0, stable_s: float = 3.0) -> None:
        """After switching EKF2 to external vision, wait until its position follows the source (it
        resets onto it within a few seconds) and its covariance has come down to the source's noise,
        both for stable_s in a row (PX4's own velocity check wants a few seconds after the reset)."""
        tel = self.telemetry
        align = getattr(src, "align", None)
        sigma_ok = 3.0 * getattr(src, "sigma_m", 0.003)  # EKF2 settles near 2x the source noise
        t_end = time.monotonic() + timeout_s
        t_good = None
        dz_hist: list[float] = []
        while time.monotonic() < t_end:
            await asyncio.sleep(0.1)
            good = tel.p_body_world is not None and tel.position_fresh()
            if good and align is not None:
                good = align(frames.world_to_ned(tel.p_body_world, self.cfg.T_world_home))
                off = getattr(src, "misalignment_m", None)
                q = tel.quality
                if not good and off is not None and q is not None and q.sigma_m <= sigma_ok and \
                        np.all(np.abs(off[:2]) < 0.05):
                    # EKF2 settled on the vision fix but its height origin differs (PX4 keeps the
                    # vision height as an altitude above its GPS-set origin, which can move by the GPS's
                    # vertical noise after the origin was read): a constant offset of the vehicle's
                    # local frame from the lab frame, taken into home
                    dz_hist.append(float(off[2]))
                    if len(dz_hist) >= 10 and max(dz_hist[-10:]) - min(dz_hist[-10:]) < 0.02:
                        self._shift_home_ned(np.array([0.0, 0.0, float(np.median(dz_hist[-10:]))]))
                        src.misalignment_m = None
                        return
                else:
                    dz_hist.clear()
            q = tel.quality
            good = good and tel.quality_fresh() and q.sigma_m <= sigma_ok
            if not good:
                t_good = None
            elif t_good is None:
                t_good = time.monotonic()
            elif time.monotonic() - t_good >= stable_s:
                return
        off = getattr(src, "misalignment_m", None)
        if off is not None and np.any(np.abs(off) >= 0.05):
            raise VehicleError(VehicleStatus.POSE_SOURCE_FAILED,
                               f"the vehicle's estimate does not follow the {src.name} pose source after {timeout_s:.0f} s "
                               f"(off by {np.round(off, 3).tolist()} m NED): check the EKF2 parameters (docs/vehicle.md) "
                               "and that the source's frame is the vehicle's local NED")
        # otherwise not fatal here: the quality check before arming decides, with the numbers in its message

    def _shift_home_ned(self, d_ned: np.ndarray) -> None:
        """The vehicle's local NED = lab NED + d_ned: move home by d so world positions stay lab ones."""
        T = np.array(self.cfg.T_world_home, float).copy()
        d_home_enu = np.array([d_ned[1], d_ned[0], -d_ned[2]])
        T[:3, 3] = T[:3, 3] - T[:3, :3] @ d_home_enu
        self.cfg.T_world_home = T
        self.home_shift_ned = d_ned
        self.bus.publish(PhaseEvent(phase="pose_source", detail=f"vehicle frame offset {np.round(d_ned, 3).tolist()} m "
                                                                "NED from the lab frame, taken into home"))
