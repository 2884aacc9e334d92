"""Headless Chromium for the browser tests: Debian's /usr/bin/chromium driven by Playwright (never a
browser download), with the flags seen working on these machines (docs/platform-notes), plus the
page's console errors collected so a JS exception fails a test, and helpers for the viser view.

    from playwright.sync_api import sync_playwright
    from tests.e2e.browser import launch_chromium, new_page

    with sync_playwright() as p:
        browser = launch_chromium(p)
        page, errors = new_page(browser)          # 1280x720
        page.goto(url)
        ...
        errors.assert_none()
"""
from __future__ import annotations

import base64
import io
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ARTIFACTS = Path(__file__).resolve().parents[2] / "build" / "test-artifacts"

# Root, no GPU, no network: SwiftShader for WebGL, nothing phoning home. Playwright gives every
# launch() a fresh temporary profile (user-data-dir) of its own.
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic",
    "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
]


def chromium_path() -> str | None:
    """Debian's chromium binary, or None when it is not installed."""
    for cand in ("chromium", "chromium-browser"):
        p = shutil.which(cand)
        if p:
            return p
    return "/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None


def launch_chromium(playwright, *, extra_args: list[str] | None = None, **kwargs):
    """playwright.chromium.launch() on the system Chromium with CHROMIUM_FLAGS. Raises
    FileNotFoundError with what to install when Chromium is missing."""
    exe = chromium_path()
    if exe is None:
        raise FileNotFoundError("no chromium binary: install the Debian package (scripts/system-deps.sh --test)")
    return playwright.chromium.launch(executable_path=exe, headless=True,
                                      args=CHROMIUM_FLAGS + list(extra_args or []), **kwargs)


@dataclass
class PageErrors:
    """Console errors and uncaught exceptions of one page (and its frames)."""

    console: list[str] = field(default_factory=list)
    exceptions: list[str] = field(default_factory=list)
    ignore: tuple[str, ...] = ()   # substrings of messages not ours to fix (e.g. a vendored viewer)

    def _keep(self, text: str) -> bool:
        return not any(s in text for s in self.ignore)

    def all(self) -> list[str]:
        return [t for t in self.console + self.exceptions if self._keep(t)]

    def assert_none(self) -> None:
        errs = self.all()
        assert not errs, "errors in the page's console:\n" + "\n".join(errs)


def new_page(browser, width: int = 1280, height: int = 720, ignore: tuple[str, ...] = ()):
    """A page in a fresh context at width x height, with its errors collected."""
    ctx = browser.new_context(viewport={"width": width, "height": height})
    page = ctx.new_page()
    errors = PageErrors(ignore=ignore)
    page.on("console", lambda m: errors.console.append(f"{m.type}: {m.text} @ {m.location}") if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.exceptions.append(f"pageerror: {e}"))
    return page, errors


# ------------------------------------------------------------------ viser
_HAS_NODES = """(names) => {
  const t = window.__viserSceneTree;
  if (!t) return false;
  const s = t.getState();
  return names.every((n) => n in s);
}"""


_OPAQUE = """() => {
  const cs = [...document.querySelectorAll('canvas')].sort((a, b) => b.width * b.height - a.width * a.height);
  return cs.length > 0 && cs[0].width > 0 && getComputedStyle(cs[0]).opacity === '1';
}"""


def wait_for_viser(frame, nodes: tuple[str, ...] = (), timeout_ms: float = 30_000, opaque: bool = True) -> None:
    """Wait until the viser client in `frame` (a Page or Frame) is connected and holds `nodes`, and
    (opaque) its canvas has finished fading in (viser fades it from 0 to 1 over ~2 s after connecting).

    The client exposes its scene tree as window.__viserSceneTree for end-to-end tests; a node is
    there once its message arrived (it is drawn on the next frame)."""
    frame.wait_for_function(_HAS_NODES, arg=list(nodes), timeout=timeout_ms)
    if opaque:
        frame.wait_for_function(_OPAQUE, timeout=timeout_ms)


def canvas_rgb(frame, keep_alpha: bool = False) -> np.ndarray:
    """The viser WebGL canvas's own pixels (H, W, 3) uint8, read with toDataURL (viser keeps the
    drawing buffer), so HTML overlays such as labels and panels are not in it."""
    from PIL import Image

    url = frame.evaluate("""() => {
      const cs = [...document.querySelectorAll('canvas')];   // viser has a 0x0 helper canvas too
      cs.sort((a, b) => b.width * b.height - a.width * a.height);
      return cs.length ? cs[0].toDataURL('image/png') : null;
    }""")
    if not url or "," not in url or len(url) < 100:
        raise AssertionError("no rendered canvas in the page")
    data = base64.b64decode(url.split(",", 1)[1])
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGBA"))[..., :3] if not keep_alpha else \
        np.asarray(Image.open(io.BytesIO(data)).convert("RGBA"))


def colour_fraction(img: np.ndarray, rgb, tol: int = 40) -> float:
    """Fraction of pixels within `tol` (max abs difference per channel) of colour `rgb`."""
    d = np.abs(img.astype(np.int16) - np.asarray(rgb, np.int16)).max(axis=-1)
    return float(np.count_nonzero(d <= tol)) / d.size


def dismiss_viser_notifications(frame) -> None:
    """Close viser's toasts (e.g. "Software WebGL rendering detected", shown under SwiftShader and
    never on a GPU) so that screenshots show the scene."""
    frame.evaluate("""() => document.querySelectorAll('.mantine-Notification-closeButton, .mantine-Notifications-root button')
                        .forEach((b) => b.click())""")


def wait_for_node_shown(frame, name: str, shown: bool = True, timeout_ms: float = 30_000) -> None:
    """Wait until the viser client has node `name` with the given effective visibility (its own
    and its parents')."""
    frame.wait_for_function("""([n, v]) => {
      const t = window.__viserSceneTree; if (!t) return false;
      const s = t.getState()[n];
      return v ? (s !== undefined && s.effectiveVisibility === true) : (s === undefined || s.effectiveVisibility === false);
    }""", arg=[name, shown], timeout=timeout_ms)
