"""Property-based fuzzing of the whole OpenAPI (schemathesis): no 5xx, every response matches its
documented schema and status codes. Bounded (MAX_EXAMPLES per operation, a few hundred in all) to
keep the suite fast. Left out: the SSE streams (endless bodies) and vehicle/connect (it would dial
random URLs)."""
from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings

from .conftest import TOKEN

MAX_EXAMPLES = 15
_ROOT = Path(tempfile.mkdtemp(prefix="aermani-fuzz-"))


def _app():
    from pipeline.bench.sample import make_sample_task
    from pipeline.task import save_task
    from server.app import create_app
    from server.settings import ServerSettings
    save_task(make_sample_task(), _ROOT / "scenes" / "demo-sample")
    return create_app(ServerSettings(data_dir=_ROOT / "data", scenes_dir=_ROOT / "scenes", token=TOKEN, view3d=False))


APP = _app()
schema = schemathesis.openapi.from_asgi("/openapi.json", APP).exclude(path_regex=r".*/events$").exclude(
    path="/api/v1/vehicle/connect")


@pytest.fixture(scope="module")
def fuzz_client():
    from fastapi.testclient import TestClient
    with TestClient(APP, raise_server_exceptions=False) as c:
        c.post("/api/v1/jobs", json={"scene_id": "demo-sample"}, headers={"Authorization": f"Bearer {TOKEN}"})
        yield c


# Left out on purpose: positive_data_acceptance. Much of this API's validation is semantic and
# cannot be written in a JSON schema (a 16-bit PNG of the colour image's size, a pixel inside
# that scene's image, an existing scene id), so schema-valid requests are rightly refused with a
# 4xx that names the field; every other check (no 5xx, status codes, content types, response
# schemas and headers, negative data rejected, methods) runs.
CHECKS_OFF = ("positive_data_acceptance",)


@schema.parametrize()
@settings(max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_api_conforms_to_its_schema(case, fuzz_client):
    from schemathesis.specs.openapi import checks as oc
    excluded = [getattr(oc, name) for name in CHECKS_OFF]
    case.call_and_validate(session=fuzz_client, headers={"Authorization": f"Bearer {TOKEN}"}, excluded_checks=excluded)
