"""Per-backend configuration (pydantic-settings).

Every field can come from the environment with the backend's prefix (``AERMANI_GEMINI_TIMEOUT_S``)
or from keyword arguments (``get_localizer("gemini", timeout_s=30)``). API keys additionally fall
back to the providers' usual variable names (GEMINI_API_KEY, OPENAI_API_KEY, FAL_KEY, ...). Keys
are SecretStr: they never appear in a repr, a log line or a serialised settings object.
"""
from __future__ import annotations

from typing import Any, ClassVar

from pydantic import AliasChoices, Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from ..errors import InputError


def _key_field(*env_names: str) -> Any:
    return Field(None, validation_alias=AliasChoices(*env_names), repr=False,
                 description="API key; read from " + " / ".join(env_names))


class BackendSettings(BaseSettings):
    """Fields shared by every HTTP backend. Times in seconds, sizes in the unit their name says."""

    model_config = SettingsConfigDict(extra="ignore", populate_by_name=True, validate_default=True)

    # Shown by `aermani-place models` so users know which variable to set.
    key_env_names: ClassVar[tuple[str, ...]] = ()
    key_required: ClassVar[bool] = True

    api_key: SecretStr | None = None
    base_url: str = ""
    model: str = ""
    timeout_s: float = Field(180.0, gt=0, description="whole call: queueing, generation, retries, download")
    max_retries: int = Field(3, ge=0, le=10)
    backoff_base_s: float = Field(1.0, ge=0)
    backoff_max_s: float = Field(30.0, ge=0)
    max_retry_after_s: float = Field(90.0, ge=0, description="a longer Retry-After gives up at once (quota)")
    max_concurrency: int = Field(4, ge=1, le=256, description="in-flight calls per backend and base URL")
    poll_interval_s: float = Field(1.0, gt=0)
    max_response_mb: float = Field(64.0, gt=0)
    max_image_megapixels: float = Field(40.0, gt=0, description="decoded-size cap (decompression bombs)")

    @field_validator("base_url")
    @classmethod
    def _strip_slash(cls, v: str) -> str:
        return v.rstrip("/")

    @property
    def configured(self) -> bool:
        return bool(self.api_key and self.api_key.get_secret_value()) or not self.key_required

    def key(self) -> str | None:
        return self.api_key.get_secret_value() if self.api_key is not None else None

    def require_key(self, backend: str) -> str:
        k = self.key()
        if not k:
            from .calling import ProviderError
            from ..errors import Status
            raise ProviderError(Status.EDITOR_AUTH, f"{backend}: no API key configured; set "
                                f"{' or '.join(self.key_env_names)} in the environment")
        return k


class GeminiSettings(BackendSettings):
    model_config = SettingsConfigDict(env_prefix="AERMANI_GEMINI_")
    key_env_names: ClassVar[tuple[str, ...]] = ("AERMANI_GEMINI_API_KEY", "GEMINI_API_KEY", "GOOGLE_API_KEY")
    api_key: SecretStr | None = _key_field(*key_env_names)
    base_url: str = "https://generativelanguage.googleapis.com"
    model: str = "gemini-3-pro-image-preview"
    image_size: str | None = Field(None, description="1K/2K/4K (Pro models only); None = provider default")
    aspect_ratio: str | None = Field(None, description="None = nearest supported ratio to the input")


class GeminiERSettings(GeminiSettings):
    model_config = SettingsConfigDict(env_prefix="AERMANI_GEMINI_ER_")
    model: str = "gemini-robotics-er-1.5-preview"
    temperature: float = 0.5
    thinking_budget: int | None = 0
    timeout_s: float = Field(60.0, gt=0)


class OpenAISettings(BackendSettings):
    model_config = SettingsConfigDict(env_prefix="AERMANI_OPENAI_")
    key_env_names: ClassVar[tuple[str, ...]] = ("AERMANI_OPENAI_API_KEY", "OPENAI_API_KEY")
    api_key: SecretStr | None = _key_field(*key_env_names)
    base_url: str = "https://api.openai.com"
    model: str = "gpt-image-1"
    fit: str = Field("pad", pattern="^(pad|crop)$", description="how a frame is made to fit the fixed sizes")
    quality: str | None = None
    input_fidelity: str | None = Field("high", description="high|low; dropped for gpt-image-1-mini")


class FalSettings(BackendSettings):
    model_config = SettingsConfigDict(env_prefix="AERMANI_FAL_")
    key_env_names: ClassVar[tuple[str, ...]] = ("AERMANI_FAL_KEY", "FAL_KEY")
    api_key: SecretStr | None = _key_field(*key_env_names)
    base_url: str = "https://queue.fal.run"
    model: str = "fal-ai/qwen-image-edit"
    # Data URIs are accepted by the model schemas but were seen failing on the queue; "cdn" uploads
    # the scene first (storage/upload/initiate -> PUT -> file_url) and sends that URL instead.
    image_transport: str = Field("data_uri", pattern="^(data_uri|cdn)$")
    cdn_initiate_url: str = "https://rest.alpha.fal.ai/storage/upload/initiate"
    extra_input: dict[str, Any] = Field(default_factory=dict, description="merged into the model input")


class ReplicateSettings(BackendSettings):
    model_config = SettingsConfigDict(env_prefix="AERMANI_REPLICATE_")
    key_env_names: ClassVar[tuple[str, ...]] = ("AERMANI_REPLICATE_API_TOKEN", "REPLICATE_API_TOKEN")
    api_key: SecretStr | None = _key_field(*key_env_names)
    base_url: str = "https://api.replicate.com"
    model: str = "black-forest-labs/flux-kontext-pro"
    prefer_wait_s: int = Field(60, ge=1, le=60, description="Prefer: wait=N (Replicate holds at most 60 s)")
    extra_input: dict[str, Any] = Field(default_factory=dict)


class HttpEditSettings(BackendSettings):
    """A self-hosted editor (scripts/serve_diffusers_editor.py or anything with the same contract)."""

    model_config = SettingsConfigDict(env_prefix="AERMANI_HTTP_")
    key_env_names: ClassVar[tuple[str, ...]] = ("AERMANI_HTTP_API_KEY",)
    key_required: ClassVar[bool] = False
    api_key: SecretStr | None = _key_field(*key_env_names)
    base_url: str = "http://127.0.0.1:8765"
    model: str = "self-hosted"
    params: dict[str, Any] = Field(default_factory=dict, description="passed to the server (steps, seed...)")

    @property
    def configured(self) -> bool:
        return bool(self.base_url)


class ChatPointerSettings(BackendSettings):
    """An OpenAI-compatible chat-completions endpoint (vLLM, SGLang, hosted gateways)."""

    key_required: ClassVar[bool] = False
    base_url: str = "http://127.0.0.1:8000"
    temperature: float = 0.0
    max_tokens: int = 512
    timeout_s: float = Field(60.0, gt=0)

    @property
    def configured(self) -> bool:
        return bool(self.base_url)


class MolmoSettings(ChatPointerSettings):
    model_config = SettingsConfigDict(env_prefix="AERMANI_MOLMO_")
    key_env_names: ClassVar[tuple[str, ...]] = ("AERMANI_MOLMO_API_KEY",)
    api_key: SecretStr | None = _key_field(*key_env_names)
    model: str = "allenai/Molmo-7B-D-0924"


class RoboPointSettings(ChatPointerSettings):
    model_config = SettingsConfigDict(env_prefix="AERMANI_ROBOPOINT_")
    key_env_names: ClassVar[tuple[str, ...]] = ("AERMANI_ROBOPOINT_API_KEY",)
    api_key: SecretStr | None = _key_field(*key_env_names)
    model: str = "wentao-yuan/robopoint-v1-vicuna-v1.5-13b"


def make_settings(cls: type[BackendSettings], settings: BackendSettings | None, overrides: dict[str, Any]) -> BackendSettings:
    """Settings from an explicit object, else environment + keyword overrides (overrides win)."""
    if settings is not None:
        return settings.model_copy(update=overrides) if overrides else settings
    try:
        return cls(**overrides)
    except Exception as e:  # pydantic ValidationError: say which field, never echo a key value
        errs = getattr(e, "errors", lambda: [])()
        fields = ", ".join(".".join(str(p) for p in err.get("loc", ())) + ": " + err.get("msg", "") for err in errs)
        raise InputError(cls.__name__, f"invalid backend settings ({fields or type(e).__name__})") from None
