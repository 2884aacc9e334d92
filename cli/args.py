"""Argument parsers the subcommands share (light: no heavy imports)."""
from __future__ import annotations


def floats(text: str, n: int, name: str) -> list[float]:
    """'u,v' -> [u, v] with exactly n numbers, or exit with a message naming the option."""
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != n:
        raise SystemExit(f"error: --{name} needs {n} comma-separated numbers, got {text!r}")
    return vals


def key_values(items: list[str]) -> dict:
    """['k=v', ...] -> {k: 'v'} (values stay strings; the backend's settings parse them)."""
    out = {}
    for it in items:
        if "=" not in it:
            raise SystemExit(f"--config expects KEY=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        out[k.strip()] = v
    return out
