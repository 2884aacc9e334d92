"""The client against the live console's OpenAPI: every call it makes exists with that method, its
request bodies use only documented fields, it parses the model the route documents, and every
response field it reads is documented. A server change that breaks the client fails here (the
second test shows that it would)."""
from __future__ import annotations

import copy
import re

import httpx
import pytest

from aermani_client import client as cl
from aermani_client.models import FIELDS_READ

OPTIONAL = {("POST", "/api/v1/scenes/capture")}   # the camera's route (branch h2-cam): checked once it exists


class Recorder(cl._Api):
    def __init__(self):
        self.reqs: list[cl._Req] = []

    def _send(self, req):
        self.reqs.append(req)


def every_call() -> list[cl._Req]:
    r = Recorder()
    r.info(), r.localizers(), r.scenes(), r.scene("s"), r.scene_image("s", "color"), r.capture("n")
    r.create_job("s", "put it there", "replay", idempotency_key="k"), r.job("j"), r.jobs("done")
    r.override("j", (1.0, 2.0)), r.confirm("j", 1), r.abort("j"), r.replay("j"), r.revision("j", 1)
    r.artefact("j", "overlay.png"), r.vehicle(), r.request_confirmation("j", 1, "agent", "why"), r.decline("j", 1)
    r.create_task([{"instruction": "x", "scene_id": "s"}], "two"), r.task("t"), r.tasks(), r.abort_task("t")
    return r.reqs


def _op(doc: dict, method: str, path: str) -> tuple[str, dict] | None:
    for template, ops in doc["paths"].items():
        if re.fullmatch(re.sub(r"\{[^/}]+\}", "[^/]+", template), path) and method.lower() in ops:
            return template, ops[method.lower()]
    return None


def _ref_name(schema: dict | None) -> str | None:
    schema = schema or {}
    for alt in schema.get("anyOf", []):   # an optional body: Model | None
        if "$ref" in alt:
            schema = alt
    ref = schema.get("$ref", "")
    return ref.rsplit("/", 1)[-1] or None


def contract_problems(doc: dict) -> list[str]:
    comps = doc["components"]["schemas"]
    out = []
    for req in every_call():
        path = cl.API + req.path
        found = _op(doc, req.method, path)
        if found is None:
            if (req.method, path) not in OPTIONAL:
                out.append(f"{req.method} {path}: not in the console's OpenAPI")
            continue
        template, op = found
        if isinstance(req.json, dict) and req.json:
            body = op.get("requestBody", {}).get("content", {}).get("application/json", {}).get("schema")
            props = comps.get(_ref_name(body) or "", {}).get("properties", {})
            out += [f"{req.method} {template}: body field {k!r} is not documented" for k in req.json if k not in props]
        name = getattr(req.model, "__name__", None)
        if name and req.model not in (bytes, dict):
            ok = [c for c, r in op["responses"].items() if c.startswith("2")]
            docs = {_ref_name(op["responses"][c].get("content", {}).get("application/json", {}).get("schema")) for c in ok}
            if name not in docs:
                out.append(f"{req.method} {template}: the client parses {name}, the console documents {sorted(map(str, docs))}")
    for model, fields in FIELDS_READ.items():
        props = comps.get(model, {}).get("properties")
        if props is None:
            out.append(f"component {model} is gone")
            continue
        out += [f"{model}.{f}: read by the client, not in the console's OpenAPI" for f in fields if f not in props]
    return out


@pytest.fixture(scope="module")
def openapi(console) -> dict:
    return httpx.get(console.base + "/openapi.json", timeout=30).json()


def test_the_client_matches_the_live_openapi(openapi):
    assert contract_problems(openapi) == []


@pytest.mark.parametrize("change", ["drop_job_revision", "rename_confirm", "job_response_model", "confirm_body"])
def test_a_breaking_schema_change_fails_the_contract(openapi, change):
    doc = copy.deepcopy(openapi)
    comps = doc["components"]["schemas"]
    if change == "drop_job_revision":
        del comps["Job"]["properties"]["revision"]
    elif change == "rename_confirm":
        doc["paths"]["/api/v1/jobs/{job_id}/approve"] = doc["paths"].pop("/api/v1/jobs/{job_id}/confirm")
    elif change == "job_response_model":
        doc["paths"]["/api/v1/jobs/{job_id}"]["get"]["responses"]["200"]["content"]["application/json"]["schema"] = {
            "$ref": "#/components/schemas/JobV2"}
    else:
        comps["Confirm"]["properties"] = {"revision": comps["Confirm"]["properties"]["plan_revision"]}
    assert contract_problems(doc), f"{change} should break the client"
