"""The console's CPU worker processes: a crashed worker fails only the work it had, the pool comes
back for the next job, and the backends' decode + detection gives the same answer there as in a thread."""
from __future__ import annotations

import asyncio
import os
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import pytest

from pipeline.bench.sample import make_sample_task
from pipeline.geometry import project_world
from pipeline.localize.editors.base import decode_and_detect, encode_image
from pipeline.localize.marker import MarkerConfig
from server.procs import CpuProcesses


def _die() -> None:
    os._exit(3)


def _pid() -> int:
    return os.getpid()


@pytest.fixture(scope="module")
def pool():
    p = CpuProcesses(1)
    p.warm()
    yield p
    p.shutdown()


def test_a_dead_worker_fails_its_work_and_the_pool_comes_back(pool):
    first = pool.submit(_pid).result(timeout=30)
    with pytest.raises(BrokenProcessPool):
        pool.submit(_die).result(timeout=30)
    second = pool.submit(_pid).result(timeout=60)      # a new worker, not an error for every later job
    assert second != first and second != os.getpid()


def test_decode_and_detect_in_a_worker_matches_the_thread_path(pool):
    from pipeline.bench.editsim import draw_dot
    task = make_sample_task(640, 480)
    img = task.scene.color
    uv, _ = project_world(task.p_gt_world, task.scene.intrinsics, task.scene.T_world_cam)
    png = encode_image(draw_dot(img, (float(uv[0, 0]), float(uv[0, 1])), 4.0))
    kw = dict(max_pixels=40_000_000, what="test image data", framing=None, marker_config=MarkerConfig())
    here = decode_and_detect(img, png, None, **kw)
    there = asyncio.run(_in_pool(pool, img, png, kw))
    assert here.error is None and there.error is None
    assert str(there.detection.status) == "ok"
    assert np.allclose(there.detection.pixel, here.detection.pixel, atol=1e-6)
    assert there.png_bytes == png and there.edited is None          # the PNG travels back, not the array
    assert here.edited is not None and here.edited.shape == img.shape
    bad = decode_and_detect(img, b"not an image", None, **kw)
    assert bad.error is not None and bad.error[0] == "editor_malformed"


async def _in_pool(pool, img, png, kw):
    import functools
    return await asyncio.get_running_loop().run_in_executor(
        pool, functools.partial(decode_and_detect, img, png, None, keep_image=False, **kw))


def test_a_prepared_input_gives_the_same_detection_in_a_worker(pool):
    """decode_and_detect takes a prepared input in a worker too (pickled without its quick-to-remake
    copies), and the worker sends back the outcome without the full-size arrays."""
    from pipeline.bench.editsim import _codec, _colour, draw_dot, reframe
    from pipeline.localize.marker import prepare_input
    task = make_sample_task(1280, 720)
    img = task.scene.color
    uv, _ = project_world(task.p_gt_world, task.scene.intrinsics, task.scene.T_world_cam)
    uv = (float(uv[0, 0]), float(uv[0, 1]))
    rng = np.random.default_rng(0)
    edited, _ = reframe(_colour(draw_dot(img, uv, 7.0), rng)[0], "pad_square", rng, [uv])
    jpeg = encode_image(_codec(edited, ".jpg", 85), "jpeg")
    kw = dict(max_pixels=40_000_000, what="test image data", framing=None, marker_config=MarkerConfig())
    prep = prepare_input(img)                    # pickled into the worker with what it made
    here = decode_and_detect(img, jpeg, None, **kw)
    there = asyncio.run(_in_pool(pool, prep, jpeg, kw))
    assert here.error is None and there.error is None
    assert str(here.detection.status) == "ok" and str(there.detection.status) == "ok"
    assert there.detection.pixel == here.detection.pixel
    assert np.array_equal(there.detection.warp, here.detection.warp)
    a, b = here.detection.summary(), there.detection.summary()
    a["registration"].pop("ms"), b["registration"].pop("ms")
    assert a == b                                       # the whole outcome and its evidence summary
    # the full-size arrays stay in the worker (the caller reads none of them); the thread path keeps them
    assert there.detection.registered is None and there.detection.marker_mask is None
    assert here.detection.registered is not None and here.detection.marker_mask is not None
