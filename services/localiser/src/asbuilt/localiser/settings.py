"""Settings of the localiser service (env prefix ASBUILT_LOCALISER_)."""

from __future__ import annotations

from pydantic_settings import SettingsConfigDict

from asbuilt.core.settings import ServiceSettings


class LocaliserSettings(ServiceSettings):
    """The localiser service's settings."""

    model_config = SettingsConfigDict(env_prefix="ASBUILT_LOCALISER_", extra="ignore")
