"""The options of the localizers without a settings class (the HTTP backends' config classes are
their settings, pipeline/localize/settings.py), and of the pointers (settings + merge radius)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from .settings import GeminiERSettings, MolmoSettings, RoboPointSettings


class ClickOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    pixel: tuple[float, float] | None = Field(None, description="(u, v); usually given per call instead")


class ReplayOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    folder: Path | None = Field(None, description="a replay folder of <task_id>.png edits")
    model_id: str | None = None
    max_image_megapixels: float = Field(40.0, gt=0)


class ConsensusOptions(BaseModel):
    """Its own options; any other is the inner backend's, validated when that is built."""

    model_config = ConfigDict(extra="allow", arbitrary_types_allowed=True)

    backend: Any = Field("gemini", description="the name of the backend sampled (or, in-process, a Localizer)")
    n: int = Field(5, description="samples, 1..64")
    radius_px: float | None = None
    radius_frac: float = 0.03
    min_agreement: float = 0.6
    accept: tuple[str, ...] | str = ("ok",)

    @field_validator("radius_px", mode="before")
    @classmethod
    def _none_words(cls, v: Any) -> Any:
        return None if v in ("", "none") else v


class _PointerOptions(BaseModel):
    merge_radius_frac: float | None = Field(None, gt=0, description="of the image diagonal")


class GeminiEROptions(GeminiERSettings, _PointerOptions):
    pass


class MolmoOptions(MolmoSettings, _PointerOptions):
    pass


class RoboPointOptions(RoboPointSettings, _PointerOptions):
    pass
