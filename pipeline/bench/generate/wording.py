"""The instruction's wording: a template, a verb, the held object and the goal's preposition."""
from __future__ import annotations

import numpy as np

_TEMPLATES = [
    "{Verb} the {obj} {prep}.", "Please {verb} the {obj} {prep}.", "Could you {verb} the {obj} {prep}?",
    "The {obj} goes {prep}.", "I'd like the {obj} {prep}.", "Take the {obj} and {verb} it {prep}.",
    "{Verb} the {obj} {prep}, please.", "Your task: {verb} the {obj} {prep}.", "Go ahead and {verb} the {obj} {prep}.",
    "Can you {verb} this {obj} {prep}?", "{verb} {obj} {prep}", "Let's have the {obj} {prep}.",
]
_VERBS = ["place", "put", "set", "leave", "move", "drop off", "set down", "deposit"]


def instruction_text(rng: np.random.Generator, obj: str, prep: str) -> str:
    t = str(rng.choice(_TEMPLATES))
    v = str(rng.choice(_VERBS))
    s = t.format(verb=v, Verb=v[0].upper() + v[1:], obj=obj, prep=prep)
    return s[0].upper() + s[1:]
