"""The REST API through the ASGI app: every route, the job lifecycle, refusals, uploads, auth."""
from __future__ import annotations

import io
import json
import shutil
import zipfile

import cv2
import numpy as np
import pytest

from .conftest import TOKEN, gt_pixel, wait_state


def png(arr: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", arr)
    assert ok
    return buf.tobytes()


# ---------------------------------------------------------------------------------------------- scenes
def test_scene_library_list_get_images(client):
    scenes = client.get("/api/v1/scenes").json()["scenes"]
    ids = {s["id"] for s in scenes}
    assert {"demo-sample", "demo-direct-surface", "demo-relative-positioning", "demo-semantic-disambiguation",
            "demo-variable-texture", "demo-no-dot"} <= ids
    s = next(x for x in scenes if x["id"] == "demo-direct-surface")
    assert (s["width"], s["height"]) == (1280, 720) and s["has_edit"] and s["category"] == "direct_surface"
    d = client.get("/api/v1/scenes/demo-sample").json()
    assert d["intrinsics"]["width"] == 640 and len(d["T_world_cam"]) == 4
    for name, url in d["images"].items():
        r = client.get(url)
        assert r.status_code == 200 and r.headers["content-type"] == "image/png", name
        img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
        assert img is not None, name
        if name in ("color", "depth"):
            assert img.shape[:2] == (480, 640), name
        elif name == "edited":
            assert img.shape[:2] == (896, 1200)   # kept at the editor's own output size
    depth = cv2.imdecode(np.frombuffer(client.get(d["images"]["depth"]).content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16


@pytest.mark.parametrize("sid", ["../etc", "..", "a/b", "%2e%2e", "x" * 200, "nope"])
def test_scene_ids_cannot_escape_or_be_unknown(client, sid):
    r = client.get(f"/api/v1/scenes/{sid}")
    assert r.status_code == 404
    assert "traceback" not in r.text.lower()


def _parts(scenes_dir, sid="demo-sample"):
    doc = json.loads((scenes_dir / sid / "task.json").read_text())
    rd = lambda n: (scenes_dir / sid / n).read_bytes()  # noqa: E731
    files = {"scene_color": ("c.png", rd(doc["scene"]["color"]), "image/png"),
             "scene_depth": ("d.png", rd(doc["scene"]["depth"]), "image/png")}
    data = {"depth_scale": str(doc["scene"]["depth_scale"]), "intrinsics": json.dumps(doc["scene"]["intrinsics"]),
            "T_world_cam": json.dumps(doc["scene"]["T_world_cam"]), "instruction": "place it on the table"}
    return doc, files, data


def test_upload_by_parts_and_by_zip(client, scenes_dir):
    doc, files, data = _parts(scenes_dir)
    r = client.post("/api/v1/scenes", files=files, data={**data, "scene_id": "my-desk"})
    assert r.status_code == 201, r.text
    assert r.json()["id"] == "my-desk" and not r.json()["has_object"]
    again = client.post("/api/v1/scenes", files=files, data={**data, "scene_id": "my-desk"})
    assert again.status_code == 409 and again.json()["field"] == "scene_id"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for p in (scenes_dir / "demo-sample").iterdir():
            z.write(p, f"mytask/{p.name}")
    r = client.post("/api/v1/scenes", files={"task_zip": ("t.zip", buf.getvalue(), "application/zip")})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert r.json()["has_object_mask"] and r.json()["has_edit"]
    # the uploaded scene is placeable (User-Click at the ground-truth pixel)
    gt = gt_pixel(scenes_dir / "demo-sample")
    j = client.post("/api/v1/jobs", json={"scene_id": sid, "localizer": {"name": "click", "config": {"pixel": gt}}}).json()
    j = wait_state(client, j["id"], {"awaiting_confirmation", "failed"})
    assert j["state"] == "awaiting_confirmation" and j["status"] == "ok"


def _bad_cases(scenes_dir):
    doc, files, data = _parts(scenes_dir)
    depth16 = cv2.imread(str(scenes_dir / "demo-sample" / doc["scene"]["depth"]), cv2.IMREAD_UNCHANGED)
    small = cv2.resize(depth16, (320, 240), interpolation=cv2.INTER_NEAREST)
    bad_pose = np.eye(4)
    bad_pose[0, 0] = 2.0
    obj = doc["object"]
    rd = lambda n: (scenes_dir / "demo-sample" / n).read_bytes()  # noqa: E731
    obj_files = {"object_color": ("oc.png", rd(obj["color"]), "image/png"), "object_depth": ("od.png", rd(obj["depth"]), "image/png"),
                 "object_mask": ("om.png", png(np.zeros((obj["intrinsics"]["height"], obj["intrinsics"]["width"]), np.uint8)), "image/png")}
    obj_data = {"object_depth_scale": str(obj["depth_scale"]), "object_intrinsics": json.dumps(obj["intrinsics"]),
                "object_T_world_cam": json.dumps(obj["T_world_cam"])}
    return {
        "non_png_colour": ({**files, "scene_color": ("c.png", b"this is not an image", "image/png")}, data, "scene_color"),
        "depth_8bit": ({**files, "scene_depth": ("d.png", png((depth16 // 256).astype(np.uint8)), "image/png")}, data, "scene.depth"),
        "depth_jpeg": ({**files, "scene_depth": ("d.jpg", cv2.imencode(".jpg", (depth16 // 256).astype(np.uint8))[1].tobytes(), "image/jpeg")},
                       data, "scene_depth"),
        "sizes_mismatch": ({**files, "scene_depth": ("d.png", png(small), "image/png")}, data, "scene.depth"),
        "non_se3_pose": (files, {**data, "T_world_cam": json.dumps(bad_pose.tolist())}, "scene.T_world_cam"),
        "pose_not_json": (files, {**data, "T_world_cam": "[[1,0"}, "T_world_cam"),
        "intrinsics_missing_fx": (files, {**data, "intrinsics": json.dumps({k: v for k, v in doc["scene"]["intrinsics"].items() if k != "fx"})},
                                  "scene.intrinsics"),
        "depth_scale_negative": (files, {**data, "depth_scale": "-5"}, "depth_scale"),
        "empty_mask": ({**files, **obj_files}, {**data, **obj_data}, "object.mask"),
        "no_files": ({}, data, "scene_color"),
        "zip_not_zip": ({"task_zip": ("t.zip", b"PK-not-really", "application/zip")}, {}, "task_zip"),
    }


@pytest.mark.parametrize("case", ["non_png_colour", "depth_8bit", "depth_jpeg", "sizes_mismatch", "non_se3_pose", "pose_not_json",
                                  "intrinsics_missing_fx", "depth_scale_negative", "empty_mask", "no_files", "zip_not_zip"])
def test_bad_uploads_name_the_field(client, scenes_dir, case):
    files, data, field = _bad_cases(scenes_dir)[case]
    before = sorted(p.name for p in scenes_dir.iterdir())
    r = client.post("/api/v1/scenes", files=files or None, data=data)
    assert 400 <= r.status_code < 500, r.text
    body = r.json()
    assert body["field"] == field, body
    assert body["detail"] and "Traceback" not in r.text
    assert sorted(p.name for p in scenes_dir.iterdir()) == before   # nothing half-written left in the library


def test_oversized_upload_is_413(client_factory, scenes_dir):
    _, files, data = _parts(scenes_dir)
    n_depth = len(files["scene_depth"][1])
    c = client_factory(max_upload_mb=(n_depth - 1) / 1e6)        # the depth file alone is over the limit
    r = c.post("/api/v1/scenes", files=files, data=data)
    assert r.status_code == 413 and r.json()["field"] in ("scene_depth", "scene_color"), r.json()
    c2 = client_factory(max_upload_mb=0.001)                      # the whole request is: refused before reading it
    r = c2.post("/api/v1/scenes", files=files, data=data)
    assert r.status_code == 413 and "limit" in r.json()["detail"]
    c3 = client_factory(max_image_megapixels=0.1)                 # small file, too many pixels: refused before decoding
    r = c3.post("/api/v1/scenes", files=files, data=data)
    assert r.status_code == 413 and "megapixels" in r.json()["detail"]


# ---------------------------------------------------------------------------------------------- auth
MUTATIONS = [("post", "/api/v1/jobs", {"scene_id": "demo-sample"}), ("post", "/api/v1/jobs/x/override", {"pixel": [1, 1]}),
             ("post", "/api/v1/jobs/x/confirm", {"plan_revision": 1}), ("post", "/api/v1/jobs/x/abort", {}),
             ("post", "/api/v1/jobs/x/replay", {}), ("post", "/api/v1/vehicle/connect", {"url": "udpin://0.0.0.0:1"}),
             ("post", "/api/v1/vehicle/disconnect", {}), ("post", "/api/v1/scenes/demo-sample/segment", {"points": [[1, 1]]}),
             ("post", "/api/v1/view", {"job_id": "x"}),
             ("post", "/api/v1/jobs/x/decline", {"plan_revision": 1}),
             ("post", "/api/v1/jobs/x/request-confirmation", {"plan_revision": 1}),
             ("post", "/api/v1/tasks", {"steps": [{"instruction": "x", "scene_id": "demo-sample"}]}),
             ("post", "/api/v1/tasks/x/abort", {}),
             ("post", "/api/v1/vehicle/goto", {"position_m": [0, 0, 2]}), ("post", "/api/v1/vehicle/goto/x/confirm", {}),
             ("post", "/api/v1/vehicle/goto/x/cancel", {})]


@pytest.mark.parametrize("method,path,body", MUTATIONS)
def test_every_mutation_needs_the_token(client, method, path, body):
    for hdr in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": TOKEN}):
        r = getattr(client, method)(path, json=body, headers={"Authorization": ""} | hdr)
        assert r.status_code == 401, (path, hdr, r.text)
        assert r.headers.get("www-authenticate") == "Bearer"
        assert TOKEN not in r.text
    assert client.get("/api/v1/jobs", headers={"Authorization": ""}).status_code == 200   # reading is open


# ---------------------------------------------------------------------------------------------- jobs without a vehicle
def test_click_job_lifecycle_and_override_revisions(client):
    r = client.post("/api/v1/jobs", json={"scene_id": "demo-direct-surface", "instruction": "put it on the box"})
    assert r.status_code == 202 and r.headers["location"] == f"/api/v1/jobs/{r.json()['id']}"
    j = r.json()
    assert j["state"] == "created" and j["allowed_actions"] == ["override", "abort"] and j["revision"] == 0
    # confirm before a plan: refused with the state
    r = client.post(f"/api/v1/jobs/{j['id']}/confirm", json={"plan_revision": 0})
    assert r.status_code == 409 and r.json()["state"] == "created"
    gt = json.loads(client.get("/api/v1/scenes/demo-direct-surface").text)  # noqa: F841 - exercised route
    r = client.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": [640, 400]})
    assert r.status_code == 200, r.text
    j1 = r.json()
    assert j1["revision"] == 1 and j1["state"] in ("awaiting_confirmation", "failed")
    assert [h["to_state"] for h in j1["history"]][:3] == ["created", "planned", j1["state"]]
    r = client.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": [600, 380]})
    j2 = r.json()
    assert j2["revision"] == 2 and j2["revisions"][-1]["pixel"] == [600.0, 380.0]
    assert client.get(f"/api/v1/jobs/{j['id']}/revisions/1").json()["pixel"] == [640.0, 400.0]
    # stale revision: 409, and nothing changes
    if j2["state"] == "awaiting_confirmation":
        r = client.post(f"/api/v1/jobs/{j['id']}/confirm", json={"plan_revision": 1})
        assert r.status_code == 409 and r.json()["type"] == "stale_revision"
        # no vehicle connected: the confirm is refused with what to do
        r = client.post(f"/api/v1/jobs/{j['id']}/confirm", json={"plan_revision": 2})
        assert r.status_code == 409 and r.json()["type"] == "not_connected" and "connect" in r.json()["detail"]
    for bad in ([-1, 5], [1e6, 2], [float("nan"), 1] if False else [5000, 5000]):
        r = client.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": bad})
        assert r.status_code == 422 and r.json()["field"] == "pixel"
    assert client.get(f"/api/v1/jobs/{j['id']}").json()["revision"] == 2
    a = client.post(f"/api/v1/jobs/{j['id']}/abort", json={"reason": "test"}).json()
    assert a["state"] == "aborted" and a["terminal"] and a["allowed_actions"] == []
    for act, body in (("override", {"pixel": [1, 1]}), ("confirm", {"plan_revision": 2}), ("abort", {})):
        r = client.post(f"/api/v1/jobs/{j['id']}/{act}", json=body)
        assert r.status_code == 409 and r.json()["state"] == "aborted", act


def test_replay_job_marker_path_and_artefacts(client):
    j = client.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "replay"}}).json()
    assert j["state"] == "localizing"
    j = wait_state(client, j["id"], {"awaiting_confirmation", "failed"})
    assert j["state"] == "awaiting_confirmation", j["message"]
    assert j["localization"]["backend"] == "replay" and j["result"]["detection"]["status"] == "ok"
    assert j["result"]["pe_cm"] < 3.0
    assert set(j["stages"]) == {"localize", "ground", "object", "scene", "refine", "plan"}
    jid = j["id"]
    ov = client.get(f"/api/v1/jobs/{jid}/artefacts/overlay.png")
    img = cv2.imdecode(np.frombuffer(ov.content, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape[:2] == (480, 640)
    u, v = (int(round(x)) for x in j["pixel"])
    ring = img[max(0, v - 30):v + 30, max(0, u - 30):u + 30]
    assert ((ring[..., 2] > 200) & (ring[..., 0] > 200) & (ring[..., 1] < 80)).sum() > 30   # the magenta circle
    assert client.get(f"/api/v1/jobs/{jid}/artefacts/edited.png").headers["content-type"] == "image/png"
    tj = client.get(f"/api/v1/jobs/{jid}/artefacts/trajectory.json").json()
    assert {s["phase"] for s in tj["trajectory"]} == {"transit", "descent", "release", "retract"}
    csv = client.get(f"/api/v1/jobs/{jid}/artefacts/trajectory.csv").text.splitlines()
    assert csv[0].startswith("t_s,x_m") and len(csv) == len(tj["trajectory"]) + 1
    import open3d as o3d
    for name in ("object.ply", "object_x_init.ply", "scene.ply"):
        r = client.get(f"/api/v1/jobs/{jid}/artefacts/{name}")
        assert r.status_code == 200
        p = client._transport  # noqa: F841
        path = f"/tmp/_t_{jid}_{name}"
        open(path, "wb").write(r.content)
        pc = o3d.io.read_point_cloud(path)
        assert len(pc.points) > 50, name
    obj = np.asarray(o3d.io.read_point_cloud(f"/tmp/_t_{jid}_object.ply").points)
    # the object at P* rests with its lowest points at P*'s height
    assert abs(obj[:, 2].min() - j["p_star_world"][2]) < 0.02
    assert client.get(f"/api/v1/jobs/{jid}/artefacts/height.svg").status_code == 404   # no flight yet
    assert client.get(f"/api/v1/jobs/{jid}/artefacts/nope.bin").status_code == 404
    # replay of the finished localization: a new job through today's pipeline
    rp = client.post(f"/api/v1/jobs/{jid}/replay")
    assert rp.status_code == 201
    rj = rp.json()
    assert rj["replay_of"] == jid and rj["pixel"] == j["pixel"] and rj["state"] == "awaiting_confirmation"


def test_failed_localization_is_rescued_by_a_click(client):
    j = client.post("/api/v1/jobs", json={"scene_id": "demo-no-dot", "localizer": {"name": "replay"}}).json()
    j = wait_state(client, j["id"], {"failed", "awaiting_confirmation"})
    assert j["state"] == "failed" and j["status"] == "no_marker" and j["stage"] == "localize"
    assert j["message"] and j["allowed_actions"] == ["override", "abort"]
    gt = gt_pixel(client.app.state.console.scenes.path("demo-no-dot"))
    r = client.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": gt})
    j2 = r.json()
    assert j2["state"] == "awaiting_confirmation" and j2["revision"] == 2 and j2["status"] == "ok"
    assert j2["result"]["pe_cm"] < 1.0


def test_create_refusals(client):
    cases = [
        ({"scene_id": "nope"}, 404, "scene_id"),
        ({"scene_id": "demo-sample", "localizer": {"name": "no-such-model"}}, 422, "localizer.name"),
        ({"scene_id": "demo-sample", "localizer": {"name": "gemini", "config": {"api_key": "x"}}}, 422, "localizer.config.api_key"),
        ({"scene_id": "demo-sample", "localizer": {"name": "gemini", "config": {"base_url": "http://evil"}}}, 422, "localizer.config.base_url"),
        ({"scene_id": "demo-sample", "localizer": {"name": "replay", "config": {"folder": "/etc"}}}, 422, "localizer.config.folder"),
        ({"scene_id": "demo-sample", "localizer": {"name": "click", "config": {"pixel": [9999, 1]}}}, 422, "localizer.config.pixel"),
        ({"scene_id": "demo-sample", "options": {"h_offset_m": -1}}, 422, "options.h_offset_m"),
        ({"scene_id": "demo-sample", "extra": 1}, 422, "extra"),
        ({"scene_id": "demo-sample", "localizer": {"name": "gemini", "config": {"no_such_option": 1}}}, 422, "localizer.config"),
    ]
    n0 = client.get("/api/v1/jobs").json()["total"]
    for body, code, field in cases:
        r = client.post("/api/v1/jobs", json=body)
        assert r.status_code == code, (body, r.text)
        assert r.json()["field"] == field, (body, r.json())
    assert client.get("/api/v1/jobs").json()["total"] == n0   # nothing stored for a refused create
    # a scene without a stored edit cannot be replayed
    sid = "demo-sample"
    (client.app.state.console.scenes.path(sid) / "edited.png").rename(client.app.state.console.scenes.path(sid) / "x.png")
    r = client.post("/api/v1/jobs", json={"scene_id": sid, "localizer": {"name": "replay"}})
    assert r.status_code == 422 and "stored edit" in r.json()["detail"]


def test_unknown_ids_are_404(client):
    for m, path, body in [("get", "/api/v1/jobs/nope", None), ("get", "/api/v1/jobs/nope/revisions/1", None),
                          ("get", "/api/v1/jobs/nope/artefacts/overlay.png", None), ("get", "/api/v1/jobs/nope/events", None),
                          ("post", "/api/v1/jobs/nope/override", {"pixel": [1, 1]}), ("post", "/api/v1/jobs/nope/confirm", {"plan_revision": 1}),
                          ("post", "/api/v1/jobs/nope/abort", {}), ("post", "/api/v1/jobs/nope/replay", {}),
                          ("get", "/api/v1/scenes/nope/images/color.png", None), ("get", "/api/v1/nothing-here", None)]:
        r = client.request(m.upper(), path, json=body)
        assert r.status_code == 404, (path, r.text)
        assert r.json()["type"] == "not_found" and r.json()["detail"]


def test_list_filter_paginate_and_idempotency(client):
    ids = []
    for i in range(5):
        r = client.post("/api/v1/jobs", json={"scene_id": "demo-sample"}, headers={"Idempotency-Key": f"k{i}"})
        ids.append(r.json()["id"])
    r = client.post("/api/v1/jobs", json={"scene_id": "demo-sample"}, headers={"Idempotency-Key": "k0"})
    assert r.status_code == 200 and r.json()["id"] == ids[0]     # the same job, not a second one
    r = client.post("/api/v1/jobs", json={"scene_id": "demo-direct-surface"}, headers={"Idempotency-Key": "k0"})
    assert r.status_code == 422 and r.json()["field"] == "Idempotency-Key"
    client.post(f"/api/v1/jobs/{ids[1]}/abort")
    page = client.get("/api/v1/jobs?limit=2&offset=0").json()
    assert page["total"] == 5 and [j["id"] for j in page["jobs"]] == ids[::-1][:2]
    page2 = client.get("/api/v1/jobs?limit=2&offset=2").json()
    assert [j["id"] for j in page2["jobs"]] == ids[::-1][2:4]
    ab = client.get("/api/v1/jobs?state=aborted").json()
    assert ab["total"] == 1 and ab["jobs"][0]["id"] == ids[1]
    assert client.get("/api/v1/jobs?state=bogus").status_code == 422
    assert client.get("/api/v1/jobs?limit=0").status_code == 422


def test_localizers_and_info_and_vehicle_status(client, monkeypatch):
    rows = {r["name"]: r for r in client.get("/api/v1/localizers").json()["localizers"]}
    assert rows["click"]["configured"] and rows["replay"]["configured"] and rows["click"]["kind"] == "click"
    assert rows["gemini"]["kind"] == "editor" and rows["molmo"]["kind"] == "pointer"
    assert "GEMINI_API_KEY" in rows["gemini"]["key_env"]
    info = client.get("/api/v1/info").json()
    assert info["version"] and info["demo"] is False and info["view3d_url"] is None
    # the page draws with the 3D view's own colours: one table, in trajectory order
    assert info["phases"] == [{"name": "transit", "colour": "#6e5aff"}, {"name": "descent", "colour": "#ff6e00"},
                              {"name": "release", "colour": "#eb00eb"}, {"name": "retract", "colour": "#28c828"}]
    assert info["colours"]["p_init"] == "#ffc800" and info["colours"]["p_star"] == "#00d2ff"
    assert {p["name"]: p["colour"] for p in info["phases"]}.items() <= info["colours"].items()
    v = client.get("/api/v1/vehicle").json()
    assert v["connected"] is False and v["holder_job_id"] is None
    r = client.post("/api/v1/vehicle/connect", json={"url": "udpin://127.0.0.1:9", "timeout_s": 0.5})
    assert r.status_code == 409 and r.json()["type"] == "not_connected"
    assert client.post("/api/v1/vehicle/connect", json={"url": "http://x"}).status_code == 422
    assert client.post("/api/v1/vehicle/disconnect").json()["connected"] is False
    doc = client.get("/openapi.json").json()
    assert "/api/v1/jobs/{job_id}/confirm" in doc["paths"]
    assert "409" in doc["paths"]["/api/v1/jobs/{job_id}/confirm"]["post"]["responses"]
    assert client.get("/docs").status_code == 200
    page = client.get("/")
    assert page.status_code == 200 and 'id="confirm"' in page.text


def _mask_centre(scenes_dir, sid):
    m = cv2.imread(str(scenes_dir / sid / "object_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    vv, uu = np.nonzero(m)
    return m, [float(uu.mean()), float(vv.mean())]


def test_segment_endpoint_stores_the_mask_and_jobs_use_it(client, scenes_dir):
    gt_mask, c = _mask_centre(scenes_dir, "demo-direct-surface")
    r = client.post("/api/v1/scenes/demo-direct-surface/segment", json={"points": [c], "backend": "tabletop"})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["status"] == "ok" and out["saved"] and out["mask_pixels"] > 100
    m = cv2.imdecode(np.frombuffer(client.get(out["mask_url"]).content, np.uint8), cv2.IMREAD_GRAYSCALE) > 0
    iou = (m & gt_mask).sum() / (m | gt_mask).sum()
    assert iou > 0.8, iou
    ov = client.get(out["overlay_url"])
    assert ov.status_code == 200 and ov.headers["content-type"] == "image/png"
    # bad prompts: a clear status or a 422 naming the field, never a traceback
    h, w = gt_mask.shape
    for body, want in (({"points": [[w + 50, 5]]}, "bad_prompt"), ({"points": [[5, 5]]}, None),
                       ({"text": "spice jar"}, "bad_prompt")):
        r = client.post("/api/v1/scenes/demo-direct-surface/segment", json={**body, "save": False})
        assert r.status_code == 200, r.text
        assert r.json()["status"] != "ok" and (want is None or r.json()["status"] == want), r.json()
        assert r.json()["message"]
    r = client.post("/api/v1/scenes/demo-direct-surface/segment", json={"box": [10, 10, 10, 10]})
    assert r.status_code == 422 and r.json()["field"]
    assert client.post("/api/v1/scenes/demo-direct-surface/segment", json={"points": [c], "backend": "nope"}).status_code == 422


def test_upload_without_a_mask_then_segment_then_place(client, scenes_dir):
    doc, files, data = _parts(scenes_dir, "demo-direct-surface")
    obj = doc["object"]
    rd = lambda n: (scenes_dir / "demo-direct-surface" / n).read_bytes()  # noqa: E731
    files = {**files, "object_color": ("oc.png", rd(obj["color"]), "image/png"), "object_depth": ("od.png", rd(obj["depth"]), "image/png")}
    data = {**data, "object_depth_scale": str(obj["depth_scale"]), "object_intrinsics": json.dumps(obj["intrinsics"]),
            "object_T_world_cam": json.dumps(obj["T_world_cam"]), "instruction": "put the jar on the box", "scene_id": "nomask"}
    r = client.post("/api/v1/scenes", files=files, data=data)
    assert r.status_code == 201, r.text
    assert r.json()["has_object"] and not r.json()["has_object_mask"]
    d = client.get("/api/v1/scenes/nomask").json()
    assert "object_mask_overlay" in d["images"] and "object_mask" not in d["images"]
    r = client.post("/api/v1/jobs", json={"scene_id": "nomask"})
    assert r.status_code == 422 and r.json()["field"] == "object.mask" and "object.prompt" in r.json()["detail"]
    _, c = _mask_centre(scenes_dir, "demo-direct-surface")
    seg = client.post("/api/v1/scenes/nomask/segment", json={"points": [c]}).json()
    assert seg["status"] == "ok" and seg["saved"]
    assert client.get("/api/v1/scenes/nomask").json()["has_object_mask"]
    j = client.post("/api/v1/jobs", json={"scene_id": "nomask", "localizer": {"name": "click",
                                          "config": {"pixel": gt_pixel(scenes_dir / "demo-direct-surface")}}}).json()
    j = wait_state(client, j["id"], {"awaiting_confirmation", "failed"})
    assert j["state"] == "awaiting_confirmation" and j["result"]["object"]["n_points"] > 50


def test_segment_endpoint_refusals(client):
    r = client.post("/api/v1/scenes/nope/segment", json={"points": [[1, 1]]})
    assert r.status_code == 404
    r = client.post("/api/v1/scenes/demo-sample/segment", json={"points": [[1e12, 1]]})
    assert r.status_code == 422


def test_jobs_read_the_scene_with_its_own_sensor_model(client, scenes_dir):
    """task.json's scene.sensor picks the depth sensor model in the console as in the CLI (#21)."""
    doc = json.loads((scenes_dir / "demo-direct-surface" / "task.json").read_text())
    assert doc["scene"].get("sensor") is None

    def placed(sid):
        j = client.post("/api/v1/jobs", json={"scene_id": sid, "localizer": {"name": "click", "config": {"pixel": [640, 400]}}}).json()
        return wait_state(client, j["id"], ("awaiting_confirmation", "failed"))["result"]

    assert placed("demo-direct-surface")["scene_sensor"] == "zed"        # the default
    shutil.copytree(scenes_dir / "demo-direct-surface", scenes_dir / "kinect-copy")
    doc["scene"]["sensor"] = "kinect"
    (scenes_dir / "kinect-copy" / "task.json").write_text(json.dumps(doc))
    assert placed("kinect-copy")["scene_sensor"] == "kinect"
    doc["scene"]["sensor"] = "lidar9000"
    (scenes_dir / "kinect-copy" / "task.json").write_text(json.dumps(doc))
    r = client.post("/api/v1/jobs", json={"scene_id": "kinect-copy", "localizer": {"name": "click", "config": {"pixel": [640, 400]}}})
    assert r.status_code == 422 and "lidar9000" in r.json()["detail"] and "kinect" in r.json()["detail"]
