"""A recording scrubbed in the page (Chromium against `serve --demo` with a TUM recording written
by the tests' helpers from the real RGB-D frames, a known moving camera): the camera panel's
"Recording time" slider moves the preview, Capture takes the frame at the slider's time, and the
stored scene is that frame's colour with the trajectory's T_world_cam at its time (1 mm / 0.1 deg)."""
from __future__ import annotations

import httpx
import numpy as np
import pytest
from playwright.sync_api import expect

from pipeline.pose_stream import rotation_angle_deg
from pipeline.task import load_task

from ..vehicle.camera import recordings as R
from .conftest import ARTIFACTS, _console, shot

T0 = 1700000000.0


@pytest.fixture(scope="module")
def recording(rgbd_real, tmp_path_factory):
    d = tmp_path_factory.mktemp("e2e-rec")
    sc = R.real_scene(rgbd_real)
    return sc, R.write_tum(d / "tum", sc), R.write_intrinsics(d / "intr.json", sc)


@pytest.fixture(scope="module")
def rec_console(demo_data, recording):
    _, tum, intr = recording
    c = _console(demo_data, view3d=False, env={"AERMANI_SERVE_CAMERA_RECORDING": str(tum),
                                                "AERMANI_SERVE_CAMERA_INTRINSICS": str(intr)})
    yield c
    c.stop()


def _preview_at(page, at_s: float) -> None:
    page.wait_for_function(f"document.getElementById('camera-preview').dataset.atS === String({at_s}) && "
                           "document.getElementById('camera-preview').naturalWidth > 0")


def test_the_slider_scrubs_the_recording_and_capture_takes_that_frame(page_factory, rec_console, recording):
    sc, _, _ = recording
    page = page_factory(rec_console.url)
    slider = page.get_by_role("slider", name="Recording time")
    expect(slider).to_be_visible()
    expect(page.locator("#camera-status")).to_contain_text("recording tum (tum,")
    dur = sc.colour_t[-1] - sc.colour_t[0]
    assert float(slider.get_attribute("max")) == pytest.approx(dur, abs=1e-5)
    _preview_at(page, 0)
    first = page.locator("#camera-preview").screenshot()
    i = 3
    at = round(sc.colour_t[i] - sc.colour_t[0] + 0.002, 3)   # a little past frame 3: the nearest is taken
    slider.fill(str(at))
    expect(page.locator("#recording-time-value")).to_have_text(f"{at:.3f} s / {dur:.3f} s")
    _preview_at(page, at)
    t_frame = sc.colour_t[i] - sc.colour_t[0]
    expect(page.locator("#recording-frame")).to_have_text(f"showing the frame at {t_frame:.3f} s")
    assert page.locator("#camera-preview").screenshot() != first      # the preview moved with the slider
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.locator("#camera-card").screenshot(path=str(ARTIFACTS / "recording-panel.png"))

    before = page.locator("#scene").input_value()
    page.get_by_role("button", name="Capture", exact=True).click()
    page.wait_for_function("(b) => document.getElementById('scene').value !== b && "
                           "document.getElementById('scene').value.startsWith('cap-')", arg=before)
    sid = page.locator("#scene").input_value()
    expect(page.locator("#scene-note")).to_contain_text(f"taken from recording tum at {t_frame:.3f} s")
    expect(page.locator("#camera-status")).to_contain_text(f"captured Recording {t_frame:.3f} s")
    shot(page, "recording-captured")

    d = httpx.get(f"{rec_console.base}/api/v1/scenes/{sid}").json()
    assert d["source"] == "capture" and d["camera"] == "recording"
    assert abs(d["recording"]["t_s"] - sc.colour_t[i]) < 2e-6
    task = load_task(rec_console.root / "data" / "scenes" / sid)
    assert np.array_equal(task.scene.color, sc.colours[i])
    T, T_true = task.scene.T_world_cam, R.T_world_cam(sc.colour_t[i] - T0)
    assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 1e-3
    assert rotation_angle_deg(T[:3, :3], T_true[:3, :3]) < 0.1
