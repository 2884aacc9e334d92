"""The options of the SAM backends (tabletop's are its TabletopConfig). None = the backend's own
default, from its environment variable where it has one."""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class SamHttpOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    url: str | None = Field(None, description="base URL of scripts/serve_sam.py; $AERMANI_SAM_URL")
    api_key: str | None = Field(None, repr=False, description="$AERMANI_SAM_API_KEY")
    timeout_s: float | None = Field(None, gt=0, description="$AERMANI_SAM_TIMEOUT_S, else 60")
    retries: int | None = Field(None, ge=0, description="$AERMANI_SAM_RETRIES, else 2")
    text_threshold: float | None = None


class SamOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    model: str | None = Field(None, description="a Hugging Face id or a local directory; $AERMANI_SAM_MODEL")
    device: str | None = Field(None, description="$AERMANI_SAM_DEVICE; cuda when available")
    dtype: str | None = None
    text_threshold: float = 0.4
