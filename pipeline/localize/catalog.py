"""What the localizer backends are, for listings (`aermani-place models`, the console's
/api/v1/localizers): a description, whether each is configured from the environment, and the name
of the variable its key comes from. Keys are reported as set/unset, never returned."""
from __future__ import annotations

from typing import Any

from .. import registry
from .base import get_localizer  # (importing base registers the localizers)

# name -> one-line description (aliases say what they preset); kept for `aermani-place models`
DESCRIPTIONS = {e.name: e.description for e in registry.entries("localizer")}
NEEDS_ARGS = {e.name for e in registry.entries("localizer") if e.needs_options}


def describe(name: str) -> dict[str, Any]:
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
    """editor, pointer, click, replay or consensus."""
    try:
        return registry.entry("localizer", name).family or "editor"
    except registry.UnknownBackend:
        return "editor"
