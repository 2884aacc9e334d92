import pytest

from pipeline.bench.generate import GenConfig, generate_tasks


@pytest.fixture(scope="session")
def tiny_set(tmp_path_factory):
    """4 tasks (one per category) at 320x240, generated once for the session."""
    out = tmp_path_factory.mktemp("bench_tiny")
    cfg = GenConfig(width=320, height=240, border_px=20)
    generate_tasks(out, n=4, seed=0, cfg=cfg, workers=1)
    return out
