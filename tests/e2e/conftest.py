"""Browser tests: Debian's Chromium driven by Playwright (executable_path; never a downloaded
browser) against a real `aermani-place serve --demo` process. Each test collects the page's
console errors and uncaught exceptions and fails on any; screenshots go to
build/test-artifacts/e2e/."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from playwright.sync_api import expect

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "build" / "test-artifacts" / "e2e"
TOKEN = "e2e-token-0123456789"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def chromium_args(webgl: bool = True) -> list[str]:
    return FLAGS + ([] if webgl else ["--disable-webgl", "--disable-3d-apis"])


class Console:
    def __init__(self, root: Path, view3d: bool, env: dict | None = None):
        self.root = root
        self.port = _free_port()
        self.log = root / "serve.log"
        self.url = f"http://127.0.0.1:{self.port}/#token={TOKEN}"
        args = [sys.executable, "-m", "cli", "serve", "--demo", "--port", str(self.port), "--data", str(root / "data")]
        if not view3d:
            args.append("--no-view3d")
        self.proc = subprocess.Popen(args, cwd=ROOT, env={**os.environ, "AERMANI_SERVE_TOKEN": TOKEN, "PYTHONUNBUFFERED": "1",
                                                          **(env or {})},
                                     stdout=open(self.log, "wb"), stderr=subprocess.STDOUT)
        t_end = time.monotonic() + 120
        while "Ctrl-C stops" not in self.log.read_text(errors="replace"):
            assert self.proc.poll() is None, self.log.read_text()[-3000:]
            assert time.monotonic() < t_end, "serve --demo did not start"
            time.sleep(0.2)

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def demo_data(tmp_path_factory) -> Path:
    """Generate the demo library once; each console copies it."""
    from server.demo import ensure_demo_library
    root = tmp_path_factory.mktemp("e2e-lib")
    ensure_demo_library(root / "data" / "scenes")
    return root


def _console(demo_data, view3d: bool, env: dict | None = None) -> Console:
    root = Path(tempfile.mkdtemp(prefix="aermani-e2e-"))
    shutil.copytree(demo_data / "data" / "scenes", root / "data" / "scenes")
    return Console(root, view3d, env)


@pytest.fixture(scope="module")
def console(demo_data):
    c = _console(demo_data, view3d=False)
    yield c
    c.stop()


@pytest.fixture(scope="module")
def console3d(demo_data):
    c = _console(demo_data, view3d=True)
    yield c
    c.stop()


@pytest.fixture(scope="session")
def playwright_instance():
    if not os.path.exists(CHROMIUM):
        pytest.skip("Debian's chromium is not installed (scripts/system-deps.sh --test installs it)")
    from playwright.sync_api import sync_playwright
    with sync_playwright() as pw:
        yield pw


@pytest.fixture
def browser_factory(playwright_instance, request):
    made = []

    def make(webgl: bool = True):
        b = playwright_instance.chromium.launch(executable_path=CHROMIUM, args=chromium_args(webgl))
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


@pytest.fixture
def page_factory(browser_factory, request):
    """A page with its console errors collected; fails the test on any at teardown."""
    errors: list[str] = []
    pages = []

    def make(url: str, webgl: bool = True, ignore: tuple[str, ...] = ()):
        """ignore: substrings of console errors this page is expected to log (a refused request)."""
        b = browser_factory(webgl)
        ctx = b.new_context(viewport={"width": 1560, "height": 1100}, user_agent=None)
        page = ctx.new_page()
        page.on("console", lambda m: errors.append(f"console.{m.type}: {m.text}")
                if m.type == "error" and not any(s in m.text for s in ignore) else None)
        page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
        page.set_default_timeout(30_000)
        page.goto(url)
        pages.append(page)
        return page

    yield make
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    for i, p in enumerate(pages):
        try:
            p.screenshot(path=str(ARTIFACTS / f"{request.node.name}-end{i}.png"), full_page=True)
        except Exception:  # noqa: BLE001 - a screenshot at teardown is evidence, not the test
            pass
    assert errors == [], "the page logged errors:\n" + "\n".join(errors)


def shot(page, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path


def hold_confirm(page, ms: int = 1800, name: str = "Confirm") -> None:
    """Press and hold the Confirm button, or another hold-to-confirm one (the only way the page confirms).

    Waits for the button to be enabled first (the vehicle may still be coming up), and keeps the
    button down past `ms` until the page's hold has completed: on a loaded host the page's frames
    come late, and releasing on the clock alone released a hold the page had not yet counted."""
    btn = page.get_by_role("button", name=name, exact=True)
    expect(btn).to_be_enabled(timeout=60_000)
    btn.scroll_into_view_if_needed()
    box = btn.bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.wait_for_timeout(ms)
    expect(btn).not_to_have_class(re.compile(r"\bholding\b"), timeout=20_000)
    page.mouse.up()


def pick_scene(page, scene: str, localizer: str, instruction: str | None = None) -> None:
    """Choose the scene and the localizer (and type the instruction) as an operator does."""
    page.get_by_role("combobox", name="Scene", exact=True).select_option(scene)
    page.get_by_role("combobox", name="Localizer", exact=True).select_option(localizer)
    if instruction is not None:
        page.get_by_role("textbox", name="Instruction").fill(instruction)
    # the page ignores clicks until the chosen scene's image has loaded (its pixels would be wrong)
    page.wait_for_function(f"document.getElementById('scene-img').dataset.loadedScene === {scene!r}")


def click_scene_pixel(page, u: float, v: float, width: int, height: int) -> None:
    img = page.get_by_role("img", name="Scene image")
    box = img.bounding_box()
    img.click(position={"x": u / width * box["width"], "y": v / height * box["height"]})


def gt_pixel(console: Console, scene_id: str):
    from pipeline.bench.localizers import gt_pixel as _gt
    from pipeline.task import load_task
    return _gt(load_task(console.root / "data" / "scenes" / scene_id))


STATE = re.compile
