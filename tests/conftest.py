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


@pytest.fixture
async def connected_executor():
    """`await make(url, connect_timeout_s, wrap_send=None, **cfg)`: an executor connected to `url`;
    all closed after the test (tests/vehicle's simulated vehicle, tests/px4's PX4 SITL)."""
    from vehicle.executor import Executor, ExecutorConfig
    made = []

    async def make(url: str, connect_timeout_s: float, wrap_send=None, **cfg) -> Executor:
        ex = Executor(ExecutorConfig(connection_url=url, connect_timeout_s=connect_timeout_s, **cfg), wrap_send=wrap_send)
        made.append(ex)
        await ex.connect()
        return ex

    yield make
    for ex in made:
        await ex.close()
