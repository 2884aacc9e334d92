"""A captured frame placed with the vehicle's own pose stream, end to end: the simulated vehicle
(`python -m vehicle.sim --camera`, a subprocess) over real UDP with MAVSDK, its ODOMETRY read as the
console reads it (the raw link), frames over the camera's TCP port. The scene's T_world_cam must
match the simulator's true camera pose at the exposure: 5 mm / 0.5 deg hovering, 2 cm at 0.5 m/s."""
import asyncio
import json
from contextlib import asynccontextmanager

import numpy as np
import pytest

from pipeline.pose_stream import rotation_angle_deg
from vehicle.camera.pose_buffer import PoseBuffer
from vehicle.camera.scene import capture_scene
from vehicle.camera.sim import SimCamera

pytestmark = pytest.mark.timeout(60)


def errors(scene, frame):
    T_true = np.asarray(frame.meta["truth"]["T_world_cam"])
    T = scene.frame.T_world_cam
    return float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])), rotation_angle_deg(T[:3, :3], T_true[:3, :3])


class Keep:
    """The source, remembering the last frame (its meta holds the simulator's truth to compare with)."""

    def __init__(self, cam):
        self.cam, self.frame = cam, None

    def grab(self, timeout_s):
        self.frame = self.cam.grab(timeout_s)
        return self.frame


@asynccontextmanager
async def sim_link(sim, buf: PoseBuffer | None = None):
    """(system, link) of MAVSDK on the sim's port, its ODOMETRY fed to `buf` as the console reads it."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    from vehicle.link import MavLink
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{sim.port}")
        system = await m.first_autopilot(timeout_s=10.0)
        assert system is not None, "no autopilot heard"
        link = MavLink(system, target_system=await system.get_system_id())
        if buf is not None:
            link.watch("ODOMETRY", buf.on_odometry)
        try:
            yield system, link
        finally:
            await link.close()


async def capture(cam, buf, T_body_cam):
    src = Keep(cam)
    scene = await asyncio.to_thread(capture_scene, src, buf, T_body_cam, grab_timeout_s=5.0, pose_wait_s=1.0)
    return src.frame, scene


async def test_captured_pose_matches_the_true_camera_pose_hovering_and_moving(sim_factory):
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw, VelocityNedYaw

    sim = sim_factory("--start", "hover", "--camera")
    cam_ev = sim.event("camera")
    T_body_cam = np.asarray(cam_ev["T_body_cam"])   # the profile's extrinsics in the field; the sim's here
    buf = PoseBuffer()
    async with sim_link(sim, buf) as (system, _):
        cam = SimCamera(cam_ev["port"])
        try:
            await asyncio.to_thread(buf.wait_covering, 0.0, 5.0)
            hover = [await capture(cam, buf, T_body_cam) for _ in range(4)]
            for frame, scene in hover:
                dp, da = errors(scene, frame)
                assert dp < 0.005 and da < 0.5, (dp, da)
                assert scene.lookup.held_s == 0.0   # bracketed by two poses, not held
                # the camera renders in its own process: the 50 Hz stream keeps flowing (it stalled ~90 ms in-process)
                assert scene.lookup.t_after_s - scene.lookup.t_before_s < 0.25   # neighbouring poses (50 Hz; gaps under load)

            # fly east at 0.5 m/s (position + velocity setpoints, as the executor streams them)
            off = OffboardAsync(system)
            z = -2.35
            await off.set_position_velocity_ned(PositionNedYaw(0.0, 0.0, z, 0.0), VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await off.start()
            loop = asyncio.get_running_loop()
            t0 = loop.time()

            async def stream():
                while True:
                    e = 0.5 * (loop.time() - t0)
                    await off.set_position_velocity_ned(PositionNedYaw(0.0, e, z, 0.0), VelocityNedYaw(0.0, 0.5, 0.0, 0.0))
                    await asyncio.sleep(0.05)
            task = asyncio.create_task(stream())
            try:
                await asyncio.sleep(2.5)   # the cascaded controller settles on the ramp
                moving = [await capture(cam, buf, T_body_cam) for _ in range(4)]
            finally:
                task.cancel()
            (f0, _), (f1, _) = moving[0], moving[-1]
            v = (np.asarray(f1.meta["truth"]["T_world_body"])[:3, 3] - np.asarray(f0.meta["truth"]["T_world_body"])[:3, 3]) \
                / (f1.t_s - f0.t_s)
            assert v[0] == pytest.approx(0.5, abs=0.1), v   # it really moves at ~0.5 m/s (east = world +x)
            for frame, scene in moving:
                dp, da = errors(scene, frame)
                assert dp < 0.02 and da < 0.5, (dp, da)
            print(json.dumps({"hover": [errors(s, f) for f, s in hover], "moving": [errors(s, f) for f, s in moving],
                              "v_world": v.round(3).tolist()}))
        finally:
            cam.close()


async def test_the_capture_follows_the_reported_estimate_not_the_simulators_truth(sim_factory):
    sim = sim_factory("--start", "hover", "--camera", "--camera-noise", "none", "--estimate-noise", "0.3")
    cam_ev = sim.event("camera")
    buf = PoseBuffer()
    async with sim_link(sim, buf):
        with SimCamera(cam_ev["port"]) as cam:
            await asyncio.to_thread(buf.wait_covering, 0.0, 5.0)
            await asyncio.sleep(1.0)  # the estimate's error walks away from zero (tau 2 s)
            frame, scene = await capture(cam, buf, np.asarray(cam_ev["T_body_cam"]))
            dp, _ = errors(scene, frame)
            assert dp > 0.01, dp   # a 0.3 m-sigma estimate: the scene is where the vehicle thinks it is


async def test_a_released_object_appears_in_the_next_frame(sim_factory):
    """Over the wire: DO_GRIPPER release over MAVLink, the drop rests on the floor under the vehicle
    and the camera process (fed the release) shows it in the next frame."""
    from vehicle.link import GRIPPER_ACTION_RELEASE, MAV_CMD_DO_GRIPPER
    down = [0, -1, 0, 0, -1, 0, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]   # at the body centre, looking straight down
    sim = sim_factory("--start", "hover", "--camera", "--camera-noise", "none", "--gripper-delay", "0.1",
                      "--camera-T-body-cam", *map(str, down))
    with SimCamera(sim.event("camera")["port"]) as cam:
        before = cam.grab()
        async with sim_link(sim) as (_, link):
            await link.command_long(MAV_CMD_DO_GRIPPER, (1, GRIPPER_ACTION_RELEASE), timeout_s=5.0)
        rest = sim.event("released")["rest_p_world"]
        after = cam.grab()
    assert rest[2] == pytest.approx(0.0, abs=1e-6)   # hovering at home: onto the floor
    c = (slice(230, 250), slice(310, 330))            # the image centre: straight below the body
    z_cam = np.asarray(after.meta["truth"]["T_world_cam"])[2, 3]
    assert np.median(before.depth_m[c]) == pytest.approx(z_cam, abs=0.01)
    assert np.median(after.depth_m[c]) == pytest.approx(z_cam - 0.035, abs=0.01)   # the box's top
