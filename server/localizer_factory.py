"""Localizer backends for jobs: a request's (name, config) checked and built, and kept for the
next job that asks for the same.

A request never chooses where a backend sends its key: keys come from the server's environment,
and so do the backends' addresses. Options a backend does not know are refused (an operator's
typo must not be ignored); `check_options` is the one place that decides which options exist.
"""
from __future__ import annotations

import inspect
import json
from typing import Any

from pipeline.errors import InputError
from pipeline.localize.base import available_localizers, get_localizer

from .domain_errors import DomainError, InvalidInput
from .scenes import EDIT_FILE, SceneLibrary

SECRET_WORDS = ("key", "token", "secret", "password", "authorization")
ADDRESS_OPTIONS = ("base_url", "url", "endpoint")
CACHE_SIZE = 64


def check_options(name: str, loc: Any, config: dict[str, Any]) -> None:
    """Refuse options backend `name` does not take. Today the known options are read off the built
    backend (its settings model's fields and its constructor's parameters); this function is the
    seam where a registry of per-backend config classes will answer instead."""
    known: set[str] = set()
    st = getattr(loc, "settings", None)
    if st is not None:
        known |= set(type(st).model_fields)
    try:
        known |= set(inspect.signature(type(loc).__init__).parameters) - {"self", "kwargs", "overrides", "settings"}
    except (TypeError, ValueError):
        return
    if name == "click":
        known.add("pixel")
    unknown = sorted(set(config) - known)
    if unknown and known:
        raise InvalidInput(f"localizer {name!r} has no option {', '.join(unknown)}; "
                           f"it takes: {', '.join(sorted(known - {'api_key'}))}", field="localizer.config")


def _refuse_secrets_and_addresses(name: str, config: dict[str, Any]) -> None:
    for k in config:
        if any(w in k.lower() for w in SECRET_WORDS):
            raise InvalidInput(f"localizer.config.{k}: keys and tokens come from the server's environment only, "
                               "never from a request", field=f"localizer.config.{k}")
    for k in ADDRESS_OPTIONS:
        if k in config:
            raise InvalidInput(f"localizer.config.{k}: a backend's address is set in the server's environment "
                               f"(e.g. AERMANI_{name.upper().replace('-', '_')}_BASE_URL), so a request can never "
                               "send a key elsewhere", field=f"localizer.config.{k}")


class LocalizerFactory:
    """Builds each (name, config) once: a backend owns an HTTP client (connection pool, TLS
    context), and building one costs tens of ms of CPU on the event loop (loading the CA bundle) -
    per job, that stalled the API."""

    def __init__(self, scenes: SceneLibrary, cpu_procs=None):
        self.scenes = scenes
        self.cpu_procs = cpu_procs   # a process pool for the backends' decode + detection (None: threads)
        self._cache: dict[tuple, Any] = {}

    def get(self, name: str, config: dict[str, Any], scene_id: str):
        """The backend for (name, config); InvalidInput naming the field when it cannot be built."""
        key = (name, json.dumps(config, sort_keys=True, default=str), scene_id if name == "replay" else None)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        loc = self._build(name, config, scene_id)
        if self.cpu_procs is not None and hasattr(loc, "cpu_executor"):
            loc.cpu_executor = self.cpu_procs  # decode + marker detection in the worker processes
        self._cache[key] = loc
        while len(self._cache) > CACHE_SIZE:
            self._cache.pop(next(iter(self._cache)))
        return loc

    def _build(self, name: str, config: dict[str, Any], scene_id: str):
        if name not in available_localizers():
            raise InvalidInput(f"unknown localizer {name!r}; available: {', '.join(available_localizers())}",
                               field="localizer.name")
        _refuse_secrets_and_addresses(name, config)
        cfg = dict(config)
        if name == "replay":
            if "folder" in cfg:
                raise InvalidInput("replay uses the scene's stored edit; 'folder' cannot be set over the API",
                                   field="localizer.config.folder")
            if not self.scenes.has_edit(scene_id):
                raise InvalidInput(f"scene {scene_id!r} has no stored edit ({EDIT_FILE}) to replay", field="localizer.name")
            cfg["folder"] = str(self.scenes.path(scene_id))
        if name == "click":
            cfg.pop("pixel", None)  # the pixel travels in the context
        try:
            loc = get_localizer(name, **cfg)
            check_options(name, loc, config)
            return loc
        except DomainError:
            raise
        except InputError as e:
            raise InvalidInput(str(e), field=f"localizer.config.{e.field}") from None
        except TypeError as e:
            raise InvalidInput(f"localizer {name!r} does not take that config: {e}", field="localizer.config") from None
        except Exception as e:  # noqa: BLE001 - a backend's settings validation
            raise InvalidInput(f"localizer {name!r}: {e}", field="localizer.config") from None
