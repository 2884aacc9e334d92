"""Molmo-style pointing: answers <point x=".." y=".."> in percent of the image (0-100)."""
from __future__ import annotations

from typing import ClassVar

from ..settings import MolmoSettings
from .base import ChatPointLocalizer
from .parsing import parse_molmo_points


class MolmoPointLocalizer(ChatPointLocalizer):
    name: ClassVar[str] = "molmo"
    settings_cls = MolmoSettings
    parse = staticmethod(parse_molmo_points)

    def prompt(self, instruction: str) -> str:
        return f"Point to the spot on a surface where the object should be placed. Instruction: {instruction}"
