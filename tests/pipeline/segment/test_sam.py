"""The SAM backends with a tiny randomly initialised SAM 2 built from its config: the real
loading (from_pretrained of a saved checkpoint), pre- and post-processing in-process (`sam`), and
the `sam-http` client against the real scripts/serve_sam.py serving that model on CPU over
127.0.0.1. Needs torch + transformers (the `sam-test` extra); skipped without them."""
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the sam tests need torch (pip install -e '.[sam-test]')")
pytest.importorskip("transformers", reason="the sam tests need transformers (pip install -e '.[sam-test]')")

from pipeline.errors import Status  # noqa: E402
from pipeline.geometry import CameraIntrinsics, RGBDFrame  # noqa: E402
from pipeline.segment import SegmentPrompt, get_segmenter, segmenter_configured  # noqa: E402
from pipeline.segment.sam import SamEngine  # noqa: E402

from .tiny_sam import SIDE, make_tiny_sam2  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory):
    return make_tiny_sam2(tmp_path_factory.mktemp("tiny_sam2"))


@pytest.fixture(scope="session")
def engine(tiny_ckpt):
    return SamEngine.load(str(tiny_ckpt), "cpu")


@pytest.fixture(scope="session")
def frame():
    rng = np.random.default_rng(1)
    img = (rng.random((240, 320, 3)) * 255).astype(np.uint8)
    img[80:160, 100:200] = (200, 40, 30)
    depth = np.full((240, 320), 0.8, np.float32)
    return RGBDFrame(img, depth, CameraIntrinsics(300, 300, 159.5, 119.5, 320, 240))


def test_loading_reads_the_checkpoint_and_its_preprocessor_config(engine, tiny_ckpt):
    assert engine.family == "sam2" and engine.side == SIDE and not engine.understands_text
    assert np.allclose(engine.mean, [0.485, 0.456, 0.406]) and np.allclose(engine.std, [0.229, 0.224, 0.225])
    assert type(engine.point_model).__name__ == "Sam2Model"


def test_preprocessing_resizes_and_normalises(engine):
    img = np.full((240, 320, 3), 128, np.uint8)
    x = engine.preprocess(img)
    assert tuple(x.shape) == (1, 3, SIDE, SIDE)
    expect = (128 / 255 - engine.mean) / engine.std
    assert np.allclose(x[0, :, 5, 7].numpy(), expect, atol=1e-5)
    assert np.allclose(engine.scale_xy(np.array([[160.0, 60.0]]), (240, 320)), [[SIDE / 2, SIDE / 4]])


def test_postprocessing_puts_low_res_logits_back_on_the_image_grid(engine):
    low = torch.full((1, SIDE // 4, SIDE // 4), -5.0)
    low[0, 8:16, 4:12] = 5.0              # a square on the 32x32 grid = rows 60..120, cols 40..120 at 240x320
    m = engine.postprocess(low, (240, 320))[0]
    assert m.shape == (240, 320) and m.dtype == bool
    ys, xs = np.nonzero(m)
    assert abs(ys.min() - 60) <= 4 and abs(ys.max() - 119) <= 4 and abs(xs.min() - 40) <= 6 and abs(xs.max() - 119) <= 6


def test_the_tiny_model_runs_end_to_end_on_points_and_boxes(engine, frame):
    a = engine.predict(frame.color, [(150, 120)])
    b = engine.predict(frame.color, [(150, 120)])
    assert a.status in (Status.OK, Status.NO_OBJECT) and len(a.extra["iou_scores"]) == 3   # one click: 3 candidates
    if a.mask is not None:
        assert a.mask.shape == (240, 320) and np.array_equal(a.mask, b.mask)
    c = engine.predict(frame.color, [], box=(100, 80, 200, 160))
    assert len(c.extra["iou_scores"]) == 1
    assert engine.predict(frame.color, [], text="red box").status == Status.BAD_PROMPT   # SAM 2 reads no names


def test_sam_segmenter_in_process(tiny_ckpt, frame, engine):
    assert segmenter_configured("sam") == (True, "")
    seg = get_segmenter("sam", model=str(tiny_ckpt), device="cpu")
    import asyncio
    r = asyncio.run(seg.segment(frame, SegmentPrompt(box=(100, 80, 200, 160))))
    ref = engine.predict(frame.color, [], box=(100, 80, 200, 160))
    assert r.status == ref.status and r.backend == "sam" and r.evidence["family"] == "sam2"
    if r.mask is not None:
        assert np.array_equal(r.mask, ref.mask)
    out = asyncio.run(seg.segment(frame, SegmentPrompt(points=[(400, 10)])))
    assert out.status == Status.BAD_PROMPT and "outside the 320x240" in out.message
    missing = get_segmenter("sam", model=str(tiny_ckpt.parent / "nope"), device="cpu")
    r = asyncio.run(missing.segment(frame, SegmentPrompt(points=[(10, 10)])))
    assert r.status == Status.SEGMENTER_ERROR and "could not load" in r.message


# -- sam-http against the real server script
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def server(tiny_ckpt):
    import httpx
    port = _free_port()
    env = dict(os.environ, HF_HUB_OFFLINE="1", AERMANI_SAM_API_KEY="s3cret")
    p = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "serve_sam.py"), "--model", str(tiny_ckpt),
                          "--device", "cpu", "--host", "127.0.0.1", "--port", str(port)],
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 120
    while time.time() < deadline:
        if p.poll() is not None:
            pytest.fail(f"serve_sam.py exited: {p.stdout.read()}")
        try:
            if httpx.get(f"{url}/health", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.3)
    else:
        p.kill()
        pytest.fail("serve_sam.py did not come up within 120 s")
    yield url
    p.terminate()
    p.wait(10)


def _run(seg, frame, prompt):
    import asyncio
    return asyncio.run(seg.segment(frame, prompt))


def test_http_client_gets_the_same_mask_as_in_process(server, frame, engine):
    import httpx
    assert httpx.get(f"{server}/health").json() == {"ok": True, "model": str(engine.model_id), "family": "sam2", "text": False}
    seg = get_segmenter("sam-http", url=server, api_key="s3cret")
    for prompt, kw in [(SegmentPrompt(box=(100, 80, 200, 160)), {"box": (100.0, 80.0, 200.0, 160.0)}),
                       (SegmentPrompt(points=[(150, 120)]), {"points": [(150.0, 120.0)]})]:
        r = _run(seg, frame, prompt)
        ref = engine.predict(frame.color, kw.get("points", []), None, kw.get("box"))
        assert r.status == ref.status, r.message
        if ref.mask is not None and ref.mask.any():
            assert r.mask.shape == (240, 320) and np.array_equal(r.mask, ref.mask)
            assert abs(r.score - ref.score) < 1e-4 and r.evidence["family"] == "sam2"


def test_http_statuses(server, frame):
    seg = get_segmenter("sam-http", url=server, api_key="s3cret")
    r = _run(seg, frame, SegmentPrompt(text="mug"))
    assert r.status == Status.BAD_PROMPT and "does not segment by name" in r.message
    r = _run(get_segmenter("sam-http", url=server, api_key="wrong"), frame, SegmentPrompt(points=[(5, 5)]))
    assert r.status == Status.SEGMENTER_ERROR and "refused the token" in r.message
    r = _run(seg, frame, SegmentPrompt(points=[(999, 5)]))
    assert r.status == Status.BAD_PROMPT and "outside" in r.message
    down = get_segmenter("sam-http", url=f"http://127.0.0.1:{_free_port()}", retries=0)
    r = _run(down, frame, SegmentPrompt(points=[(5, 5)]))
    assert r.status == Status.SEGMENTER_ERROR and "cannot reach" in r.message


def test_server_rejects_malformed_requests(server):
    import httpx
    h = {"Authorization": "Bearer s3cret"}
    assert httpx.post(f"{server}/segment", content=b"nope", headers=h).status_code == 400
    r = httpx.post(f"{server}/segment", json={"image": "!!", "points": [[1, 2]]}, headers=h)
    assert r.status_code == 400 and "base64" in r.json()["error"]
    r = httpx.post(f"{server}/segment", json={"image": "", "box": [5, 5, 5, 9]}, headers=h)
    assert r.status_code == 400 and "x1 > x0" in r.json()["error"]
    r = httpx.post(f"{server}/segment", json={"image": ""}, headers=h)
    assert r.status_code == 400 and "points, a box or a text" in r.json()["error"]


def test_sam_http_configuration(monkeypatch):
    monkeypatch.delenv("AERMANI_SAM_URL", raising=False)
    ok, why = segmenter_configured("sam-http")
    assert not ok and "AERMANI_SAM_URL" in why
    monkeypatch.setenv("AERMANI_SAM_URL", "http://127.0.0.1:1")
    assert segmenter_configured("sam-http") == (True, "")
    assert "s3" not in repr(get_segmenter("sam-http", api_key="s3cret"))


# -- names: a tiny SAM 3 (detector + masks from text)
@pytest.fixture(scope="session")
def tiny_sam3(tmp_path_factory):
    from .tiny_sam import make_tiny_sam3
    return make_tiny_sam3(tmp_path_factory.mktemp("tiny_sam3"))


def test_sam3_text_prompt_runs_the_detector_and_thresholds_its_scores(tiny_sam3, frame):
    eng = SamEngine.load(str(tiny_sam3), "cpu", prompts=("text",))
    assert eng.family == "sam3" and eng.understands_text and type(eng.text_model).__name__ == "Sam3Model"
    low = eng.predict(frame.color, [], text="red box", text_threshold=0.0)
    assert low.extra["n_detections"] == 8                                  # every query passes a 0 threshold
    assert low.status in (Status.OK, Status.AMBIGUOUS_OBJECT)
    if low.status == Status.OK:
        assert low.mask.shape == (240, 320)
    high = eng.predict(frame.color, [], text="red box", text_threshold=0.999)
    assert high.status == Status.NO_OBJECT and "no 'red box' found" in high.message
    assert eng.predict(frame.color, [(10, 10)]).status == Status.BAD_PROMPT   # loaded for names only
    seg = get_segmenter("sam", engine=eng, text_threshold="0.999")
    import asyncio
    r = asyncio.run(seg.segment(frame, SegmentPrompt(text="red box")))
    assert r.status == Status.NO_OBJECT and r.evidence["family"] == "sam3"
