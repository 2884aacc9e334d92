"""The console's camera over its API, on the demo's simulated vehicle (a real sim child process
with its camera over 127.0.0.1 TCP, MAVLink over UDP): a capture's pose against the simulator's
truth, the capture as a scene, the refusals, and a placement checked by looking."""
from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest

from pipeline.geometry import CameraIntrinsics, project_world
from pipeline.pose_stream import rotation_angle_deg

from .conftest import wait_state


def _keep_frames(c) -> list:
    """The camera's frames as the console reads them (their meta has the simulator's truth)."""
    cam = c.app.state.console.camera
    kept, grab = [], cam.grab
    cam.grab = lambda *a, **k: kept.append(grab(*a, **k)) or kept[-1]
    return kept


def test_a_capture_is_placed_by_the_vehicle_pose_stream_within_5_mm_and_half_a_degree(demo):
    kept = _keep_frames(demo)
    for _ in range(3):
        r = demo.post("/api/v1/scenes/capture", json={})
        assert r.status_code == 201, r.text
        scene = r.json()["scene"]
        truth = np.asarray(kept[-1].meta["truth"]["T_world_cam"])
        T = np.asarray(scene["T_world_cam"])
        assert np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 0.005
        assert rotation_angle_deg(T[:3, :3], truth[:3, :3]) < 0.5
        # what the scene says of itself: a capture, when, from where, and how to read its depth PNG
        d = demo.get(f"/api/v1/scenes/{scene['id']}").json()
        assert d["source"] == "capture" and d["camera"] == "sim" and d["depth_scale"] == 1000.0
        assert abs(d["captured_at"] - time.time()) < 30
        T_wb = np.asarray(d["T_world_body"])
        T_body_cam = np.asarray(demo.get("/api/v1/camera").json()["T_body_cam"])
        assert np.allclose(T_wb @ T_body_cam, T, atol=1e-5)
        assert d["has_object"] and d["instruction"] == "place the battery in the red bin"   # the demo's held object
    listed = {s["id"]: s for s in demo.get("/api/v1/scenes").json()["scenes"]}
    assert listed[scene["id"]]["source"] == "capture" and listed["demo-sample"]["source"] == "file"
    assert listed["demo-sample"]["depth_scale"] == 1000.0 and listed["demo-sample"]["captured_at"] is None


def test_status_and_preview(demo):
    st = demo.get("/api/v1/camera").json()
    assert st["configured"] and st["id"] == "sim" and st["preview"] == "/api/v1/camera/preview.jpg"
    r = demo.get(st["preview"])
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg" and r.content[:3] == b"\xff\xd8\xff"
    n = demo.get("/api/v1/camera").json()["frames"]
    demo.get(st["preview"])   # within its age: the cached frame, no new render
    assert demo.get("/api/v1/camera").json()["frames"] == n


def test_capture_refusals_are_problem_details(client_factory, demo):
    from vehicle.camera.pose_buffer import PoseBuffer
    plain = client_factory()   # no vehicle profile: no camera
    r = plain.post("/api/v1/scenes/capture", json={})
    assert r.status_code == 409 and r.json()["type"] == "no_camera" and "[camera]" in r.json()["detail"]
    assert plain.get("/api/v1/camera").json()["configured"] is False
    cam = demo.app.state.console.camera
    poses = cam.poses
    cam.poses = PoseBuffer()   # no pose has arrived in this buffer: the frame cannot be placed
    r = demo.post("/api/v1/scenes/capture", json={})
    assert r.status_code == 422 and r.json()["type"] == "outside_stream" and r.json()["field"] == "pose"
    cam.poses = poses
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        dead = s.getsockname()[1]
    real = cam.options["port"]
    cam.attach(port=dead)   # nothing listens there
    r = demo.post("/api/v1/scenes/capture", json={})
    assert r.status_code == 503 and r.json()["type"] == "camera_unreachable"
    cam.attach(port=real)
    assert demo.post("/api/v1/scenes/capture", json={}).status_code == 201


def test_capture_with_a_job_then_the_flight_is_checked_by_looking(demo):
    """Capture + start_job (Click at the red bin), confirm: the plan comes back to the viewpoint,
    the check after the flight sees the object within 2 cm of P* and within 1 cm of where the
    simulator put it; a second capture shows it."""
    cap = demo.post("/api/v1/scenes/capture", json={"name": "bin view"}).json()
    K, T = CameraIntrinsics.from_dict(cap["scene"]["intrinsics"]), np.asarray(cap["scene"]["T_world_cam"])
    uv, _ = project_world(np.array([[1.55, 0.28, 0.762]]), K, T)
    r = demo.post("/api/v1/scenes/capture", json={"start_job": {"localizer": {"name": "click", "config": {
        "pixel": [float(uv[0, 0]), float(uv[0, 1])]}}}})
    assert r.status_code == 201 and r.json()["job"] is not None
    job = wait_state(demo, r.json()["job"]["id"], "awaiting_confirmation")
    assert job["result"]["plan"]["returns_to_start"] is True
    assert job["result"]["trajectory"][-1]["phase"] == "retract"
    demo.post(f"/api/v1/jobs/{job['id']}/confirm", json={"plan_revision": job["revision"]})
    job = wait_state(demo, job["id"], ("done", "failed", "aborted"), timeout_s=90)
    assert job["state"] == "done", job["message"]
    v = job["execution"]["verification"]
    assert v["seen"] and v["checked"] and v["before"] == "preflight", v
    assert v["error_m"] <= 0.02
    said = re.fullmatch(r"placed object seen (\d+\.\d) cm from P\*", v["message"])
    # the message rounds the unrounded error (0.00648 -> 0.6), error_m is kept to 0.1 mm (0.0065)
    assert said and abs(float(said.group(1)) - v["error_m"] * 100) <= 0.051, v
    data = demo.app.state.console.settings.data_dir
    rest = [json.loads(x) for x in (data / "sim-events.jsonl").read_text().splitlines() if '"released"' in x][-1]
    assert np.linalg.norm(np.asarray(v["p_seen_world"]) - rest["rest_p_world"]) <= 0.01
    for name in ("verify-before.png", "verify-after.png"):
        assert demo.get(f"/api/v1/jobs/{job['id']}/artefacts/{name}").status_code == 200
    # the world changed: the next capture shows the object where it came to rest
    kept = _keep_frames(demo)
    again = demo.post("/api/v1/scenes/capture", json={}).json()["scene"]
    T2 = np.asarray(again["T_world_cam"])
    top = np.asarray(rest["rest_p_world"]) + [0, 0, 0.035]
    uv, z = project_world(top[None], K, T2)
    u, vv = int(round(uv[0, 0])), int(round(uv[0, 1]))
    depth = kept[-1].depth_m[vv - 1:vv + 2, u - 1:u + 2]
    assert np.nanmedian(depth[depth > 0]) == pytest.approx(z[0], abs=0.02)   # the box's top, not the bin floor
