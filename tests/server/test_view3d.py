"""The 3D view against a real viser server on 127.0.0.1: what is drawn (state), the server-side
ray cast, and clicks arriving over viser's own websocket protocol (no browser)."""
from __future__ import annotations

import asyncio
import socket
import threading
import time

import numpy as np
import pytest

from pipeline.bench.sample import TABLE_Z, make_sample_task
from pipeline.geometry import back_project, transform_points
from pipeline.place import place_task
from server.view3d import PHASES, PlanView, View3D, frame_camera, phase_segments

RIM_PIXEL = (204.6, 192.0)   # the red bin's far rim: refinement moves the point 4 cm into the bin


@pytest.fixture(scope="module")
def task():
    return make_sample_task()


@pytest.fixture(scope="module")
def result(task):
    r = place_task(task, pixel=RIM_PIXEL)
    assert r.ok and np.linalg.norm(r.refinement.offset_m[:2]) > 0.02
    return r


@pytest.fixture
def view():
    v = View3D()
    yield v
    v.stop()


def pixel_ray(frame, u, v):
    """World ray of the scene camera through pixel (u, v)."""
    p = transform_points(frame.T_world_cam, back_project(u, v, 1.0, frame.intrinsics))[0]
    o = frame.T_world_cam[:3, 3]
    return o, p - o


def test_port_and_url(view):
    assert view.port > 0
    assert view.url().startswith(f"http://127.0.0.1:{view.port}/")
    u = view.url(camera_from=(1, 2, 3), look_at=(0, 0, 0.5))
    assert "initialCameraPosition=1.0000,2.0000,3.0000" in u and "initialCameraLookAt=0.0000,0.0000,0.5000" in u


def test_port_taken_moves_to_a_free_one():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        taken = s.getsockname()[1]
        v = View3D(port=taken)
        try:
            assert v.port != taken and v.port > 0
        finally:
            v.stop()


def test_show_scene_state_and_cache(view, task, result):
    st = view.state()
    assert st["scene_id"] is None and st["n_scene_points"] == 0
    view.show_scene("sample", task.scene, result.scene_model)
    st = view.state()
    assert st["scene_id"] == "sample" and st["scene_sends"] == 1
    assert 10_000 < st["n_scene_points"] <= 150_000
    nodes = st["nodes"]
    assert nodes["/scene/cloud"]["shown"] and nodes["/scene/camera"]["shown"]
    assert "/scene/collision" in nodes and not nodes["/scene/collision"]["shown"]
    assert 1000 < st["n_collision_cells"] <= 20_000 and st["collision_visible"] is False
    # the default camera looks at the table from above
    cam = st["camera"]
    assert cam["position"][2] > TABLE_Z + 0.5 and abs(cam["look_at"][2] - TABLE_Z) < 0.5
    view.show_scene("sample", task.scene)              # the same scene: nothing sent again
    assert view.state()["scene_sends"] == 1
    view.set_collision_visible(True)
    nodes = view.state()["nodes"]
    assert nodes["/scene/collision"]["shown"] and not nodes["/scene/cloud"]["shown"]
    view.set_collision_visible(False)
    assert view.state()["nodes"]["/scene/cloud"]["shown"]


def test_scene_cloud_is_subsampled_to_the_limit(task):
    v = View3D(max_scene_points=20_000)
    try:
        v.show_scene("s", task.scene)
        assert 5_000 < v.state()["n_scene_points"] <= 20_000
    finally:
        v.stop()


def test_show_plan_state_revisions_and_clear(view, task, result):
    view.show_scene("sample", task.scene, result.scene_model)
    view.show_plan(PlanView.from_result("job-1", 1, result))
    st = view.state()
    assert (st["job_id"], st["revision"], st["plan_status"]) == ("job-1", 1, "ok")
    assert st["plan_phases"] == list(PHASES)
    for n in ("/plan/p_init", "/plan/p_star", "/plan/p_init/label", "/plan/p_star/label", "/plan/object_at_init",
              "/plan/object_at_star", "/plan/release", "/plan/refine_offset",
              *(f"/plan/trajectory/{p}" for p in ("transit", "descent", "retract"))):
        assert st["nodes"][n]["shown"], n
    cam1 = st["camera"]
    # a new revision of the same job replaces the plan and keeps the operator's camera
    r2 = place_task(task, pixel=(200.0, 253.0))
    view.show_plan(PlanView.from_result("job-1", 2, r2))
    st = view.state()
    assert st["revision"] == 2 and st["camera"] == cam1
    assert not st["nodes"]["/plan/refine_offset"]["shown"]     # P* = P_init this time: no offset line
    # cleared and shown again: the camera stays; another job: the camera frames it
    view.show_plan(None)
    view.show_plan(PlanView.from_result("job-1", 3, result))
    assert view.state()["camera"] == cam1
    view.show_plan(PlanView.from_result("job-2", 1, r2))
    st = view.state()
    assert st["job_id"] == "job-2" and st["camera"] != cam1
    view.show_plan(None)
    st = view.state()
    assert st["job_id"] is None and not [n for n, x in st["nodes"].items() if n.startswith("/plan") and x["shown"]]
    assert st["nodes"]["/scene/cloud"]["shown"]


def test_failed_plan_shows_what_there_is(view, task, result):
    view.show_scene("sample", task.scene, result.scene_model)
    pv = PlanView("job-f", 1, p_init_world=result.p_init_world, status="no_collision_free_point",
                  message="no collision-free spot within 15 cm")
    view.show_plan(pv)
    nodes = view.state()["nodes"]
    assert nodes["/plan/p_init"]["shown"] and nodes["/plan/status"]["shown"]
    assert not [n for n, x in nodes.items() if n.startswith("/plan/trajectory") and x["shown"]]
    # the next good plan hides the status again
    view.show_plan(PlanView.from_result("job-f", 2, result))
    nodes = view.state()["nodes"]
    assert not nodes["/plan/status"]["shown"] and nodes["/plan/trajectory/descent"]["shown"]


def test_plan_view_from_json_matches_from_result(result):
    a = PlanView.from_result("j", 3, result)
    b = PlanView.from_json("j", 3, result.to_json(), result.object.p_world)
    for f in ("p_init_world", "p_star_world", "release_p_world", "object_at_init_world", "object_at_star_world",
              "trajectory_p_world"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), atol=2e-5, err_msg=f)
    assert a.trajectory_phase == b.trajectory_phase
    # the object at P* is where refinement put it
    np.testing.assert_allclose(a.object_at_star_world, result.refinement.p_object_world, atol=1e-9)
    c = PlanView.from_json("j", 3, {"status": "no_marker", "message": "no dot", "trajectory": []}, None)
    assert c.p_init_world is None and c.trajectory_p_world is None and c.status == "no_marker"


def test_phase_segments_are_contiguous(result):
    tr = result.plan.trajectory
    segs = phase_segments(tr.p_world, list(tr.phase))
    assert set(segs) <= set(PHASES) and {"transit", "descent", "retract"} <= set(segs)
    assert sum(len(s) for s in segs.values()) == len(tr.p_world) - 1
    # descent ends at the release point
    np.testing.assert_allclose(segs["descent"][-1, 1], tr.release_p_world, atol=1e-5)


def test_raycast_hits_the_table_top_within_1cm(view, task, result):
    assert view.raycast([1.3, -0.45, 3.0], [0, 0, -1]) is None      # no scene shown yet
    view.show_scene("sample", task.scene, result.scene_model)
    # straight down onto open table at several places
    for x, y in [(1.3, -0.45), (1.25, 0.0), (1.8, 0.0), (1.35, 0.45)]:
        hit = view.raycast([x, y, 3.0], [0, 0, -1])
        assert hit is not None and abs(hit[2] - TABLE_Z) < 0.01 and np.allclose(hit[:2], [x, y], atol=1e-6), (x, y, hit)
    # from the scene camera through table pixels: the hit is on the table top and projects back to the pixel
    f = task.scene
    for u, v in [(320, 300), (100, 400), (500, 420)]:
        o, d = pixel_ray(f, u, v)
        hit = view.raycast(o, d)
        assert hit is not None and abs(hit[2] - TABLE_Z) < 0.01, (u, v, hit)
        uv = view.scene_pixel_of(hit)
        assert uv is not None and np.allclose(uv, (u, v), atol=0.5)
    # misses: up into the sky, away from the scene, a zero direction
    assert view.raycast([1.5, 0.0, 2.0], [0, 0, 1]) is None
    assert view.raycast([1.5, 0.0, 2.0], [0, 1, 0.2]) is None
    assert view.raycast([1.5, 0.0, 2.0], [0, 0, 0]) is None


async def _send_click(port: int, origin, direction, screen=(0.5, 0.5)) -> None:
    """A click as the viser browser client sends it: msgpack over its websocket (subprotocol
    viser-v<version>). The client first reports its camera (viser counts a client as connected
    from then on), then a ScenePointerMessage carrying the camera ray."""
    import msgspec
    import viser
    import websockets

    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                                  max_size=None) as ws:
        await asyncio.wait_for(ws.recv(), 10)      # the server's first scene messages: connected
        cam = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": list(map(float, origin)),
               "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 720, "image_width": 1280,
               "look_at": [float(a + b) for a, b in zip(origin, direction)], "up_direction": [0.0, 0.0, 1.0]}
        await ws.send(msgspec.msgpack.encode(cam))
        await asyncio.sleep(0.2)
        msg = {"type": "ScenePointerMessage", "event_type": "click", "ray_origin": list(map(float, origin)),
               "ray_direction": list(map(float, direction)), "screen_pos": [list(screen)], "modifier": None}
        await ws.send(msgspec.msgpack.encode(msg))
        await asyncio.sleep(0.5)                   # keep the connection while the server handles it


def test_click_over_viser_websocket_calls_back_with_the_hit(view, task, result):
    view.show_scene("sample", task.scene, result.scene_model)
    got: list[tuple[np.ndarray, str]] = []
    done = threading.Event()

    def cb(p):
        got.append((p, threading.current_thread().name))
        done.set()

    view.on_scene_click(cb)
    o, d = pixel_ray(task.scene, 320, 300)
    asyncio.run(_send_click(view.port, o, d))
    assert done.wait(10), "the click callback was not called"
    p, thread = got[0]
    assert p.shape == (3,) and abs(p[2] - TABLE_Z) < 0.01
    np.testing.assert_allclose(p, view.raycast(o, d), atol=1e-9)
    assert thread != threading.main_thread().name      # documented: a viser thread
    st = view.state()
    assert st["n_clicks"] == 1 and st["nodes"]["/click"]["shown"]
    # a click into the sky hits nothing: no callback
    done.clear()
    asyncio.run(_send_click(view.port, [1.5, 0, 2.0], [0, 0, 1]))
    assert not done.wait(1.0) and len(got) == 1 and view.state()["n_clicks"] == 1


def test_update_vehicle_path_and_clear(view, task):
    view.show_scene("sample", task.scene)
    st = view.state()
    assert st["vehicle"] is None and st["flown_path_points"] == 0
    n = 300   # 3 m climb in 1 cm steps: several path chunks
    for i in range(n):
        view.update_vehicle([1.5, 0.0, 1.0 + 0.01 * i + 0.1], [1.5, 0.0, 1.0 + 0.01 * i])
    st = view.state()
    assert st["vehicle"]["p_gripper_world"] == pytest.approx([1.5, 0.0, 1.0 + 0.01 * (n - 1)], abs=1e-4)
    assert st["flown_path_points"] == n and st["flown_path_length_m"] == pytest.approx(0.01 * (n - 1), abs=1e-6)
    chunks = [k for k in st["nodes"] if k.startswith("/vehicle/path/")]
    assert len(chunks) == int(np.ceil((n - 1) / 64))
    # hovering in place adds no path points
    for _ in range(50):
        view.update_vehicle([1.5, 0.0, 4.09], [1.5, 0.0, 3.99 + 1e-4])
    assert view.state()["flown_path_points"] == n
    view.update_vehicle([np.nan, 0, 0], [0, 0, 0])          # a bad sample is ignored
    assert view.state()["vehicle"]["p_gripper_world"][2] == pytest.approx(3.99, abs=1e-3)
    view.clear_flight()
    st = view.state()
    assert st["vehicle"] is None and st["flown_path_points"] == 0
    assert not [k for k in st["nodes"] if k.startswith("/vehicle")]


def test_update_vehicle_from_many_threads_at_20hz(view):
    errors: list[BaseException] = []

    def fly(k):
        try:
            for i in range(40):
                view.update_vehicle([k, 0.0, 1.0 + 0.02 * i], [k, 0.0, 0.9 + 0.02 * i])
                time.sleep(0.05)
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    ts = [threading.Thread(target=fly, args=(k,)) for k in range(3)]
    t0 = time.perf_counter()
    [t.start() for t in ts]
    [t.join() for t in ts]
    assert not errors
    st = view.state()
    assert st["vehicle"] is not None and 40 <= st["flown_path_points"] <= 120
    assert time.perf_counter() - t0 < 20


def test_frame_camera_looks_at_the_points():
    T = np.eye(4)
    T[:3, :3] = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], float).T  # looking along +x
    eye, look = frame_camera(T, np.array([[2.0, 0, 0.7], [2.0, 0.2, 1.2]]))
    assert np.allclose(look, [2.0, 0.1, 0.95])
    assert eye[2] > look[2] and eye[0] < look[0]         # above and behind (camera heading +x)


def test_open_tabs_follow_a_new_scene_and_job(view, task, result):
    """With a tab connected (viser's protocol from Python), a new scene and a new job move its camera."""
    import msgspec
    import viser
    import websockets

    stop = threading.Event()

    async def tab():
        async with websockets.connect(f"ws://127.0.0.1:{view.port}", subprotocols=[f"viser-v{viser.__version__}"],
                                      max_size=None) as ws:
            await ws.send(msgspec.msgpack.encode({
                "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [3.0, 3.0, 3.0], "fov": 1.0,
                "near": 0.01, "far": 100.0, "image_height": 720, "image_width": 1280, "look_at": [0.0, 0.0, 0.0],
                "up_direction": [0.0, 0.0, 1.0]}))
            while not stop.is_set():
                try:
                    await asyncio.wait_for(ws.recv(), 0.2)
                except asyncio.TimeoutError:
                    pass

    th = threading.Thread(target=lambda: asyncio.run(tab()))
    th.start()
    try:
        t0 = time.time()
        while view.n_clients() == 0 and time.time() - t0 < 10:
            time.sleep(0.05)
        assert view.n_clients() == 1
        view.show_scene("sample", task.scene, result.scene_model)
        client = next(iter(view.server.get_clients().values()))
        np.testing.assert_allclose(client.camera.look_at, view.state()["camera"]["look_at"], atol=1e-3)
        view.show_plan(PlanView.from_result("job-9", 1, result))
        np.testing.assert_allclose(client.camera.look_at, view.state()["camera"]["look_at"], atol=1e-3)
        assert view.state()["clients"] == 1
    finally:
        stop.set()
        th.join(10)


def test_the_vehicle_profiles_fence_is_outlined(view):
    from vehicle.profile import load_profile
    edges = load_profile("lab-mocap.example").geofence.edges_world()
    assert edges.shape == (18, 2, 3)   # 6 corners: floor ring, ceiling ring, verticals
    view.show_fence(edges)
    assert view.state()["nodes"]["/fence"]["shown"]
    view.show_fence(load_profile("sim").geofence.edges_world())   # another profile replaces it
    assert view.state()["nodes"]["/fence"]["shown"]
    view.show_fence(None)
    assert "/fence" not in view.state()["nodes"]


def test_unseen_transit_is_drawn_and_labelled_then_hidden(view, task, result):
    """A plan whose transit crosses space the camera did not see free: the stretches are drawn (red
    band) with their length; the next plan without any hides them (#21)."""
    view.show_scene("sample", task.scene, result.scene_model)
    doc = result.to_json()
    assert doc["plan"]["unseen_spans_world"] == []          # the sample's transit is all seen free
    a, b = np.array(doc["trajectory"][0]["p_world"]), np.array(doc["trajectory"][10]["p_world"])
    doc["plan"]["unseen_spans_world"] = [[a.tolist(), b.tolist()]]
    pv = PlanView.from_json("job-u", 1, doc, result.object.p_world)
    assert pv.unseen_spans_world.shape == (1, 2, 3)
    view.show_plan(pv)
    nodes = view.state()["nodes"]
    assert nodes["/plan/unseen"]["shown"] and nodes["/plan/unseen_label"]["shown"]
    assert view._plan_layer.unseen_label.text == f"unseen {np.linalg.norm(b - a):.2f} m"
    view.show_plan(PlanView.from_result("job-u", 2, result))
    nodes = view.state()["nodes"]
    assert not nodes["/plan/unseen"]["shown"] and not nodes["/plan/unseen_label"]["shown"]
