"""GET /api/v1/jobs/{id}/record.mcap read back with the mcap reader: every channel, its schema, its
message count and the time range, and the contents (the scene image, P*, the path) as stored. A
planned job through the app; a flown demo job through a real `serve --demo` with the simulated
vehicle (its flight channels)."""
import base64
import json

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from .conftest import gt_pixel, wait_state

STATIC = {"/tf": "foxglove.FrameTransforms", "/scene/image": "foxglove.RawImage", "/scene/depth": "foxglove.RawImage",
          "/scene/calibration": "foxglove.CameraCalibration", "/scene/points": "foxglove.PointCloud",
          "/object/points": "foxglove.PointCloud", "/object/points_init": "foxglove.PointCloud",
          "/placement/points": "foxglove.SceneUpdate", "/plan/trajectory": "foxglove.PosesInFrame",
          "/plan/setpoints": "foxglove.PoseInFrame"}
FLIGHT = {"/flight/gripper": "foxglove.PoseInFrame", "/flight/release": "foxglove.PoseInFrame"}


def read(data: bytes):
    import io
    r = make_reader(io.BytesIO(data))
    summ = r.get_summary()
    chans = {c.topic: summ.schemas[c.schema_id] for c in summ.channels.values()}
    counts = {summ.channels[cid].topic: n for cid, n in summ.statistics.channel_message_counts.items()}
    msgs: dict[str, list] = {}
    for schema, channel, message in r.iter_messages():
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        assert json.loads(schema.data)["title"] == schema.name
        doc = json.loads(message.data)
        if channel.topic not in msgs:                  # each channel's messages fit its schema
            jsonschema.validate(doc, json.loads(schema.data))
        msgs.setdefault(channel.topic, []).append((message.log_time, doc))
    return chans, counts, msgs, summ.statistics


def check_static(chans, counts, msgs, stats, job, task):
    plan = job["result"]
    assert {t: s.name for t, s in chans.items() if t in STATIC} == STATIC
    n_traj = len(plan["trajectory"])
    assert counts == {**{t: 1 for t in STATIC}, "/plan/setpoints": n_traj, **{t: counts[t] for t in FLIGHT if t in counts}}
    t0 = int(round(job["created_at"] * 1e9))
    assert stats.message_start_time == t0
    img = msgs["/scene/image"][0][1]
    assert img["frame_id"] == "scene_camera" and img["encoding"] == "rgb8" and (img["width"], img["height"]) == (
        task.scene.width, task.scene.height)
    assert np.array_equal(np.frombuffer(base64.b64decode(img["data"]), np.uint8).reshape(task.scene.color.shape),
                          task.scene.color)
    depth = msgs["/scene/depth"][0][1]
    d = np.frombuffer(base64.b64decode(depth["data"]), "<f4").reshape(task.scene.depth_m.shape)
    assert depth["encoding"] == "32FC1" and np.array_equal(d, task.scene.depth_m)
    tf = msgs["/tf"][0][1]["transforms"][0]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "scene_camera")
    assert np.allclose([tf["translation"][k] for k in "xyz"], task.scene.T_world_cam[:3, 3])
    ents = {e["id"]: e for e in msgs["/placement/points"][0][1]["entities"]}
    p = ents["p_star"]["spheres"][0]["pose"]["position"]
    assert np.allclose([p[k] for k in "xyz"], plan["p_star_world"])
    path = msgs["/plan/trajectory"][0][1]["poses"]
    assert len(path) == n_traj and np.allclose([path[-1]["position"][k] for k in "xyz"], plan["trajectory"][-1]["p_world"])
    cloud = msgs["/scene/points"][0][1]
    assert cloud["point_stride"] == 16 and len(base64.b64decode(cloud["data"])) % 16 == 0
    return n_traj


def test_record_of_a_planned_job(client, scenes_dir):
    from pipeline.task import load_task
    gt = gt_pixel(scenes_dir / "demo-sample")
    j = client.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "click",
                                                                                 "config": {"pixel": gt}}}).json()
    j = wait_state(client, j["id"], {"awaiting_confirmation", "failed"})
    assert j["state"] == "awaiting_confirmation", j["message"]
    r = client.get(f"/api/v1/jobs/{j['id']}/record.mcap")
    assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
    chans, counts, msgs, stats = read(r.content)
    assert not set(FLIGHT) & set(chans)                           # not flown: no flight channels
    n = check_static(chans, counts, msgs, stats, j, load_task(scenes_dir / "demo-sample"))
    # unflown, the setpoints run on the plan's own clock from the job's creation
    assert stats.message_end_time == int(round((j["created_at"] + j["result"]["trajectory"][-1]["t_s"]) * 1e9))
    assert stats.message_count == sum(counts.values()) == len(STATIC) - 1 + n
    assert client.get("/api/v1/jobs/nope/record.mcap").status_code == 404


@pytest.mark.timeout(240)
def test_record_of_a_flown_demo_job(serve_factory, scenes_dir):
    from pipeline.task import load_task
    sp = serve_factory("--demo", "--no-view3d")
    c = sp.client()
    gt = gt_pixel(scenes_dir / "demo-direct-surface")
    j = c.post("/api/v1/jobs", json={"scene_id": "demo-direct-surface", "localizer": {"name": "click",
                                                                                   "config": {"pixel": gt}}}).json()
    j = wait_state(c, j["id"], "awaiting_confirmation")
    assert c.post(f"/api/v1/jobs/{j['id']}/confirm", json={"plan_revision": j["revision"]}).status_code == 202
    done = wait_state(c, j["id"], {"done", "failed", "aborted"}, timeout_s=180)
    assert done["state"] == "done", done["message"]
    flight = c.get(f"/api/v1/jobs/{j['id']}/artefacts/flight.json").json()
    chans, counts, msgs, stats = read(c.get(f"/api/v1/jobs/{j['id']}/record.mcap").content)
    check_static(chans, counts, msgs, stats, done, load_task(scenes_dir / "demo-direct-surface"))
    assert {t: chans[t].name for t in FLIGHT} == FLIGHT
    assert counts["/flight/gripper"] == len(flight["flown"]) and counts["/flight/release"] == 1
    t_fl = done["execution"]["confirmed_at"]
    first, last = msgs["/flight/gripper"][0], msgs["/flight/gripper"][-1]
    assert first[0] == int(round((t_fl + flight["flown"][0][0]) * 1e9))
    assert np.allclose([last[1]["pose"]["position"][k] for k in "xyz"], flight["flown"][-1][1:])
    assert stats.message_end_time == max(int(round((t_fl + flight["flown"][-1][0]) * 1e9)),
                                         int(round((t_fl + done["result"]["trajectory"][-1]["t_s"]) * 1e9)))
