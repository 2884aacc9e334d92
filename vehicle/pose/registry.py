"""Pose-source registry: name -> factory(**options)."""
from __future__ import annotations

from .base import PoseSource, PoseSourceError
from .factories import FACTORIES as _FACTORIES, register  # noqa: F401 - register re-exported


def available() -> list[str]:
    _load()
    return sorted(_FACTORIES)


def make(name: str, **options) -> PoseSource:
    _load()
    if name not in _FACTORIES:
        raise PoseSourceError(f"unknown pose source {name!r}; available: {', '.join(available())}")
    return _FACTORIES[name](**options)


def _load() -> None:
    from . import sources  # noqa: F401  (registers the built-in sources)
