"""The 3D view's one door (issue #25), against a real `serve` process on 127.0.0.1 and a plain
WebSocket client that plays a browser in viser's own protocol: the attack that changed the plan
the operator was about to confirm (no token, a foreign Origin, a wrong ticket, viser's own port),
each on its own, leaves the job's revision alone; the page's own embedded view (a live ticket, the
console's Origin) still makes a revision, attributed to its session; floods and huge messages
neither stall the console nor reach viser."""
from __future__ import annotations

import asyncio
import time
from pathlib import Path

import msgspec
import numpy as np
import pytest
import websockets

from pipeline.geometry import back_project, transform_points
from pipeline.task import load_task
from server.view3d_door import CLICK_BURST, Bucket, TicketBook, classify, origin_allowed

from .conftest import gt_pixel

SCENE = "demo-sample"


def listening_ports(pid: int) -> set[int]:
    """TCP ports the process listens on (from /proc: no tool needed)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = fd.readlink().as_posix()
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:      # 0A = LISTEN
                ports.add(int(f[1].rsplit(":", 1)[1], 16))
    return ports


def scene_ray(scene_dir: Path, u: float, v: float):
    frame = load_task(scene_dir).scene
    p = transform_points(frame.T_world_cam, back_project(u, v, 1.0, frame.intrinsics))[0]
    o = frame.T_world_cam[:3, 3]
    return [float(x) for x in o], [float(x) for x in p - o]


def camera_msg(origin, direction) -> bytes:
    return msgspec.msgpack.encode({
        "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": origin, "fov": 1.0, "near": 0.01,
        "far": 100.0, "image_height": 720, "image_width": 1280,
        "look_at": [a + b for a, b in zip(origin, direction)], "up_direction": [0.0, 0.0, 1.0]})


def click_msg(origin, direction) -> bytes:
    return msgspec.msgpack.encode({"type": "ScenePointerMessage", "event_type": "click", "ray_origin": origin,
                                   "ray_direction": direction, "screen_pos": [[0.5, 0.5]], "modifier": None})


async def play_browser(url: str, origin: str | None, ray, *, clicks: int = 1, extra: list[bytes] = (),
                       linger_s: float = 1.0, headers: dict | None = None) -> str:
    """Connect like viser's client, send a camera message and `clicks` clicks; 'open' when the
    handshake was accepted, else what refused it."""
    import viser
    hdrs = dict(headers or {})
    if origin is not None:
        hdrs["Origin"] = origin
    try:
        async with websockets.connect(url, subprotocols=[f"viser-v{viser.__version__}"], additional_headers=hdrs,
                                      open_timeout=10, max_size=None) as ws:
            await ws.send(camera_msg(*ray))
            await asyncio.sleep(0.3)
            for m in extra:
                await ws.send(m)
            for _ in range(clicks):
                await ws.send(click_msg(*ray))
            try:
                await asyncio.wait_for(ws.wait_closed(), linger_s)
            except asyncio.TimeoutError:
                return "open"
            return f"closed {ws.close_code}"
    except websockets.InvalidStatus as e:
        return f"refused {e.response.status_code}"
    except websockets.ConnectionClosed as e:
        return f"closed {e.rcvd.code if e.rcvd else '?'}"


def wait_revision(c, job_id: str, revision: int, timeout_s: float = 30.0) -> dict:
    t_end = time.monotonic() + timeout_s
    while True:
        j = c.get(f"/api/v1/jobs/{job_id}").json()
        if j["revision"] >= revision and j["state"] in ("awaiting_confirmation", "failed"):
            return j
        assert time.monotonic() < t_end, f"job {job_id} stayed at revision {j['revision']} ({j['state']})"
        time.sleep(0.1)


@pytest.fixture
def console3d(serve_factory, scenes_dir):
    sp = serve_factory()                      # no vehicle; the 3D view on (the default)
    c = sp.client()
    u, v = gt_pixel(scenes_dir / SCENE)
    j = c.post("/api/v1/jobs", json={"scene_id": SCENE, "localizer": {"name": "click", "config": {"pixel": [u, v]}}}).json()
    from .conftest import wait_state
    j = wait_state(c, j["id"], "awaiting_confirmation")
    assert j["revision"] == 1
    assert c.post("/api/v1/view", json={"job_id": j["id"]}).status_code == 200
    # a ray 6 cm beside the planned point's pixel: a click there re-plans elsewhere
    ray = scene_ray(scenes_dir / SCENE, u + 25, v + 10)
    return sp, c, j, ray


def test_the_attack_is_refused_at_every_door_and_the_page_view_still_overrides(console3d):
    sp, c, job, ray = console3d
    ws_base = f"ws://127.0.0.1:{sp.port}/view3d/t"
    own = f"http://127.0.0.1:{sp.port}"
    # the ticket needs the operator's token
    assert c.post("/api/v1/view3d/ticket", headers={"Authorization": "Bearer wrong"}).status_code == 401
    import httpx
    assert httpx.post(sp.base + "/api/v1/view3d/ticket").status_code == 401
    t = c.post("/api/v1/view3d/ticket").json()
    ticket = t["path"].split("/")[3]
    # viser's own port: loopback only, and it refuses anyone without the console's secret (page or socket)
    ports = listening_ports(sp.proc.pid) - {sp.port}
    assert ports, "viser's port was not found"
    outcomes = {}
    for p in ports:
        assert httpx.get(f"http://127.0.0.1:{p}/").status_code == 403
        outcomes[f"viser:{p}"] = asyncio.run(play_browser(f"ws://127.0.0.1:{p}", "http://evil.example", ray))
    outcomes["foreign origin"] = asyncio.run(play_browser(f"{ws_base}/{ticket}", "http://evil.example", ray))
    outcomes["no origin"] = asyncio.run(play_browser(f"{ws_base}/{ticket}", None, ray))
    outcomes["wrong ticket"] = asyncio.run(play_browser(f"{ws_base}/{'x' * len(ticket)}", own, ray))
    outcomes["no ticket"] = asyncio.run(play_browser(f"{ws_base}/", own, ray))
    for what, got in outcomes.items():
        assert got.startswith("refused"), (what, got)
    time.sleep(1.0)
    j = c.get(f"/api/v1/jobs/{job['id']}").json()
    assert j["revision"] == 1 and j["p_star_world"] == job["p_star_world"], "a refused click changed the plan"
    # the page's own embedded view: a live ticket from the console's origin
    assert asyncio.run(play_browser(f"{ws_base}/{ticket}", own, ray)) == "open"
    j = wait_revision(c, job["id"], 2)
    assert j["revision"] == 2 and j["result"]["source"] == "click"
    moved = np.linalg.norm(np.subtract(j["p_star_world"], job["p_star_world"]))
    assert moved > 0.02
    full = c.get(f"/api/v1/jobs/{job['id']}").json()
    by = {r["revision"]: r["made_by"] for r in full["revisions"]}
    assert by[1] == {"via": "localizer", "session": None}
    assert by[2] == {"via": "3d", "session": t["session"]}
    assert any("(3d session " + t["session"] in (h.get("detail") or "") for h in full["history"])
    # a page click is attributed to the page, an API call to the API
    u, v = j["pixel"]
    j3 = c.post(f"/api/v1/jobs/{job['id']}/override", json={"pixel": [u - 20, v], "via": "page"}).json()
    j4 = c.post(f"/api/v1/jobs/{job['id']}/override", json={"pixel": [u - 10, v]}).json()
    full = c.get(f"/api/v1/jobs/{job['id']}").json()
    by = {r["revision"]: r["made_by"]["via"] for r in full["revisions"]}
    assert (j3["revision"], j4["revision"]) == (3, 4) and by[3] == "page" and by[4] == "api"
    # a client may not claim to be the 3D view
    assert c.post(f"/api/v1/jobs/{job['id']}/override", json={"pixel": [u, v], "via": "3d"}).status_code == 422


def test_a_flood_of_clicks_and_huge_messages_cannot_stall_the_console(console3d):
    sp, c, job, ray = console3d
    own = f"http://127.0.0.1:{sp.port}"
    ticket = c.post("/api/v1/view3d/ticket").json()["path"].split("/")[3]
    url = f"ws://127.0.0.1:{sp.port}/view3d/t/{ticket}"
    # 400 clicks at once: the door passes a human's pace (a burst of CLICK_BURST, then 2/s)
    assert asyncio.run(play_browser(url, own, ray, clicks=400, linger_s=0.5)) == "open"
    time.sleep(3.0)
    j = wait_revision(c, job["id"], 2)
    assert 2 <= j["revision"] <= 1 + CLICK_BURST + 3, j["revision"]
    # a 1 MB message closes that connection (1009) and reaches nothing
    big = msgspec.msgpack.encode({"type": "ViewerCameraMessage", "junk": "x" * 1_000_000})
    got = asyncio.run(play_browser(url, own, ray, clicks=0, extra=[big], linger_s=1.0))
    assert got == "closed 1009", got
    # bytes that are no viser message close the connection too (1003)
    got = asyncio.run(play_browser(url, own, ray, clicks=0, extra=[b"\xc1\xc1 not msgpack"], linger_s=1.0))
    assert got == "closed 1003", got
    # the console still answers, and a fresh page view still works
    assert c.get(f"/api/v1/jobs/{job['id']}").status_code == 200
    before = c.get(f"/api/v1/jobs/{job['id']}").json()["revision"]
    time.sleep(1.5)                             # the click bucket refills
    assert asyncio.run(play_browser(url, own, ray, clicks=1)) == "open"
    assert wait_revision(c, job["id"], before + 1)["revision"] == before + 1


def test_the_page_of_the_view_comes_from_the_console(console3d):
    sp, c, job, ray = console3d
    import httpx
    t = c.post("/api/v1/view3d/ticket").json()
    r = httpx.get(sp.base + t["path"])
    assert r.status_code == 200 and "Viser" in r.text and r.headers["cache-control"] == "no-store"
    info = c.get("/api/v1/info").json()
    assert info["view3d"] is True and info["view3d_url"] == "/view3d/" and info["bind"] == "loopback"
    assert info["reads_protected"] is False


# ------------------------------------------------------------------------------ the parts alone
def test_tickets_expire_unless_in_use():
    now = [0.0]
    book = TicketBook(clock=lambda: now[0])
    t = book.issue()
    assert book.check(t.secret) is t and book.check("nope") is None
    now[0] = 61.0
    assert book.check(t.secret) is None                    # never used: gone after 60 s
    t2 = book.issue()
    book.opened(t2)
    now[0] = 61.0 + 3600
    assert book.check(t2.secret) is t2                     # a live connection keeps it (viser reconnects)
    book.closed(t2)
    now[0] += 29
    assert book.check(t2.secret) is t2                     # a dropped view may come back for 30 s
    now[0] += 2
    assert book.check(t2.secret) is None
    book.issue()
    assert len(book) == 1                                  # expired ones are swept


def test_origin_rules():
    assert origin_allowed("http://127.0.0.1:8000", "127.0.0.1:8000", [])
    assert origin_allowed("https://gcs.lab:8443", "gcs.lab:8443", [])
    assert not origin_allowed("http://evil.example", "127.0.0.1:8000", [])
    assert not origin_allowed("http://127.0.0.1:8001", "127.0.0.1:8000", [])
    assert not origin_allowed(None, "127.0.0.1:8000", []) and not origin_allowed("null", "127.0.0.1:8000", [])
    assert not origin_allowed("file://127.0.0.1:8000", "127.0.0.1:8000", [])
    assert origin_allowed("https://console.lab.example", "127.0.0.1:8000", ["https://console.lab.example/"])


def test_bucket_and_classify():
    now = [0.0]
    b = Bucket(2.0, 3, clock=lambda: now[0])
    assert [b.take() for _ in range(5)] == [True, True, True, False, False]
    now[0] = 0.5
    assert b.take() and not b.take()
    assert classify(click_msg([0, 0, 1], [0, 0, -1])) == ("click", ((0.0, 0.0, 1.0), (0.0, 0.0, -1.0)))
    assert classify(camera_msg([0.0, 0.0, 1.0], [0.0, 0.0, -1.0]))[0] == "viser"
    rect = msgspec.msgpack.encode({"type": "ScenePointerMessage", "event_type": "rect-select", "ray_origin": None,
                                   "ray_direction": None, "screen_pos": [[0, 0], [1, 1]], "modifier": None})
    assert classify(rect) == ("pointer", None)
    assert classify(b"\xc1")[0] == "bad" and classify(msgspec.msgpack.encode([1, 2]))[0] == "bad"
    assert classify(msgspec.msgpack.encode({"type": "ScenePointerMessage", "event_type": "click",
                                            "ray_origin": [0, 0], "ray_direction": [0, 0, 1]}))[0] == "bad"
