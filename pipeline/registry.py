"""The project's one backend registry: localizers, segmenters and pose sources, chosen by name.

An entry names its factory and the pydantic model of its options as "module:attr" strings, imported
on first use, so listing backends imports no heavy dependency and the registry imports no backend.
pipeline registers its localizers and segmenters here; vehicle/pose registers its pose sources
(vehicle may import pipeline, never the reverse), so pose-source entries exist once `vehicle.pose`
is imported.

    validate_options("segmenter", "tabletop", {"refine": "false"})  -> {"refine": False}
    config_class("localizer", "gemini")                               -> GeminiSettings
    create("segmenter", "tabletop", refine=False)                     -> a TabletopSegmenter

Options are what a CLI flag or an API request may carry (strings are coerced by the config class:
"0.5" -> 0.5, "false" -> False). `passthrough` names the Python objects a caller in-process may hand
a factory besides its options (an httpx transport, a loaded engine); they are never options.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Callable

from pydantic import BaseModel, ConfigDict, ValidationError

from .errors import InputError

KINDS = ("localizer", "segmenter", "pose_source")


@dataclass(frozen=True)
class Backend:
    kind: str                                   # one of KINDS
    name: str
    target: str | Callable[..., Any]            # factory: "module:attr" (imported on first use) or a callable
    config: str | type[BaseModel] | None = None  # the model of its options: "module:attr" or the class; None: no options
    description: str = ""
    family: str = ""                            # a kind's own grouping (localizers: editor, pointer, click, ...)
    passthrough: tuple[str, ...] = ()           # in-process objects its factory also takes (never options)
    needs_options: bool = False                 # cannot be built without options (listings say "n/a")


_ENTRIES: dict[tuple[str, str], Backend] = {}


def register(entry: Backend) -> Backend:
    if entry.kind not in KINDS:
        raise ValueError(f"unknown backend kind {entry.kind!r}; kinds: {', '.join(KINDS)}")
    _ENTRIES[(entry.kind, entry.name)] = entry
    return entry


def entries(kind: str) -> list[Backend]:
    return sorted((e for (k, _), e in _ENTRIES.items() if k == kind), key=lambda e: e.name)


def names(kind: str) -> list[str]:
    return [e.name for e in entries(kind)]


def entry(kind: str, name: str) -> Backend:
    e = _ENTRIES.get((kind, name))
    if e is None:
        raise UnknownBackend(kind, name)
    return e


class UnknownBackend(InputError):
    def __init__(self, kind: str, name: str):
        self.kind, self.name = kind, name
        super().__init__(kind, f"unknown backend {name!r}; available: {', '.join(names(kind))}")


class OptionsError(InputError):
    """A backend's options refused: field is '<kind>.<name>.<option>', problem says what to do."""


class AnyOptions(BaseModel):
    """The config class of a backend registered without one (register_segmenter(name, factory)):
    whatever it is given goes to its factory, which validates it."""

    model_config = ConfigDict(extra="allow")


def resolve(target: str | Callable[..., Any] | type) -> Any:
    """'module:attr' -> the attribute (imported now); anything else is returned as is."""
    if not isinstance(target, str):
        return target
    mod, _, attr = target.partition(":")
    return getattr(importlib.import_module(mod), attr)


def factory(kind: str, name: str) -> Callable[..., Any]:
    return resolve(entry(kind, name).target)


def config_class(kind: str, name: str) -> type[BaseModel] | None:
    """The pydantic model of the backend's options (None: it takes none)."""
    e = entry(kind, name)
    return None if e.config is None else resolve(e.config)


def option_names(kind: str, name: str) -> list[str]:
    cls = config_class(kind, name)
    return [] if cls is None else sorted(cls.model_fields)


def validate_options(kind: str, name: str, options: dict[str, Any]) -> dict[str, Any]:
    """The given options checked and coerced by the backend's config class; only the keys given
    come back (defaults stay the backend's own, e.g. from the environment). Raises OptionsError
    naming an unknown option and the valid ones, or the field whose value is wrong."""
    cls = config_class(kind, name)
    where = f"{kind}.{name}"
    known = set() if cls is None else set(cls.model_fields)
    extra_ok = cls is not None and cls.model_config.get("extra") == "allow"
    unknown = sorted(set(options) - known)
    if unknown and not extra_ok:
        takes = ", ".join(sorted(known)) if known else "no options"
        raise OptionsError(f"{where}.{unknown[0]}", f"unknown option(s) {', '.join(map(repr, unknown))}; "
                                                   f"{name} takes: {takes}")
    if cls is None or not options:
        return dict(options)
    try:
        # model_validate, not the constructor: a settings class must not read the environment here
        model = cls.model_validate(dict(options))
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(p) for p in err.get("loc", ()))
        raise OptionsError(f"{where}.{loc}", f"{err.get('msg', 'invalid value')} (got {type(err.get('input')).__name__})"
                           ) from None
    out = {k: getattr(model, k) for k in options if k in known}
    out.update({k: v for k, v in options.items() if k not in known})   # extra="allow": passed on as given
    return out


def create(kind: str, name: str, **options: Any) -> Any:
    """Build a backend: its options validated by its config class, passthrough objects handed on."""
    e = entry(kind, name)
    objs = {k: options.pop(k) for k in list(options) if k in e.passthrough}
    return resolve(e.target)(**validate_options(kind, name, options), **objs)
