"""A recording as the console's camera (`camera_recording`): recordings written by the tests'
helpers from the real RGB-D frames with a known moving trajectory; GET /camera says it is a
recording with its duration and current time, the preview and the capture take `at_s`, and the
stored scene has that frame's colour, the trajectory's T_world_cam at its time (1 mm / 0.1 deg),
its source and time. A time outside the recording, or `at_s` on a live camera, is a 422."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.pose_stream import rotation_angle_deg

from ..vehicle.camera import recordings as R
from ..vehicle.camera.test_recorded import PROFILE, T0


@pytest.fixture(scope="module")
def scene(rgbd_real):
    return R.real_scene(rgbd_real)


def _check_capture(c, scene, i: int, body: dict) -> dict:
    r = c.post("/api/v1/scenes/capture", json=body)
    assert r.status_code == 201, r.text
    s = r.json()["scene"]
    assert s["source"] == "capture" and s["camera"] == "recording"
    rec = s["recording"]
    assert abs(rec["t_s"] - scene.colour_t[i]) < 2e-6
    assert rec["at_s"] == pytest.approx(scene.colour_t[i] - scene.colour_t[0], abs=1e-5)
    png = c.get(s["images"]["color"]).content
    colour = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(colour, scene.colours[i])
    T, T_true = np.asarray(s["T_world_cam"]), R.T_world_cam(scene.colour_t[i] - T0)
    assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 1e-3
    assert rotation_angle_deg(T[:3, :3], T_true[:3, :3]) < 0.1
    return s


def test_a_tum_recording_is_scrubbed_and_captured_with_its_own_poses(client_factory, scene, tmp_path):
    tum = R.write_tum(tmp_path / "tum", scene)
    c = client_factory(camera_recording=tum, camera_intrinsics=R.write_intrinsics(tmp_path / "intr.json", scene))
    st = c.get("/api/v1/camera").json()
    assert st["configured"] and st["source"] == "recording" and st["recording_kind"] == "tum"
    assert st["duration_s"] == pytest.approx(scene.colour_t[-1] - scene.colour_t[0], abs=1e-5)
    assert st["at_s"] == 0.0
    at3 = scene.colour_t[3] - scene.colour_t[0]
    r = c.get(st["preview"], params={"at_s": at3 + 0.004})   # the nearest frame: 3
    assert r.status_code == 200 and r.content[:3] == b"\xff\xd8\xff"
    assert c.get("/api/v1/camera").json()["at_s"] == pytest.approx(at3, abs=1e-5)
    s = _check_capture(c, scene, 4, {"at_s": scene.colour_t[4] - scene.colour_t[0] - 0.003})
    assert s["T_world_body"] is None             # TUM gives the camera's own pose
    assert s["label"].startswith("Recording ")
    _check_capture(c, scene, 4, {})              # no at_s: the current time (the last one taken)
    for bad in (-1.0, st["duration_s"] + 1.0):
        for r in (c.get(st["preview"], params={"at_s": bad}), c.post("/api/v1/scenes/capture", json={"at_s": bad})):
            assert r.status_code == 422, r.text
            p = r.json()
            assert p["type"] == "outside_recording" and p["field"] == "at_s" and "0 to" in p["detail"]


def test_a_bag_with_body_poses_takes_the_profile_extrinsics(client_factory, scene, tmp_path):
    mcap = R.write_mcap(tmp_path / "rec.mcap", scene, "px4")
    c = client_factory(camera_recording=mcap, vehicle_profile=PROFILE)
    assert c.get("/api/v1/camera").json()["recording_kind"] == "mcap"
    s = _check_capture(c, scene, 2, {"at_s": scene.colour_t[2] - scene.colour_t[0]})
    T_wb = np.asarray(s["T_world_body"])
    assert np.allclose(T_wb, R.T_world_body(scene.colour_t[2] - T0), atol=1e-3)
    assert s["recording"]["pose_frame"] == "body"


def test_at_s_on_a_live_camera_is_refused(client):
    for r in (client.get("/api/v1/camera/preview.jpg", params={"at_s": 1.0}),
              client.post("/api/v1/scenes/capture", json={"at_s": 1.0})):
        assert r.status_code == 422 and r.json()["type"] == "invalid_input" and r.json()["field"] == "at_s"


def test_serve_refuses_a_recording_it_cannot_play_before_starting(tmp_path, capsys):
    from cli import main
    rc = main(["serve", "--camera-recording", str(tmp_path / "missing.bag"), "--data", str(tmp_path / "data")])
    err = capsys.readouterr().err
    assert rc == 2 and "--camera-recording" in err and "does not exist" in err
