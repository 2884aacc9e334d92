"""Go to a viewpoint on the demo (a real sim child over UDP): a goto is refused outside the fence and
moves nothing; a pending move moves nothing; its confirm flies it to within 3 cm of the target, a
capture there is taken from there, and a job cannot confirm while the move holds the vehicle."""
from __future__ import annotations

import time

import numpy as np

from pipeline.geometry import CameraIntrinsics, project_world

from .conftest import wait_state


def _body(c) -> np.ndarray:
    return np.asarray(c.get("/api/v1/vehicle").json()["p_body_world"], float)


def test_goto_outside_the_fence_is_refused_naming_the_fence_and_nothing_moves(demo):
    p0 = _body(demo)
    r = demo.post("/api/v1/vehicle/goto", json={"position_m": [float(p0[0]), float(p0[1]), 7.5]})
    assert r.status_code == 422, r.text
    fence = demo.get("/api/v1/vehicle").json()["profile"]["fence"]
    assert "geofence" in r.json()["detail"] and str(fence["max_world_m"]) in r.json()["detail"], r.json()
    assert r.json()["field"] == "position_m"
    assert demo.post("/api/v1/vehicle/goto", json={"position_m": [1.0, 2.0]}).status_code == 422
    time.sleep(1.0)
    assert np.linalg.norm(_body(demo) - p0) < 0.03
    assert demo.get("/api/v1/vehicle").json()["holder_job_id"] is None


def test_goto_moves_nothing_until_confirmed_then_flies_there_and_a_capture_is_taken_from_there(demo):
    cap0 = demo.post("/api/v1/scenes/capture", json={"name": "before the move"}).json()["scene"]
    T0 = np.asarray(cap0["T_world_cam"])
    # a job waiting for its confirm, to try while the move flies
    K = CameraIntrinsics.from_dict(cap0["intrinsics"])
    uv, _ = project_world(np.array([[1.55, 0.28, 0.762]]), K, T0)
    r = demo.post("/api/v1/scenes/capture", json={"start_job": {"localizer": {"name": "click", "config": {
        "pixel": [float(uv[0, 0]), float(uv[0, 1])]}}}})
    job = wait_state(demo, r.json()["job"]["id"], "awaiting_confirmation")

    p0 = _body(demo)
    target = p0 + np.array([0.4, -0.3, 0.2])
    r = demo.post("/api/v1/vehicle/goto", json={"position_m": target.tolist()})
    assert r.status_code == 201, r.text
    mv = r.json()
    assert mv["state"] == "pending" and mv["duration_s"] > 2.0 and np.allclose(mv["position_m"], target, atol=1e-3)
    assert demo.get("/api/v1/vehicle").json()["move"]["id"] == mv["id"]
    time.sleep(2.0)
    assert np.linalg.norm(_body(demo) - p0) < 0.03, "a pending move moved the vehicle"
    # a second goto supersedes the first: its confirm is refused
    old = mv
    mv = demo.post("/api/v1/vehicle/goto", json={"position_m": target.tolist()}).json()
    assert demo.post(f"/api/v1/vehicle/goto/{old['id']}/confirm").status_code == 409

    r = demo.post(f"/api/v1/vehicle/goto/{mv['id']}/confirm")
    assert r.status_code == 202, r.text
    assert r.json()["state"] == "flying"
    r = demo.post(f"/api/v1/jobs/{job['id']}/confirm", json={"plan_revision": job["revision"]})
    assert r.status_code == 409 and "move" in r.json()["detail"], r.text
    assert demo.post("/api/v1/vehicle/goto", json={"position_m": p0.tolist()}).status_code == 409   # held: no new move

    t_end = time.monotonic() + 60
    while (st := demo.get("/api/v1/vehicle").json())["move"]["state"] == "flying":
        assert time.monotonic() < t_end, "the move did not end"
        time.sleep(0.1)
    assert st["move"]["state"] == "done", st["move"]
    assert st["holder_job_id"] is None
    time.sleep(0.5)
    assert np.linalg.norm(_body(demo) - target) <= 0.03, (_body(demo), target)

    cap1 = demo.post("/api/v1/scenes/capture", json={"name": "after the move"})
    assert cap1.status_code == 201, cap1.text
    T1 = np.asarray(cap1.json()["scene"]["T_world_cam"])
    assert np.linalg.norm((T1[:3, 3] - T0[:3, 3]) - (target - p0)) <= 0.03
    assert np.allclose(T1[:3, :3], T0[:3, :3], atol=0.02)   # the heading kept (no yaw asked)


def test_a_flying_move_is_stopped_by_cancel_and_holds(demo):
    p0 = _body(demo)
    mv = demo.post("/api/v1/vehicle/goto", json={"position_m": (p0 + [1.5, 0.0, 0.0]).tolist(), "yaw_deg": 20.0}).json()
    assert demo.post(f"/api/v1/vehicle/goto/{mv['id']}/confirm").status_code == 202
    time.sleep(2.5)
    assert demo.post(f"/api/v1/vehicle/goto/{mv['id']}/cancel").status_code == 200
    t_end = time.monotonic() + 30
    while (m := demo.get("/api/v1/vehicle").json()["move"])["state"] == "flying":
        assert time.monotonic() < t_end
        time.sleep(0.1)
    assert m["state"] == "aborted", m
    p_stop = _body(demo)
    assert 0.05 < p_stop[0] - p0[0] < 1.3   # stopped on the way, not at the target
    assert demo.get("/api/v1/vehicle").json()["flight_mode"] in ("HOLD", "LOITER", "POSCTL")


def test_goto_without_a_vehicle_is_409_and_an_unknown_move_cannot_be_confirmed(client):
    r = client.post("/api/v1/vehicle/goto", json={"position_m": [0.0, 0.0, 2.0]})
    assert r.status_code == 409 and "no vehicle" in r.json()["detail"], r.text
    assert client.post("/api/v1/vehicle/goto/abc/confirm").status_code == 409
    assert client.get("/api/v1/vehicle/goto/abc").status_code == 404
    assert client.get("/api/v1/vehicle").json()["move"] is None
    assert client.post("/api/v1/vehicle/goto", json={"position_m": [0.0, 0.0]}).status_code == 422
