"""The paper's structured edit prompt (wording kept as published; only the instruction is inserted)."""
from __future__ import annotations

from .errors import InputError

PLACEHOLDER = "[USER_INSTRUCTION_HERE]"

EDIT_PROMPT_TEMPLATE = f"""You are given a scene image.
The goal is to indicate where an object should be placed according to the instruction.
Instruction: {PLACEHOLDER}
Edit the scene image by adding a small neon green dot on the surface where the object should be placed.
Requirements:
- Keep the scene geometry and objects unchanged.
- Do not modify lighting or textures.
- Do not modify camera pov.
- Add only the small green placement marker."""


def edit_prompt(instruction: str) -> str:
    """The structured prompt with the operator's instruction inserted."""
    if not isinstance(instruction, str) or not instruction.strip():
        raise InputError("instruction", "must be a non-empty string")
    # One line: a newline in the instruction would break the prompt's structure.
    return EDIT_PROMPT_TEMPLATE.replace(PLACEHOLDER, " ".join(instruction.split()))
