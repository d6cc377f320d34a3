"""Settings read from the environment (prefix ASBUILT_); each service extends `ServiceSettings`."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


class BusSettings(BaseSettings):
    """How a process reaches the zenoh network."""

    model_config = SettingsConfigDict(env_prefix="ASBUILT_", extra="ignore")

    zenoh_connect: Annotated[list[str], NoDecode] = Field(default_factory=lambda: [DEFAULT_ROUTER])
    zenoh_mode: str = "client"
    connect_timeout_s: float = 5.0
    request_timeout_s: float = 30.0

    @field_validator("zenoh_connect", mode="before")
    @classmethod
    def _split(cls, v: object) -> object:
        if isinstance(v, str) and not v.startswith("["):
            return [s.strip() for s in v.split(",") if s.strip()]
        return v

    @field_validator("zenoh_mode")
    @classmethod
    def _mode(cls, v: str) -> str:
        if v not in ("client", "peer"):
            raise ValueError("ASBUILT_ZENOH_MODE must be 'client' or 'peer'")
        return v


class ServiceSettings(BusSettings):
    """Settings every service shares; a service adds its own fields with its own prefix."""

    log_level: str = "INFO"
    instance_id: str = ""
    data_dir: str = ".asbuilt"
