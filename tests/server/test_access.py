"""Who may read (issue #25): on loopback reads stay open; bound beyond it, every GET, event stream
and image needs the operator's token, the read-only token or the session cookie - and the read-only
token never mutates."""
from __future__ import annotations

import re

import httpx
import pytest

from .conftest import TOKEN, wait_state

READ = "read-token-0123456789"


def _other(c, headers: dict | None = None, cookies: dict | None = None):
    """Another client of the same running app (its lifespan is the first client's)."""
    from fastapi.testclient import TestClient
    return TestClient(c.app, raise_server_exceptions=False, headers=headers, cookies=cookies)


def _gets(client, job_id: str, scene_id: str) -> list[str]:
    """Every GET path of the API with its parameters filled in (the streams among them)."""
    paths = []
    for template, ops in client.get("/openapi.json").json()["paths"].items():
        if "get" not in ops:
            continue
        p = template.replace("{job_id}", job_id).replace("{scene_id}", scene_id)
        p = re.sub(r"\{name\}", "color.png" if "/scenes/" in p else "overlay.png", p)
        if "{" in p:
            continue
        paths.append(p)
    return paths


def test_beyond_loopback_every_read_needs_a_token(client_factory):
    c = client_factory(host="0.0.0.0", read_token=READ)
    j = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "click"}}).json()
    gets = _gets(c, j["id"], "demo-sample")
    assert any(p.endswith("/events") for p in gets) and any("images" in p for p in gets) and len(gets) >= 10
    anon = _other(c)
    for p in gets:
        if p.endswith("/events"):
            continue     # below, as a stream
        r = anon.get(p)
        assert r.status_code == 401, (p, r.status_code)
        assert r.json()["type"] == "unauthorized" and "reads need a token" in r.json()["detail"]
    info = c.get("/api/v1/info").json()
    assert info["reads_protected"] is True and info["bind"] == "network"
    # the operator's token, the read-only token, and the cookie the session sets all read
    assert c.get(f"/api/v1/jobs/{j['id']}").status_code == 200
    watcher = _other(c, headers={"Authorization": f"Bearer {READ}"})
    assert watcher.get(f"/api/v1/jobs/{j['id']}").status_code == 200
    # ... but the read-only token changes nothing
    r = watcher.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": [100, 100]})
    assert r.status_code == 401
    assert watcher.post("/api/v1/view3d/ticket").status_code == 401
    s = watcher.post("/api/v1/session")
    assert s.status_code == 200 and s.json()["role"] == "watcher"
    cookie = s.cookies.get("aermani_read")
    assert cookie == READ and "httponly" in s.headers["set-cookie"].lower() and "samesite=strict" in s.headers["set-cookie"].lower()
    browser = _other(c, cookies={"aermani_read": cookie})
    assert browser.get(f"/api/v1/jobs/{j['id']}").status_code == 200
    assert browser.get("/api/v1/scenes/demo-sample/images/color.png").status_code == 200
    assert anon.post("/api/v1/session").status_code == 401
    assert anon.post("/api/v1/session", headers={"Authorization": "Bearer nope"}).status_code == 401
    # the page itself carries no data and stays reachable (it says what is needed)
    assert anon.get("/").status_code == 200


def test_on_loopback_reads_stay_open(client):
    anon = _other(client)
    j = client.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "click"}}).json()
    assert anon.get(f"/api/v1/jobs/{j['id']}").status_code == 200
    assert anon.get("/api/v1/scenes").status_code == 200
    info = anon.get("/api/v1/info").json()
    assert info["reads_protected"] is False and info["bind"] == "loopback"
    assert anon.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": [100, 100]}).status_code == 401
    assert client.post("/api/v1/session").json() == {"role": "operator", "reads_protected": False, "bind": "loopback"}


def test_protect_reads_on_loopback_behind_a_reverse_proxy(client_factory):
    """A reverse proxy on the same machine connects from loopback: AERMANI_SERVE_PROTECT_READS=true."""
    c = client_factory(protect_reads=True)
    anon = _other(c)
    assert anon.get("/api/v1/jobs").status_code == 401 and c.get("/api/v1/jobs").status_code == 200


@pytest.mark.timeout(180)
def test_serve_on_all_interfaces_refuses_anonymous_reads(serve_factory, scenes_dir):
    """The real process bound to 0.0.0.0 (reached here on 127.0.0.1 only): a job, an image and an
    event stream are 401 without a token; the printed watcher URL's token reads."""
    sp = serve_factory("--host", "0.0.0.0", "--no-view3d", env={"AERMANI_SERVE_READ_TOKEN": READ})
    c = sp.client()
    j = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "click", "config": {"pixel": [320, 300]}}}).json()
    wait_state(c, j["id"], {"awaiting_confirmation", "failed"})
    for p in (f"/api/v1/jobs/{j['id']}", "/api/v1/scenes/demo-sample/images/color.png",
              f"/api/v1/jobs/{j['id']}/events", "/api/v1/vehicle/events"):
        with httpx.stream("GET", sp.base + p, timeout=10) as r:
            assert r.status_code == 401, (p, r.status_code)
    assert httpx.get(sp.base + f"/api/v1/jobs/{j['id']}", headers={"Authorization": f"Bearer {READ}"}).status_code == 200
    out = sp.output()
    assert f"#read={READ}" in out and "reads need a token" in out
