"""`aermani-place models`: listing (configured or not, keys never printed) and the one-image check."""
from __future__ import annotations

import json

from cli import main

from .conftest import KEY


def test_models_lists_every_backend_without_printing_keys(monkeypatch, capsys):
    monkeypatch.setenv("GEMINI_API_KEY", "AIza-super-secret-listing-key")
    monkeypatch.delenv("FAL_KEY", raising=False)
    monkeypatch.delenv("AERMANI_FAL_KEY", raising=False)
    assert main(["models", "--json"]) == 0
    out = capsys.readouterr().out
    assert "AIza-super-secret-listing-key" not in out
    rows = {r["name"]: r for r in json.loads(out)}
    for name in ("gemini", "openai", "fal", "replicate", "http", "replay", "gemini-er", "molmo", "robopoint", "consensus"):
        assert name in rows
    assert rows["gemini"]["configured"] is True and rows["gemini"]["key_set"] is True
    assert rows["fal"]["configured"] is False
    assert main(["models"]) == 0
    assert "AIza-super-secret-listing-key" not in capsys.readouterr().out


def test_models_check_against_emulator(gemini_emu, capsys, tmp_path):
    rc = main(["models", "--check", "gemini", "--set", f"base_url={gemini_emu.url}", "--set", f"api_key={KEY}",
               "--set", "timeout_s=10", "--save", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    res = json.loads(out)
    assert res["backend"] == "gemini" and res["status"] in ("ok", "no_marker", "scene_distorted", "ambiguous_marker")
    assert KEY not in out
    assert (tmp_path / "gemini.png").exists()


def test_models_check_failure_exit_code(capsys):
    rc = main(["models", "--check", "gemini", "--set", "base_url=http://127.0.0.1:9", "--set", "api_key=abcdefabcdef1234",
               "--set", "max_retries=0"])
    assert rc == 1
    assert json.loads(capsys.readouterr().out)["status"] == "editor_error"
