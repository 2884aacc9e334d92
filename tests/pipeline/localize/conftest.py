from __future__ import annotations

import numpy as np
import pytest

from .emulators import (FalEmulator, GeminiEmulator, OpenAIEmulator, ReplicateEmulator,
                        synthetic_scene)

KEY = "test-key-0123456789abcdef"

# Short everything: the suite must not sleep its way through retries.
FAST = dict(api_key=KEY, timeout_s=10.0, max_retries=3, backoff_base_s=0.01, backoff_max_s=0.05,
            poll_interval_s=0.02)
FAST_NOKEY = {k: v for k, v in FAST.items() if k != "api_key"}


@pytest.fixture(scope="session")
def scene() -> np.ndarray:
    return synthetic_scene(640, 480, seed=3)


@pytest.fixture
def gemini_emu():
    with GeminiEmulator(api_key=KEY) as e:
        yield e


@pytest.fixture
def openai_emu():
    with OpenAIEmulator(api_key=KEY) as e:
        yield e


@pytest.fixture
def fal_emu():
    with FalEmulator(api_key=KEY) as e:
        yield e


@pytest.fixture
def replicate_emu():
    with ReplicateEmulator(api_key=KEY) as e:
        yield e


def assert_near(result, expected, tol_px: float = 2.0):
    assert result.status == "ok", (result.status, result.message)
    assert result.pixel is not None
    d = float(np.hypot(result.pixel[0] - expected[0], result.pixel[1] - expected[1]))
    assert d <= tol_px, f"pixel {result.pixel} is {d:.2f} px from {expected}"


def assert_no_key(result, key: str = KEY):
    import json
    blob = json.dumps(result.to_json(), default=str) + result.message
    assert key not in blob
