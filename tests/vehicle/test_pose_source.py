"""Pose sources against the simulated vehicle over UDP: udp-pose (a mocap/VIO bridge's datagrams)
forwarded to the vehicle through MAVSDK's Mocap plugin; registry errors; frame helpers."""
from __future__ import annotations

import asyncio
import json
import socket

import numpy as np
import pytest

from vehicle.pose import PoseSourceError, available, make
from vehicle.pose.base import geodetic_to_ned, quat_to_euler
from vehicle.status import VehicleStatus

pytestmark = pytest.mark.timeout(60)


def test_registry_names_and_unknown_source():
    assert {"vehicle", "sitl-truth", "udp-pose"} <= set(available())
    with pytest.raises(PoseSourceError, match="available"):
        make("vicon-magic")


def test_geodetic_to_ned_matches_metres_and_euler():
    n, e, d = geodetic_to_ned(47.397742 + 1e-5, 8.545594, 489.4 - 1.0, 47.397742, 8.545594, 489.4)
    assert n == pytest.approx(1.1119, abs=1e-3) and abs(e) < 1e-9 and d == pytest.approx(1.0)
    n, e, _ = geodetic_to_ned(47.397742, 8.545594 + 1e-5, 489.4, 47.397742, 8.545594, 489.4)
    assert e == pytest.approx(1.1119 * np.cos(np.radians(47.397742)), abs=1e-3)
    c, s = np.cos(0.25), np.sin(0.25)  # 0.5 rad yaw
    assert quat_to_euler((c, 0.0, 0.0, s)) == pytest.approx((0.0, 0.0, 0.5))


async def test_udp_pose_forwards_bridge_datagrams_to_the_vehicle(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    stop = asyncio.Event()

    async def bridge():  # a mocap bridge at 50 Hz: the vehicle's hover pose in the lab frame (NED)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            while not stop.is_set():
                tx.sendto(json.dumps({"p_ned": [0.0, 0.0, -2.35], "rpy": [0.0, 0.0, 0.0]}).encode(), ("127.0.0.1", port))
                await asyncio.sleep(0.02)

    b = asyncio.create_task(bridge())
    try:
        ex = await executor_factory(sim_factory.port, pose_source="udp-pose", pose_source_options={"port": port},
                                    set_ekf2_params=False)  # the simulated vehicle has no parameters
        await asyncio.sleep(1.0)
        st = ex.pose_source.stats()
        assert st["source"] == "udp-pose" and st["poses_sent"] >= 40 and st["errors"] == 0, st
    finally:
        stop.set()
        await b
    sim.stop()
    vis = sim.event("vision")
    assert vis is not None and vis["p_ned"] == pytest.approx([0.0, 0.0, -2.35], abs=1e-4)


async def test_udp_pose_without_a_bridge_says_what_to_check(sim_factory):
    from vehicle.executor import Executor, ExecutorConfig
    from vehicle.safety import VehicleError
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sim_factory("--start", "hover")
    ex = Executor(ExecutorConfig(connection_url=f"udpin://127.0.0.1:{sim_factory.port}", pose_source="udp-pose",
                                 pose_source_options={"port": port}, set_ekf2_params=False))
    try:
        with pytest.raises(VehicleError) as e:
            await ex.connect()
        assert e.value.vehicle_status == VehicleStatus.POSE_SOURCE_FAILED
        assert "bridge running" in e.value.message
    finally:
        await ex.close()


async def test_sitl_truth_on_a_vehicle_without_sih_refuses_with_the_alternative(sim_factory):
    from vehicle.executor import Executor, ExecutorConfig
    from vehicle.safety import VehicleError
    sim_factory("--start", "landed")
    ex = Executor(ExecutorConfig(connection_url=f"udpin://127.0.0.1:{sim_factory.port}", pose_source="sitl-truth"))
    try:
        with pytest.raises(VehicleError) as e:
            await ex.connect()
        assert e.value.vehicle_status == VehicleStatus.POSE_SOURCE_FAILED
        assert "SIH" in e.value.message and "udp-pose" in e.value.message
    finally:
        await ex.close()
