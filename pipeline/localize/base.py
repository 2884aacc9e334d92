"""The Localizer interface, its result type and the backend registry."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from .. import registry
from ..errors import Status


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


_LOC = "localizer"
_S = "pipeline.localize.settings:"
_O = "pipeline.localize.options:"
_HTTP = ("settings", "transport", "marker_config")   # in-process objects an HTTP backend also takes
# name, factory, config class, family, description
_BACKENDS = [
    ("click", "pipeline.localize.click:ClickLocalizer", _O + "ClickOptions", "click",
     "the operator's click (User-Click baseline)"),
    # image-edit backends (pipeline/localize/editors)
    ("gemini", "pipeline.localize.editors.gemini:GeminiEditLocalizer", _S + "GeminiSettings", "editor",
     "Gemini image edit (Nano Banana Pro by default)"),
    ("openai", "pipeline.localize.editors.openai:OpenAIEditLocalizer", _S + "OpenAISettings", "editor",
     "OpenAI Images edits (gpt-image-1 family)"),
    ("fal", "pipeline.localize.editors.fal:FalEditLocalizer", _S + "FalSettings", "editor",
     "fal.ai queue (model selects Qwen-Image-Edit / FLUX Kontext / Kling)"),
    ("replicate", "pipeline.localize.editors.replicate:ReplicateEditLocalizer", _S + "ReplicateSettings", "editor",
     "Replicate predictions (flux-kontext-pro, qwen-image-edit-plus)"),
    ("http", "pipeline.localize.editors.http:HttpEditLocalizer", _S + "HttpEditSettings", "editor",
     "self-hosted editor (scripts/serve_diffusers_editor.py)"),
    ("replay", "pipeline.localize.editors.replay:ReplayLocalizer", _O + "ReplayOptions", "replay",
     "stored edits of an earlier run (needs folder=...)"),
    # pointing backends (pipeline/localize/pointers)
    ("gemini-er", "pipeline.localize.pointers.gemini_er:GeminiERPointLocalizer", _O + "GeminiEROptions", "pointer",
     "pointing: Gemini Robotics-ER, [y, x] in 0-1000"),
    ("molmo", "pipeline.localize.pointers.molmo:MolmoPointLocalizer", _O + "MolmoOptions", "pointer",
     "pointing: Molmo-style <point x y> in percent (OpenAI-compatible server)"),
    ("robopoint", "pipeline.localize.pointers.robopoint:RoboPointLocalizer", _O + "RoboPointOptions", "pointer",
     "pointing: RoboPoint-style [(x, y)] normalised (OpenAI-compatible server)"),
    # N samples of any backend, clustered
    ("consensus", "pipeline.localize.consensus:ConsensusLocalizer", _O + "ConsensusOptions", "consensus",
     "N samples of another backend, clustered (backend=..., n=...)"),
    # aliases: a backend with its model preset
    ("nano-banana-pro", "pipeline.localize.editors.gemini:nano_banana_pro", _S + "GeminiSettings", "editor",
     "alias: gemini, model gemini-3-pro-image-preview"),
    ("nano-banana", "pipeline.localize.editors.gemini:nano_banana", _S + "GeminiSettings", "editor",
     "alias: gemini, model gemini-2.5-flash-image"),
    ("gpt-image", "pipeline.localize.editors.openai:OpenAIEditLocalizer", _S + "OpenAISettings", "editor",
     "alias: openai"),
    ("qwen-image-edit", "pipeline.localize.editors.fal:qwen_image_edit", _S + "FalSettings", "editor",
     "alias: fal, fal-ai/qwen-image-edit"),
    ("qwen-image-edit-plus", "pipeline.localize.editors.fal:qwen_image_edit_plus", _S + "FalSettings", "editor",
     "alias: fal, fal-ai/qwen-image-edit-plus"),
    ("flux-kontext", "pipeline.localize.editors.fal:flux_kontext", _S + "FalSettings", "editor",
     "alias: fal, fal-ai/flux-pro/kontext"),
    ("kling", "pipeline.localize.editors.fal:kling", _S + "FalSettings", "editor", "alias: fal, fal-ai/kling-image/o1"),
    ("replicate-flux-kontext", "pipeline.localize.editors.replicate:flux_kontext_pro", _S + "ReplicateSettings",
     "editor", "alias: replicate, black-forest-labs/flux-kontext-pro"),
    ("replicate-qwen-image-edit", "pipeline.localize.editors.replicate:qwen_image_edit_plus", _S + "ReplicateSettings",
     "editor", "alias: replicate, qwen/qwen-image-edit-plus"),
]
_PASSTHROUGH = {"editor": _HTTP, "pointer": ("settings", "transport"), "replay": ("marker_config",), "click": (),
                "consensus": ()}
for _name, _target, _config, _family, _desc in _BACKENDS:
    registry.register(registry.Backend(_LOC, _name, _target, _config, _desc, _family, _PASSTHROUGH[_family],
                                       needs_options=_family in ("click", "replay", "consensus")))


def register_localizer(name: str, factory: str | Callable[..., Localizer], config: str | type | None = None,
                       description: str = "", family: str = "editor") -> None:
    """Register a backend factory (a callable, or 'module:attr' imported on first use)."""
    registry.register(registry.Backend(_LOC, name, factory, config or registry.AnyOptions, description, family))


def available_localizers() -> list[str]:
    return registry.names(_LOC)


def get_localizer(name: str, **config: Any) -> Localizer:
    """The backend built with config as given: each validates its own settings, and ignores keys it
    does not know (the server refuses those first; registry.validate_options is the strict check)."""
    return registry.factory(_LOC, name)(**config)
