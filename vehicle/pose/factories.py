"""The name -> factory table of pose sources and the decorator that fills it. Its own module so the
built-in sources (sources.py) can register without importing the registry, which imports them."""
from __future__ import annotations

from typing import Callable

from .base import PoseSource

FACTORIES: dict[str, Callable[..., PoseSource]] = {}


def register(name: str):
    def deco(factory):
        FACTORIES[name] = factory
        return factory
    return deco
