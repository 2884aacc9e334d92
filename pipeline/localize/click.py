"""The operator's click (the paper's User-Click baseline): the pixel is given, nothing is inferred."""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..errors import InputError, Status
from .base import LocalizationResult


def validate_pixel(pixel, width: int, height: int, field: str = "pixel") -> tuple[float, float]:
    try:
        u, v = (float(x) for x in pixel)
    except (TypeError, ValueError):
        raise InputError(field, f"must be two numbers u,v, got {pixel!r}") from None
    if not (np.isfinite(u) and np.isfinite(v)):
        raise InputError(field, "must be finite")
    if not (0 <= u <= width - 1 and 0 <= v <= height - 1):
        raise InputError(field, f"({u:g}, {v:g}) lies outside the {width}x{height} image")
    return u, v


class ClickLocalizer:
    name = "click"

    def __init__(self, pixel: tuple[float, float] | None = None):
        self.pixel = pixel

    async def localize(self, image_rgb: np.ndarray, instruction: str, **context: Any) -> LocalizationResult:
        t0 = time.perf_counter()
        pixel = context.get("pixel", self.pixel)
        if pixel is None:
            raise InputError("pixel", "the click localizer needs a pixel (u, v)")
        u, v = validate_pixel(pixel, image_rgb.shape[1], image_rgb.shape[0])
        return LocalizationResult(pixel=(u, v), status=Status.OK, backend=self.name,
                                  timings_ms={"localize": (time.perf_counter() - t0) * 1e3})
