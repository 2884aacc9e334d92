"""server/testing.py: the one launcher the benchmarks and the PX4 tests start the console with."""
from __future__ import annotations

import pytest

from server.testing import ConsoleProcess, ConsoleStartError


def test_a_console_that_exits_is_a_start_error_with_its_log(tmp_path):
    c = ConsoleProcess(tmp_path / "data", tmp_path / "console.log", ["--no-such-option"])
    with pytest.raises(ConsoleStartError) as e:
        c.start(timeout_s=60)
    assert "the console exited (rc 2)" in str(e.value) and "--no-such-option" in str(e.value)
    assert not c.alive()


def test_a_started_console_answers_with_its_token_and_stops(tmp_path):
    (tmp_path / "scenes").mkdir()
    c = ConsoleProcess(tmp_path / "data", tmp_path / "console.log", ["--scenes", str(tmp_path / "scenes"), "--no-view3d"])
    try:
        c.start(timeout_s=90)
        assert c.alive()
        assert c.http.get("/api/v1/info").status_code == 200
        # a write needs the token it was started with: with it the body is judged, without it refused
        assert c.http.post("/api/v1/jobs", json={}).status_code == 422
        assert c.http.post("/api/v1/jobs", json={}, headers={"Authorization": "Bearer wrong"}).status_code == 401
    finally:
        c.stop()
    assert not c.alive() and c.proc.returncode is not None
    assert "Ctrl-C stops" in c.log()
