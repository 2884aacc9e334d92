"""`aermani-place mcp` driven by the `mcp` SDK's own client over stdio against a real
`serve --demo`: tools and their annotations, a placement with its plan and overlay image, and
request_confirmation answered in the page in real headless Chromium - the job flies only after
the page's Confirm is held; without it the tool says "timed out" (or "declined" after Decline)
and the vehicle never arms. --allow-agent-confirm is refused without the simulated vehicle."""
from __future__ import annotations

import asyncio
import base64
import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
from mcp import Client as McpClient
from mcp.client.stdio import StdioServerParameters
from playwright.sync_api import expect

from aermani_client import Client

from .conftest import TOKEN, hold_confirm

ROOT = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n"


def _params(console_base: str, *extra: str) -> StdioServerParameters:
    return StdioServerParameters(command=sys.executable, args=["-m", "cli", "mcp", "--console", console_base,
                                                               "--token", TOKEN, "--agent-name", "test agent", *extra],
                                 cwd=str(ROOT), env={"PYTHONPATH": str(ROOT)})


def in_thread(coro_fn) -> None:
    """asyncio.run in a thread of its own: sync Playwright keeps a loop running on the main one."""
    err: list[BaseException] = []

    def run():
        try:
            asyncio.run(coro_fn())
        except BaseException as e:  # noqa: BLE001 - re-raised in the test
            err.append(e)
    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(300)
    assert not t.is_alive(), "the MCP session did not finish"
    if err:
        raise err[0]


def _data(res) -> dict | list:
    assert not res.is_error, res.content
    doc = res.structured_content
    if doc is None:
        doc = json.loads(res.content[0].text)
    return doc["result"] if isinstance(doc, dict) and set(doc) == {"result"} else doc


async def _plan(m) -> dict:
    job = _data(await m.call_tool("create_placement", {"instruction": "place the battery in the red bin",
                                                       "scene_id": "demo-sample", "localizer": "replay"}))
    assert job["state"] == "awaiting_confirmation", job
    return job


class Agent(threading.Thread):
    """One MCP session in a thread: plan, then request_confirmation (blocking, as an agent would)."""

    def __init__(self, console, timeout_s: float):
        super().__init__(daemon=True)
        self.console, self.timeout_s = console, timeout_s
        self.job: dict | None = None
        self.answer: dict | None = None
        self.error: BaseException | None = None
        self.planned = threading.Event()

    def run(self):
        try:
            asyncio.run(self._run())
        except BaseException as e:  # noqa: BLE001 - handed to the test
            self.error = e
        finally:
            self.planned.set()

    async def _run(self):
        async with McpClient(_params(self.console.base)) as m:
            self.job = await _plan(m)
            self.planned.set()
            self.answer = _data(await m.call_tool("request_confirmation", {
                "job_id": self.job["job_id"], "note": "the bin looks clear", "timeout_s": self.timeout_s}))


def _wait_request(console, job_id: str) -> dict:
    with Client(console.base, token=TOKEN) as c:
        t_end = time.monotonic() + 30
        while (j := c.job(job_id)).confirmation_request is None:
            assert time.monotonic() < t_end, "the agent's request never reached the console"
            time.sleep(0.1)
        return j.model_dump()


COMMANDED = {"armed", "phase", "release", "outcome", "setpoint_rate"}


class CommandWatch(threading.Thread):
    """Every sign on the vehicle stream that the vehicle was commanded: an arm event, a flight
    phase, setpoints, a job holding it. (The demo's simulated vehicle starts hovering, already
    armed, so "never armed" is: no arm command, no offboard flight, no holder.)"""

    def __init__(self, console):
        super().__init__(daemon=True)
        self.console, self.armed, self.stop = console, [], threading.Event()

    def run(self):
        with Client(self.console.base, token=TOKEN) as c:
            try:
                for ev in c.vehicle_events():
                    kind = ev.data.get("kind", ev.kind)
                    if kind in COMMANDED or ev.data.get("holder_job_id"):
                        self.armed.append(ev.data)
                    if self.stop.is_set():
                        return
            except Exception:  # noqa: BLE001 - the console stopping ends the watch
                return


def test_tools_resources_and_the_plan(console):
    async def go():
        async with McpClient(_params(console.base)) as m:
            tools = {t.name: t for t in (await m.list_tools()).tools}
            assert {"list_scenes", "capture_scene", "create_placement", "get_job", "override_point",
                    "request_confirmation", "abort", "vehicle_status", "wait_for_job"} <= set(tools)
            assert "confirm_placement" not in tools            # no agent confirm without the flag
            assert tools["get_job"].annotations.read_only_hint is True
            assert tools["abort"].annotations.destructive_hint is True
            assert tools["request_confirmation"].annotations.destructive_hint is False
            scenes = _data(await m.call_tool("list_scenes", {}))
            assert "demo-sample" in {s["scene_id"] for s in scenes}
            job = await _plan(m)
            got = _data(await m.call_tool("get_job", {"job_id": job["job_id"]}))
            plan = got["plan"]
            assert plan["status"] == "ok" and len(plan["p_star_world_m"]) == 3 and plan["duration_s"] > 0
            assert plan["refinement"]["why"] and plan["approach_height_m"] > 0
            img = await m.read_resource(got["images"]["overlay"])
            blob = img.contents[0]
            assert blob.mime_type == "image/png" and base64.b64decode(blob.blob).startswith(PNG)
            moved = _data(await m.call_tool("override_point", {"job_id": job["job_id"], "pixel_u": job["pixel_uv"][0] + 3,
                                                               "pixel_v": job["pixel_uv"][1]}))
            assert moved["revision"] == 2
            # a capture through the agent's tool: a scene from the drone's camera, in the library as captured
            cap = _data(await m.call_tool("capture_scene", {"name": "agent view"}))
            scene = httpx.get(f"{console.base}/api/v1/scenes/{cap['scene_id']}", timeout=30).json()
            assert scene["source"] == "capture" and scene["depth_scale"] > 0
            failed = _data(await m.call_tool("create_placement", {"instruction": "place it", "scene_id": "demo-no-dot",
                                                                 "localizer": "replay"}))
            assert failed["state"] == "failed" and failed["why_failed"]["status"] == "no_marker"
            assert "override_point" in failed["why_failed"]["rescue"]
            bad = await m.call_tool("get_job", {"job_id": "nope"})
            assert bad.is_error and "not_found" in bad.content[0].text
            v = _data(await m.call_tool("vehicle_status", {}))
            assert v["simulated"] and v["holder_job_id"] is None
            await m.call_tool("abort", {"job_id": job["job_id"]})
    in_thread(go)


def test_flies_only_after_the_pages_confirm(console, page_factory):
    watch = CommandWatch(console)
    watch.start()
    agent = Agent(console, timeout_s=120)
    agent.start()
    assert agent.planned.wait(120) and agent.error is None, agent.error
    job_id = agent.job["job_id"]
    j = _wait_request(console, job_id)
    assert j["confirmation_request"]["by"] == "test agent"
    time.sleep(1.0)
    assert agent.answer is None and watch.armed == [] and j["execution"] is None   # asking flies nothing
    page = page_factory(f"{console.base}/#token={TOKEN}&job={job_id}")
    expect(page.locator("#confirm-request")).to_contain_text("test agent asks you to confirm revision 1")
    hold_confirm(page)
    agent.join(60)
    assert agent.error is None, agent.error
    assert agent.answer["outcome"] == "confirmed", agent.answer
    with Client(console.base, token=TOKEN) as c:
        done = c.wait_for(job_id, "done", 120)
    assert done.state == "done" and done.execution.revision == 1
    watch.stop.set()


def test_without_the_operator_it_times_out_and_never_arms(console):
    watch = CommandWatch(console)
    watch.start()
    agent = Agent(console, timeout_s=4)
    agent.start()
    agent.join(120)
    assert agent.error is None, agent.error
    assert agent.answer["outcome"] == "timed out" and agent.answer["flying"] is False
    with Client(console.base, token=TOKEN) as c:
        j = c.job(agent.job["job_id"])
        assert j.state == "awaiting_confirmation" and j.execution is None
        assert c.vehicle().holder_job_id is None
    watch.stop.set()
    assert watch.armed == []


def test_decline_in_the_page_answers_declined(console, page_factory):
    agent = Agent(console, timeout_s=120)
    agent.start()
    assert agent.planned.wait(120) and agent.error is None, agent.error
    job_id = agent.job["job_id"]
    _wait_request(console, job_id)
    page = page_factory(f"{console.base}/#token={TOKEN}&job={job_id}")
    page.get_by_role("button", name="Decline", exact=True).click()
    agent.join(60)
    assert agent.answer["outcome"] == "declined", agent.answer
    expect(page.locator("#confirm-request")).to_contain_text("You declined revision 1")
    with Client(console.base, token=TOKEN) as c:
        assert c.job(job_id).execution is None


def test_streamable_http_transport_needs_its_token(console):
    import httpx2
    from mcp.client.streamable_http import streamable_http_client

    from .conftest import _free_port
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "cli", "mcp", "--console", console.base, "--token", TOKEN,
                             "--transport", "http", "--port", str(port)], cwd=ROOT, stdin=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)})
    try:
        line = proc.stderr.readline()          # the endpoint and the generated token
        assert "/mcp (send 'Authorization: Bearer " in line, line
        token = line.split("Bearer ")[1].split("'")[0]
        url = f"http://127.0.0.1:{port}/mcp"
        t_end = time.monotonic() + 30
        while True:
            try:
                r = httpx.post(url, json={}, timeout=2)
                break
            except httpx.TransportError:
                assert proc.poll() is None and time.monotonic() < t_end, "the MCP HTTP server did not start"
                time.sleep(0.2)
        assert r.status_code == 401                # no token: nothing reaches the tools

        async def go():
            http = httpx2.AsyncClient(headers={"Authorization": f"Bearer {token}"})
            async with McpClient(streamable_http_client(url, http_client=http)) as m:
                assert "get_job" in {t.name for t in (await m.list_tools()).tools}
                assert "demo-sample" in {s["scene_id"] for s in _data(await m.call_tool("list_scenes", {}))}
        in_thread(go)
    finally:
        proc.terminate()
        proc.wait(10)


def test_agent_confirm_on_the_simulated_vehicle(console):
    async def go():
        async with McpClient(_params(console.base, "--allow-agent-confirm")) as m:
            tools = {t.name: t for t in (await m.list_tools()).tools}
            assert "simulated" in tools["confirm_placement"].description
            assert tools["confirm_placement"].annotations.destructive_hint is True
            job = await _plan(m)
            flying = _data(await m.call_tool("confirm_placement", {"job_id": job["job_id"], "plan_revision": job["revision"]}))
            assert flying["state"] == "executing"
            done = _data(await m.call_tool("wait_for_job", {"job_id": job["job_id"], "timeout_s": 120}))
            assert done["state"] == "done"
    in_thread(go)


def test_agent_confirm_refused_without_the_simulated_vehicle(demo_data, tmp_path):
    """A console that is not the demo, connected over MAVLink/UDP to a vehicle it does not run itself
    (the sim-vehicle as a separate process: to this console a real one): `mcp --allow-agent-confirm`
    refuses to start, and says why."""
    from .conftest import _free_port
    from tests.vehicle.conftest import SimProcess, free_udp_port
    shutil.copytree(demo_data / "data" / "scenes", tmp_path / "scenes")
    udp, port = free_udp_port(), _free_port()
    sim = SimProcess(udp, tmp_path / "sim-events.jsonl", ["--start", "hover"]).start()
    log = tmp_path / "serve.log"
    proc = subprocess.Popen([sys.executable, "-m", "cli", "serve", "--port", str(port), "--data", str(tmp_path / "data"),
                             "--scenes", str(tmp_path / "scenes"), "--no-view3d", "--vehicle", f"udpin://127.0.0.1:{udp}"],
                            cwd=ROOT, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "AERMANI_SERVE_TOKEN": TOKEN},
                            stdout=open(log, "wb"), stderr=subprocess.STDOUT)
    try:
        t_end = time.monotonic() + 60
        while "Ctrl-C stops" not in log.read_text(errors="replace"):
            assert proc.poll() is None and time.monotonic() < t_end, log.read_text()[-2000:]
            time.sleep(0.2)
        base = f"http://127.0.0.1:{port}"
        while not (v := httpx.get(base + "/api/v1/vehicle").json())["connected"]:
            assert time.monotonic() < t_end, f"the console never connected to the vehicle: {v}"
            time.sleep(0.2)
        assert v["simulated"] is False
        out = subprocess.run([sys.executable, "-m", "cli", "mcp", "--console", base, "--token", TOKEN,
                              "--allow-agent-confirm"], cwd=ROOT, capture_output=True, text=True, timeout=60,
                             stdin=subprocess.DEVNULL, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)})
        assert out.returncode == 2, out.stderr
        assert "refused to start" in out.stderr and "not the simulated one" in out.stderr
    finally:
        proc.terminate()
        proc.wait(20)
        sim.stop()
