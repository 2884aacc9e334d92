"""Raw MAVLink through MAVSDK's MavlinkDirect plugin: subscriptions, message intervals and commands
whose acknowledgement this project handles itself.

Why: MAVSDK 4.1's `Gripper.release()` returns on PX4's first `IN_PROGRESS` ack and the process dies
in libcmavsdk when the final `ACCEPTED` arrives (the class of bug in mavlink/MAVSDK issue 2319: a
command callback called again after IN_PROGRESS). Here a command is a COMMAND_LONG we send and the
COMMAND_ACKs are messages we read: `IN_PROGRESS` stops the resends and keeps waiting, `ACCEPTED`
ends it, any other result is a typed failure, silence is a timeout.
"""
from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import dataclass
from typing import Any, Callable

from .mavsdk_sync import sync_plugin
from .px4 import (GRIPPER_ACTION_GRAB, GRIPPER_ACTION_RELEASE, MAV_CMD_DO_GRIPPER,  # noqa: F401 - re-exported
                  MAV_CMD_SET_MESSAGE_INTERVAL, MAV_RESULT, MSG_ID, RESULT_ACCEPTED, RESULT_IN_PROGRESS)


class CommandFailed(Exception):
    """A command the vehicle refused (result name in .result) or never answered (.result == 'TIMEOUT')."""

    def __init__(self, command: int, result: str, detail: str = ""):
        super().__init__(f"command {command}: {result}{(' - ' + detail) if detail else ''}")
        self.command, self.result = command, result


@dataclass
class CommandOutcome:
    command: int
    result: str              # "ACCEPTED"
    t_sent_s: float          # time.monotonic() of the first send
    t_in_progress_s: float | None
    t_accepted_s: float      # when the final ACCEPTED ack arrived: the instant the vehicle did it


class MavLink:
    """One MavlinkDirect instance on a connected MAVSDK system. Use from one asyncio loop."""

    def __init__(self, system, target_system: int, target_component: int = 1):
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        self._md = MavlinkDirectAsync(system)
        self.target_system, self.target_component = target_system, target_component
        self._acks: dict[int, asyncio.Queue] = {}
        self._tasks: list[asyncio.Task] = []
        self._sync_subs: list = []
        self._tasks.append(asyncio.create_task(self._ack_reader()))

    # ------------------------------------------------------------ messages in
    def watch(self, name: str, on_message: Callable[[dict], Any]) -> None:
        """Call on_message(fields) for every `name` message, on the loop, until close()."""
        async def reader():
            async for m in self._md.subscribe_message(name):
                try:
                    f = json.loads(m.fields_json)
                except ValueError:
                    continue
                f["_system_id"] = m.system_id
                f["_t_rx_s"] = time.monotonic()
                on_message(f)
        self._tasks.append(asyncio.create_task(reader()))

    def watch_in_mavsdk_thread(self, name: str, on_message: Callable[[dict], Any]) -> None:
        """Like watch(), but on_message runs on MAVSDK's callback thread as the message arrives:
        no hop through the event loop (whose latency a loaded host stretches to tens of ms). Keep
        on_message short and thread-safe."""
        def cb(m, _ud):
            try:
                f = json.loads(m.fields_json)
            except ValueError:
                return
            f["_system_id"] = m.system_id
            f["_t_rx_s"] = time.monotonic()
            on_message(f)
        self._sync_subs.append(sync_plugin(self._md).subscribe_message(name, cb))

    async def _ack_reader(self) -> None:
        async for m in self._md.subscribe_message("COMMAND_ACK"):
            try:
                f = json.loads(m.fields_json)
            except ValueError:
                continue
            q = self._acks.get(int(f.get("command", -1)))
            if q is not None:
                q.put_nowait((time.monotonic(), int(f.get("result", -1))))

    # ------------------------------------------------------------ messages out
    async def send(self, name: str, fields: dict) -> None:
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage
        await self._md.send_message(MavlinkMessage(name, 0, 0, self.target_system, self.target_component,
                                                   json.dumps(fields)))

    def send_now(self, name: str, fields: dict) -> None:
        """send() without the event loop: for MAVSDK's callback thread (a pose forwarded the moment
        the truth arrives)."""
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage
        sync_plugin(self._md).send_message(MavlinkMessage(name, 0, 0, self.target_system, self.target_component,
                                                          json.dumps(fields)))

    async def command_long(self, command: int, params=(), timeout_s: float = 5.0, resend_s: float = 0.5,
                           max_sends: int = 4) -> CommandOutcome:
        """Send COMMAND_LONG and wait for its final ack. Resent every resend_s (confirmation counts up)
        until any ack comes; after IN_PROGRESS only the final ack is awaited, until timeout_s."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        q: asyncio.Queue = asyncio.Queue()
        if command in self._acks:
            raise RuntimeError(f"command {command} already in flight")
        self._acks[command] = q
        t_sent = time.monotonic()
        t_end = t_sent + timeout_s
        t_prog = None
        sends = 0
        try:
            while True:
                if t_prog is None and sends < max_sends:
                    await self.send("COMMAND_LONG", {
                        "target_system": self.target_system, "target_component": self.target_component,
                        "command": command, "confirmation": sends,
                        **{f"param{i + 1}": v for i, v in enumerate(p)}})
                    sends += 1
                wait = t_end - time.monotonic()
                if t_prog is None and sends < max_sends:
                    wait = min(wait, resend_s)
                if wait <= 0:
                    raise CommandFailed(command, "TIMEOUT", f"no final ack in {timeout_s:.1f} s"
                                        + (" after IN_PROGRESS" if t_prog is not None else ""))
                try:
                    t_ack, res = await asyncio.wait_for(q.get(), wait)
                except asyncio.TimeoutError:
                    continue
                if res == RESULT_IN_PROGRESS:
                    t_prog = t_prog or t_ack
                    continue
                if res == RESULT_ACCEPTED:
                    return CommandOutcome(command, "ACCEPTED", t_sent, t_prog, t_ack)
                raise CommandFailed(command, MAV_RESULT.get(res, str(res)))
        finally:
            self._acks.pop(command, None)

    async def set_message_interval(self, name: str, rate_hz: float) -> None:
        """Ask for a message stream on this link; best effort (acked, but a refusal is not fatal)."""
        interval_us = -1 if rate_hz <= 0 else int(1e6 / rate_hz)
        try:
            await self.command_long(MAV_CMD_SET_MESSAGE_INTERVAL, (MSG_ID[name], interval_us), timeout_s=2.0)
        except CommandFailed:
            pass

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        for h in self._sync_subs:
            try:
                sync_plugin(self._md).unsubscribe_message(h)
            except Exception:  # noqa: BLE001 - already gone with the plugin
                pass
        self._sync_subs.clear()
        self._md.destroy()


def cov_diag(cov21) -> tuple[float, float, float] | None:
    """x, y, z variances from a MAVLink 21-entry upper-triangle pose covariance (NaN/None -> None)."""
    if not cov21 or len(cov21) < 12:
        return None
    v = [cov21[0], cov21[6], cov21[11]]
    if any(x is None or not math.isfinite(x) for x in v):
        return None
    return float(v[0]), float(v[1]), float(v[2])
