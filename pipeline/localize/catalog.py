"""What the localizer backends are, for listings (`aermani-place models`, the console's
/api/v1/localizers): a description, whether each is configured from the environment, and the name
of the variable its key comes from. Keys are reported as set/unset, never returned."""
from __future__ import annotations

from typing import Any

# name -> one-line description; aliases say what they preset
DESCRIPTIONS = {
    "gemini": "Gemini image edit (Nano Banana Pro by default)",
    "nano-banana-pro": "alias: gemini, model gemini-3-pro-image-preview",
    "nano-banana": "alias: gemini, model gemini-2.5-flash-image",
    "openai": "OpenAI Images edits (gpt-image-1 family)",
    "gpt-image": "alias: openai",
    "fal": "fal.ai queue (model selects Qwen-Image-Edit / FLUX Kontext / Kling)",
    "qwen-image-edit": "alias: fal, fal-ai/qwen-image-edit",
    "qwen-image-edit-plus": "alias: fal, fal-ai/qwen-image-edit-plus",
    "flux-kontext": "alias: fal, fal-ai/flux-pro/kontext",
    "kling": "alias: fal, fal-ai/kling-image/o1",
    "replicate": "Replicate predictions (flux-kontext-pro, qwen-image-edit-plus)",
    "replicate-flux-kontext": "alias: replicate, black-forest-labs/flux-kontext-pro",
    "replicate-qwen-image-edit": "alias: replicate, qwen/qwen-image-edit-plus",
    "http": "self-hosted editor (scripts/serve_diffusers_editor.py)",
    "replay": "stored edits of an earlier run (needs folder=...)",
    "gemini-er": "pointing: Gemini Robotics-ER, [y, x] in 0-1000",
    "molmo": "pointing: Molmo-style <point x y> in percent (OpenAI-compatible server)",
    "robopoint": "pointing: RoboPoint-style [(x, y)] normalised (OpenAI-compatible server)",
    "consensus": "N samples of another backend, clustered (backend=..., n=...)",
    "click": "the operator's click (User-Click baseline)",
}
NEEDS_ARGS = {"replay", "consensus", "click"}


def describe(name: str) -> dict[str, Any]:
    from .base import get_localizer
    row: dict[str, Any] = {"name": name, "description": DESCRIPTIONS.get(name, ""), "configured": None,
                           "model": None, "base_url": None, "key_env": None}
    if name in NEEDS_ARGS:
        row["configured"] = "n/a"
        return row
    try:
        loc = get_localizer(name)
    except Exception as e:  # a broken environment value: say which, keep listing
        row["configured"] = False
        row["error"] = str(e)
        return row
    s = getattr(loc, "settings", None)
    if s is not None:
        row.update(configured=bool(s.configured), model=s.model, base_url=s.base_url,
                   key_env=" | ".join(s.key_env_names) or None, key_set=bool(s.key()))
    return row


def kind_of(name: str) -> str:
    from .base import _REGISTRY
    if name in ("click", "replay", "consensus"):
        return name
    target = _REGISTRY.get(name)
    return "pointer" if isinstance(target, str) and ".pointers." in target else "editor"
