"""The self-hosted `http` backend against the reference server (scripts/serve_diffusers_editor.py)
with the diffusers pipeline faked, and the replay backend + save_replay."""
from __future__ import annotations

import importlib.util
import json
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.localize import get_localizer
from pipeline.localize.editors.replay import save_replay
from pipeline.prompt import edit_prompt

from .conftest import FAST, assert_near
from .emulators import draw_edit, png_bytes, synthetic_scene

ROOT = Path(__file__).resolve().parents[3]
INSTR = "place the cup on the shelf"


def load_server_module():
    spec = importlib.util.spec_from_file_location("serve_diffusers_editor", ROOT / "scripts" / "serve_diffusers_editor.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class FakeOutput:
    def __init__(self, images):
        self.images = images


class FakeQwenPipe:
    """Same call shape as QwenImageEditPipeline: returns ~1 MP output with a dot at `goal` (input px)."""

    def __init__(self, goal):
        self.goal = goal
        self.calls = []

    def __call__(self, image, prompt, negative_prompt=None, true_cfg_scale=4.0, num_inference_steps=50, generator=None, **kw):
        from PIL import Image
        self.calls.append(dict(prompt=prompt, negative_prompt=negative_prompt, true_cfg_scale=true_cfg_scale,
                               steps=num_inference_steps, size=image.size, **kw))
        rgb = np.asarray(image.convert("RGB"))
        out = draw_edit(rgb, (1184, 896), self.goal)
        return FakeOutput([Image.fromarray(out)])


class FakeKontextPipe(FakeQwenPipe):
    def __call__(self, image, prompt, guidance_scale=3.5, num_inference_steps=28, width=None, height=None, generator=None):
        from PIL import Image
        self.calls.append(dict(prompt=prompt, width=width, height=height, steps=num_inference_steps))
        rgb = np.asarray(image.convert("RGB"))
        out = draw_edit(rgb, (width or 1024, height or 1024), self.goal)
        return FakeOutput([Image.fromarray(out)])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def served():
    """Start the reference server's app with a faked pipeline under uvicorn on 127.0.0.1."""
    import uvicorn
    mod = load_server_module()
    servers = []

    def start(pipe, kind="qwen", api_key=None):
        editor = mod.DiffusersEditor(kind, pipe=pipe, device="cpu")
        port = _free_port()
        server = uvicorn.Server(uvicorn.Config(mod.create_app(editor, api_key=api_key), host="127.0.0.1", port=port,
                                               log_level="warning", lifespan="off"))
        th = threading.Thread(target=server.run, daemon=True)
        th.start()
        t0 = time.monotonic()
        while not server.started and time.monotonic() - t0 < 10:
            time.sleep(0.02)
        servers.append((server, th))
        return f"http://127.0.0.1:{port}"
    yield start
    for server, th in servers:
        server.should_exit = True
        th.join(5)


async def test_http_backend_with_reference_server_qwen(served, scene):
    goal = (222.0, 333.0)
    pipe = FakeQwenPipe(goal)
    url = served(pipe)
    r = await get_localizer("http", base_url=url, **FAST).localize(scene, INSTR)
    assert_near(r, goal)
    (call,) = pipe.calls
    assert call["prompt"] == edit_prompt(INSTR)
    assert call["negative_prompt"] == " " and call["true_cfg_scale"] == 4.0   # true CFG actually on
    assert call["size"] == (640, 480)
    assert r.evidence["provider_meta"]["sizes"] == {"in_size": [640, 480], "proc_size": [1184, 896], "out_size": [1184, 896]}


async def test_http_backend_kontext_passes_the_bucket_size(served, scene):
    goal = (600.0, 50.0)
    pipe = FakeKontextPipe(goal)
    url = served(pipe, kind="kontext")
    r = await get_localizer("http", base_url=url, params={"steps": 4, "seed": 1}, **FAST).localize(scene, INSTR)
    assert_near(r, goal)
    assert (pipe.calls[0]["width"], pipe.calls[0]["height"]) == (1184, 880)
    assert pipe.calls[0]["steps"] == 4


async def test_http_backend_token_and_server_errors(served, scene):
    url = served(FakeQwenPipe((10, 10)), api_key="server-token-abcdef123456")
    r = await get_localizer("http", base_url=url, **{**FAST, "api_key": "wrong-token-abcdef123456"}).localize(scene, INSTR)
    assert r.status == "editor_auth"
    ok = await get_localizer("http", base_url=url, **{**FAST, "api_key": "server-token-abcdef123456"}).localize(scene, INSTR)
    assert ok.ok
    bad = await get_localizer("http", base_url=url, params={"evil": 1},
                              **{**FAST, "api_key": "server-token-abcdef123456"}).localize(scene, INSTR)
    assert bad.status == "editor_error" and "params may only hold" in bad.message


@pytest.mark.filterwarnings("ignore:Using `httpx` with `starlette.testclient`")
def test_reference_server_request_handling():
    """The server's validation, with starlette's TestClient (no network, pipeline faked)."""
    from starlette.testclient import TestClient
    mod = load_server_module()

    class Boom:
        def __call__(self, **kw):
            raise RuntimeError("CUDA out of memory")
    client = TestClient(mod.create_app(mod.DiffusersEditor("qwen", pipe=Boom(), device="cpu")))
    assert client.get("/health").json()["ok"]
    assert client.post("/edit", content=b"not json").status_code == 400
    assert client.post("/edit", json={"image": "!!!", "prompt": "x"}).json()["error"].startswith("image must be")
    assert client.post("/edit", json={"image": "", "prompt": ""}).status_code == 400
    import base64
    img = base64.b64encode(png_bytes(synthetic_scene(200, 150))).decode()
    r = client.post("/edit", json={"image": img, "prompt": "add a dot"})
    assert r.status_code == 500 and "CUDA out of memory" in r.json()["error"]
    big = mod.create_app(mod.DiffusersEditor("qwen", pipe=Boom(), device="cpu"), max_request_bytes=1000)
    assert TestClient(big).post("/edit", json={"image": img, "prompt": "x"}).status_code == 413


# ----------------------------------------------------------------------------- replay
async def test_save_replay_then_replay_reproduces_the_pixel(gemini_emu, scene, tmp_path):
    gemini_emu.dot = (480.0, 60.0)
    live = await get_localizer("gemini", base_url=gemini_emu.url, **FAST).localize(scene, INSTR)
    assert live.ok
    path = save_replay(live, tmp_path / "replay", "task-007")
    assert path == tmp_path / "replay" / "task-007.png"
    side = json.loads((tmp_path / "replay" / "task-007.json").read_text())
    assert side["backend"] == "gemini" and side["status"] == "ok"
    rep = get_localizer("replay", folder=tmp_path / "replay")
    r = await rep.localize(scene, INSTR, task_id="task-007")
    assert r.ok and r.backend == "replay"
    assert np.hypot(r.pixel[0] - live.pixel[0], r.pixel[1] - live.pixel[1]) < 0.5
    assert r.model_id == "gemini-3-pro-image-preview"


async def test_replay_of_padded_openai_edit(openai_emu, scene, tmp_path):
    goal = (100.0, 400.0)
    openai_emu.dot_fn = lambda rw, rh: ((goal[0] + 40) * rw / 720, goal[1] * rh / 480)
    live = await get_localizer("openai", base_url=openai_emu.url, **FAST).localize(scene, INSTR)
    save_replay(live, tmp_path, "t1")
    r = await get_localizer("replay", folder=tmp_path).localize(scene, INSTR, task_id="t1")
    assert_near(r, goal)


async def test_replay_missing_file_is_a_clear_editor_error(scene, tmp_path):
    r = await get_localizer("replay", folder=tmp_path).localize(scene, INSTR, task_id="nope")
    assert r.status == "editor_error" and "no recorded edit for task 'nope'" in r.message


async def test_replay_corrupt_file(scene, tmp_path):
    (tmp_path / "bad.png").write_bytes(png_bytes(scene)[:500])
    r = await get_localizer("replay", folder=tmp_path).localize(scene, INSTR, task_id="bad")
    assert r.status == "editor_malformed"


async def test_replay_needs_task_id_and_folder(scene, tmp_path):
    from pipeline.errors import InputError
    with pytest.raises(InputError):
        await get_localizer("replay", folder=tmp_path).localize(scene, INSTR)
    with pytest.raises(InputError):
        await get_localizer("replay", folder=tmp_path).localize(scene, INSTR, task_id="../etc/passwd")
    with pytest.raises(InputError):
        get_localizer("replay")


def test_save_replay_of_a_failure_writes_only_the_record(tmp_path):
    from pipeline.errors import Status
    from pipeline.localize import LocalizationResult
    res = LocalizationResult(None, Status.EDITOR_BLOCKED, "gemini", "m", "refused")
    assert save_replay(res, tmp_path, "t9") is None
    assert json.loads((tmp_path / "t9.json").read_text())["status"] == "editor_blocked"
    assert not (tmp_path / "t9.png").exists()
