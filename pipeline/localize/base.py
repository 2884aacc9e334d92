"""The Localizer interface, its result type and the backend registry."""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from ..errors import InputError, Status


@dataclass
class LocalizationResult:
    """Where the goal is on the *input* image grid, and how we know.

    pixel: (u, v) in input pixels (u right, v down) or None when the status is a failure without a
    usable suggestion. evidence: backend-specific (edited image, detector masks, raw model answer);
    arrays stay here for the console, `to_json` keeps only what serialises."""

    pixel: tuple[float, float] | None
    status: Status
    backend: str
    model_id: str | None = None
    message: str = ""
    timings_ms: dict[str, float] = field(default_factory=dict)
    evidence: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == Status.OK and self.pixel is not None

    def to_json(self) -> dict[str, Any]:
        ev = {k: v for k, v in self.evidence.items() if not isinstance(v, (np.ndarray, bytes))}
        return {"pixel": None if self.pixel is None else [round(float(self.pixel[0]), 2), round(float(self.pixel[1]), 2)],
                "status": str(self.status), "backend": self.backend, "model_id": self.model_id,
                "message": self.message, "timings_ms": {k: round(v, 2) for k, v in self.timings_ms.items()},
                "evidence": _jsonable(ev)}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items() if not isinstance(v, (np.ndarray, bytes))}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, Status):
        return str(x)
    return x


@runtime_checkable
class Localizer(Protocol):
    """Image (uint8 HxWx3 RGB) + instruction -> LocalizationResult on that image's grid.

    Async so that HTTP backends never block the event loop; pure backends just return."""

    name: str

    async def localize(self, image_rgb: np.ndarray, instruction: str, **context: Any) -> LocalizationResult: ...


# name -> "module:attr" (lazy) or a factory. Backends in other modules add themselves here.
_REGISTRY: dict[str, str | Callable[..., Localizer]] = {
    "click": "pipeline.localize.click:ClickLocalizer",
    # image-edit backends (pipeline/localize/editors)
    "gemini": "pipeline.localize.editors.gemini:GeminiEditLocalizer",
    "openai": "pipeline.localize.editors.openai:OpenAIEditLocalizer",
    "fal": "pipeline.localize.editors.fal:FalEditLocalizer",
    "replicate": "pipeline.localize.editors.replicate:ReplicateEditLocalizer",
    "http": "pipeline.localize.editors.http:HttpEditLocalizer",
    "replay": "pipeline.localize.editors.replay:ReplayLocalizer",
    # pointing backends (pipeline/localize/pointers)
    "gemini-er": "pipeline.localize.pointers.gemini_er:GeminiERPointLocalizer",
    "molmo": "pipeline.localize.pointers.molmo:MolmoPointLocalizer",
    "robopoint": "pipeline.localize.pointers.robopoint:RoboPointLocalizer",
    # N samples of any backend, clustered
    "consensus": "pipeline.localize.consensus:ConsensusLocalizer",
    # aliases: a backend with its model preset
    "nano-banana-pro": "pipeline.localize.editors.gemini:nano_banana_pro",
    "nano-banana": "pipeline.localize.editors.gemini:nano_banana",
    "gpt-image": "pipeline.localize.editors.openai:OpenAIEditLocalizer",
    "qwen-image-edit": "pipeline.localize.editors.fal:qwen_image_edit",
    "qwen-image-edit-plus": "pipeline.localize.editors.fal:qwen_image_edit_plus",
    "flux-kontext": "pipeline.localize.editors.fal:flux_kontext",
    "kling": "pipeline.localize.editors.fal:kling",
    "replicate-flux-kontext": "pipeline.localize.editors.replicate:flux_kontext_pro",
    "replicate-qwen-image-edit": "pipeline.localize.editors.replicate:qwen_image_edit_plus",
}


def register_localizer(name: str, factory: str | Callable[..., Localizer]) -> None:
    """Register a backend factory (a callable, or 'module:attr' imported on first use)."""
    _REGISTRY[name] = factory


def available_localizers() -> list[str]:
    return sorted(_REGISTRY)


def get_localizer(name: str, **config: Any) -> Localizer:
    if name not in _REGISTRY:
        raise InputError("localizer", f"unknown backend {name!r}; available: {', '.join(available_localizers())}")
    factory = _REGISTRY[name]
    if isinstance(factory, str):
        mod, attr = factory.split(":")
        factory = getattr(importlib.import_module(mod), attr)
    return factory(**config)
