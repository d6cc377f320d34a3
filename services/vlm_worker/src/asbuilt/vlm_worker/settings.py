"""Settings of the vlm_worker service (env prefix ASBUILT_VLM_), one block per backend."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import SettingsConfigDict

from asbuilt.core.settings import ServiceSettings


class VlmWorkerSettings(ServiceSettings):
    """Which backend answers tasks, and how each backend reaches its model."""

    model_config = SettingsConfigDict(env_prefix="ASBUILT_VLM_", extra="ignore")

    backend: str = "heuristic"
    """heuristic | openai | transformers | sleep (benchmark stand-in)."""
    embeddings: Literal["auto", "on", "off"] = "auto"
    """Sentence embeddings for fuzzy word matching in the heuristic backend: auto = when the 'embeddings' extra is installed."""

    openai_base_url: str = ""
    """OpenAI-compatible API root, e.g. http://127.0.0.1:8000/v1 (vLLM) or http://127.0.0.1:11434/v1 (Ollama)."""
    openai_model: str = ""
    openai_api_key: SecretStr = SecretStr("")
    openai_timeout_s: float = Field(120.0, gt=0)
    """Per HTTP request, seconds (also capped by the task's deadline)."""
    openai_max_retries: int = Field(4, ge=0)
    """Retries after a 429 / 5xx / connection failure, with exponential backoff (Retry-After honoured)."""
    openai_backoff_s: float = Field(0.5, gt=0)
    openai_max_backoff_s: float = Field(30.0, gt=0)
    openai_structured_output: bool = True
    """Send `response_format` {"type": "json_schema"}; turn off for servers that reject it."""

    transformers_model_dir: str = ""
    """Local model directory (config, weights, processor files), e.g. a Qwen2.5-VL checkout."""
    transformers_device: str = "cpu"
    transformers_dtype: Literal["auto", "float32", "bfloat16", "float16"] = "auto"

    max_new_tokens: int = Field(1024, gt=0)
    temperature: float = Field(0.0, ge=0.0)
    max_image_side_px: int = Field(1280, gt=0)
    """Images sent to a model are shrunk so their longer side is at most this (pixels)."""

    sleep_s: float = Field(0.2, ge=0.0)
    """The `sleep` benchmark backend's fixed time per task, seconds."""
