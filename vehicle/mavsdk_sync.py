"""The one place the project reaches under MAVSDK's asyncio wrappers (mavsdk 4.1.0).

Why: three callers must call MAVSDK synchronously from a thread that runs no event loop - the
setpoint streamer thread (a 20 Hz send on its own deadline), and MAVSDK's callback thread (a pose
forwarded, a message read the moment it arrives). The asyncio wrappers only offer `async` methods
that hop through the default thread pool (`run_in_executor`), and mavsdk 4.1 has no public accessor
for the synchronous object underneath. The offboard setter must also be called on the *same* plugin
instance whose `start()` checks that a setpoint is set (MAVSDK keeps that state per instance), so a
second, public synchronous plugin would not do. Checked against mavsdk 4.1.0: if a later release
exposes these, change it here only.
"""
from __future__ import annotations


def sync_plugin(async_plugin):
    """The synchronous plugin (mavsdk.plugins.*) an asyncio plugin (mavsdk.asyncio.plugins.*) wraps."""
    return async_plugin._plugin


def sync_system(system):
    """The synchronous mavsdk.System an asyncio System wraps (to build a synchronous plugin on it)."""
    return system._system
