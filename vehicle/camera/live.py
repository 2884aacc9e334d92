"""One frame from a live camera (`sim`, `realsense[:SERIAL]`) placed with the vehicle's own pose
stream: its MAVLink ODOMETRY (the profile's connection, or a given MAVSDK URL) into a PoseBuffer,
then capture_scene (scene.py) with the profile's T_body_cam. The I/O edge of `aermani-place capture`
for live sources; the camera is opened first so a missing device fails before any link is made."""
from __future__ import annotations

import asyncio

import numpy as np

from .base import CameraError


def open_live_camera(source: str, sim_port: int | None = None):
    name, _, arg = source.partition(":")
    if name == "sim":
        if sim_port is None:
            raise CameraError("sim: pass --sim-port PORT, the port in the `camera` event of "
                              "`python -m vehicle.sim --camera`")
        from .sim import SimCamera
        return SimCamera(port=sim_port)
    if name == "realsense":
        from .realsense import RealSenseCamera
        return RealSenseCamera(serial=arg or None)
    raise CameraError(f"{source!r} is not a live camera (sim, realsense[:SERIAL])")


def capture_live(source: str, profile: str | None, sim_port: int | None = None, mavlink_url: str | None = None,
                 link_timeout_s: float = 10.0):
    """A CapturedFrame (recorded/base.py) of one live frame."""
    from vehicle import frames
    from vehicle.profile import default_profile, load_profile

    from .recorded.base import CapturedFrame
    cam = open_live_camera(source, sim_port)
    try:
        p = load_profile(profile) if profile else default_profile()
        if p.camera is None:
            raise CameraError(f"vehicle profile {p.name!r} has no [camera] section: its T_body_cam places the "
                              "camera on the vehicle (--profile FILE with one)")
        url = mavlink_url or p.connection.url
        T_wh = frames.home_pose(p.frame.home_world_m, p.frame.home_yaw_deg)
        scene = asyncio.run(_with_pose_stream(cam, url, T_wh, p.camera.T(), link_timeout_s))
    finally:
        cam.close()
    f = scene.frame
    report = {"source": source, "kind": "live", "topics": {"colour": cam.name, "depth": cam.name,
                                                          "pose": f"ODOMETRY via {url}"},
              "pose_frame": "body", "t_s": scene.t_s, "at_s": 0.0, "skew_ms": 0.0, "registered": False,
              "pose_lookup": {"t_before_s": scene.lookup.t_before_s, "t_after_s": scene.lookup.t_after_s,
                              "held_s": scene.lookup.held_s}}
    return CapturedFrame(f.color, np.asarray(f.depth_m, np.float32), None, f.intrinsics, np.asarray(f.T_world_cam),
                         scene.t_s, 0.0, False, report)


async def _with_pose_stream(cam, url: str, T_world_home, T_body_cam, timeout_s: float):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    from vehicle.link import MavLink

    from .pose_buffer import PoseBuffer
    from .scene import capture_scene
    buf = PoseBuffer(T_world_home=T_world_home)
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
        await m.add_any_connection(url)
        system = await m.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise CameraError(f"no vehicle heard on {url} within {timeout_s:.0f} s: its pose stream places the camera "
                              "(start the vehicle, or pass --mavlink URL)")
        link = MavLink(system, target_system=await system.get_system_id())
        link.watch("ODOMETRY", buf.on_odometry)
        try:
            # a frame exposed before the first pose arrived has none before it to interpolate from
            t_end = asyncio.get_running_loop().time() + timeout_s
            while not buf.samples():
                if asyncio.get_running_loop().time() > t_end:
                    raise CameraError(f"the vehicle on {url} sends no ODOMETRY: its pose places the camera "
                                      "(is its pose stream enabled?)")
                await asyncio.sleep(0.02)
            return await asyncio.to_thread(capture_scene, cam, buf, T_body_cam, grab_timeout_s=5.0, pose_wait_s=1.0)
        finally:
            await link.close()
