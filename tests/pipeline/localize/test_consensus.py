"""Consensus: N concurrent samples, clustering, agreement score, disagreement -> ambiguous_marker."""
from __future__ import annotations

import itertools
import time

import numpy as np

from pipeline.errors import Status
from pipeline.localize import LocalizationResult, get_localizer
from pipeline.localize.consensus import ConsensusLocalizer, cluster_points

from .conftest import FAST


class Scripted:
    name = "scripted"
    model_id = "m"

    def __init__(self, pixels, delay_s=0.0):
        self.it = itertools.cycle(pixels)
        self.delay_s = delay_s
        self.calls = 0

    async def localize(self, image_rgb, instruction, **context):
        import asyncio
        self.calls += 1
        p = next(self.it)
        await asyncio.sleep(self.delay_s)
        if isinstance(p, Status):
            return LocalizationResult(None, p, self.name, "m", f"failed {p}")
        return LocalizationResult(p, Status.OK, self.name, "m", "", evidence={"edited_image": np.zeros((2, 2, 3), np.uint8)})


def test_cluster_points():
    cl = cluster_points([(0, 0), (1, 1), (100, 100), (2, 0)], radius_px=5)
    assert [sorted(c.tolist()) for c in cl] == [[0, 1, 3], [2]]


async def test_agreeing_samples(scene):
    inner = Scripted([(100, 100), (102, 101), (99, 98), (300, 300), (101, 100)])
    r = await ConsensusLocalizer(inner, n=5, radius_px=10).localize(scene, "x")
    assert r.ok and r.evidence["agreement"] == 0.8
    assert abs(r.pixel[0] - 101) <= 1 and abs(r.pixel[1] - 100) <= 1
    assert "edited_image" in r.evidence and inner.calls == 5


async def test_disagreement_is_ambiguous_not_a_silent_pick(scene):
    inner = Scripted([(100, 100), (300, 300), (500, 100), (100, 102), (300, 302)])
    r = await ConsensusLocalizer(inner, n=5, radius_px=10, min_agreement=0.6).localize(scene, "x")
    assert r.status == "ambiguous_marker" and r.pixel is None
    assert r.evidence["agreement"] == 0.4 and len(r.evidence["clusters"]) == 3


async def test_failed_samples_count_against_agreement(scene):
    inner = Scripted([(100, 100), Status.EDITOR_BLOCKED, Status.EDITOR_BLOCKED, (101, 100)])
    r = await ConsensusLocalizer(inner, n=4, radius_px=10, min_agreement=0.6).localize(scene, "x")
    assert r.status == "ambiguous_marker"
    all_fail = await ConsensusLocalizer(Scripted([Status.EDITOR_QUOTA]), n=3).localize(scene, "x")
    assert all_fail.status == "editor_quota" and "3/3" not in all_fail.message


async def test_samples_run_concurrently(scene):
    inner = Scripted([(10, 10)], delay_s=0.3)
    t0 = time.perf_counter()
    r = await ConsensusLocalizer(inner, n=8).localize(scene, "x")
    assert r.ok and time.perf_counter() - t0 < 0.9


async def test_consensus_over_the_gemini_emulator(gemini_emu, scene):
    gemini_emu.dot = (250.0, 250.0)
    r = await get_localizer("consensus", backend="gemini", n=3, base_url=gemini_emu.url, **FAST).localize(scene, "x")
    assert r.ok and r.evidence["agreement"] == 1.0 and r.backend == "consensus(gemini)"
    assert len(gemini_emu.requests) == 3


async def test_cli_style_string_config(scene):
    inner = Scripted([(50, 50)])
    r = await ConsensusLocalizer(inner, n="3", min_agreement="0.5", radius_px="8").localize(scene, "x")
    assert r.ok and r.evidence["n"] == 3 and r.evidence["radius_px"] == 8.0
