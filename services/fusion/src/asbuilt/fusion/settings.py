"""Settings of the fusion service (env prefix ASBUILT_FUSION_)."""

from __future__ import annotations

from pydantic_settings import SettingsConfigDict

from asbuilt.core.settings import ServiceSettings


class FusionSettings(ServiceSettings):
    """The fusion service's settings."""

    model_config = SettingsConfigDict(env_prefix="ASBUILT_FUSION_", extra="ignore")
