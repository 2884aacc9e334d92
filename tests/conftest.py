import os
from pathlib import Path

import pytest

SHARED_DATA = Path(os.environ.get("AERMANI_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
RGBD_REAL = SHARED_DATA / "rgbd-real"


@pytest.fixture(scope="session")
def sample_task():
    from pipeline.bench.sample import make_sample_task
    return make_sample_task()


@pytest.fixture(scope="session")
def rgbd_real() -> Path:
    if not RGBD_REAL.is_dir():
        pytest.skip(f"real RGB-D frames not found at {RGBD_REAL} (set AERMANI_SHARED_DATA)")
    return RGBD_REAL
