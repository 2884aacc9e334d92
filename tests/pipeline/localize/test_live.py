"""Live smoke tests: one real call per backend, only when that backend's key is in the environment.

    GEMINI_API_KEY=... python -m pytest tests/pipeline/localize/test_live.py -m live -v
Each call is paid. The check is that the call goes through and parses: any non-editor_* status
(a marker, or the model's own no_marker/scene_distorted) counts as a working backend."""
from __future__ import annotations

import os

import pytest

from pipeline.localize import get_localizer

from .emulators import synthetic_scene

LIVE = [  # backend, config, env vars (any one enables it)
    ("gemini", {"model": "gemini-2.5-flash-image"}, ("AERMANI_GEMINI_API_KEY", "GEMINI_API_KEY", "GOOGLE_API_KEY")),
    ("nano-banana-pro", {}, ("AERMANI_GEMINI_API_KEY", "GEMINI_API_KEY", "GOOGLE_API_KEY")),
    ("gemini-er", {}, ("AERMANI_GEMINI_API_KEY", "GEMINI_API_KEY", "GOOGLE_API_KEY")),
    ("openai", {"model": "gpt-image-1-mini", "quality": "low"}, ("AERMANI_OPENAI_API_KEY", "OPENAI_API_KEY")),
    ("qwen-image-edit", {}, ("AERMANI_FAL_KEY", "FAL_KEY")),
    ("flux-kontext", {}, ("AERMANI_FAL_KEY", "FAL_KEY")),
    ("kling", {}, ("AERMANI_FAL_KEY", "FAL_KEY")),
    ("replicate-flux-kontext", {}, ("AERMANI_REPLICATE_API_TOKEN", "REPLICATE_API_TOKEN")),
    ("replicate-qwen-image-edit", {}, ("AERMANI_REPLICATE_API_TOKEN", "REPLICATE_API_TOKEN")),
    ("http", {}, ("AERMANI_HTTP_BASE_URL",)),
    ("molmo", {}, ("AERMANI_MOLMO_BASE_URL",)),
    ("robopoint", {}, ("AERMANI_ROBOPOINT_BASE_URL",)),
]


@pytest.mark.live
@pytest.mark.parametrize("backend,config,env", LIVE, ids=[x[0] for x in LIVE])
async def test_live_backend(backend, config, env):
    if not any(os.environ.get(v) for v in env):
        pytest.skip(f"live test of {backend}: set {' or '.join(env)} to run it (it makes one paid call)")
    r = await get_localizer(backend, timeout_s=300, **config).localize(synthetic_scene(640, 480, seed=1),
                                                                       "place the object on the red box")
    assert not str(r.status).startswith("editor_"), f"{r.status}: {r.message}"
    for v in env:
        if os.environ.get(v) and len(os.environ[v]) >= 8 and "BASE_URL" not in v:
            assert os.environ[v] not in r.message and os.environ[v] not in str(r.to_json())
