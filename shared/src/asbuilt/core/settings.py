"""Settings read from the environment; each service extends `ServiceSettings` with its own prefix.

The common fields keep their ASBUILT_* names whatever prefix a subclass sets (ASBUILT_ZENOH_CONNECT,
ASBUILT_ZENOH_MODE, ASBUILT_CONNECT_TIMEOUT_S, ASBUILT_REQUEST_TIMEOUT_S, ASBUILT_LOG_LEVEL,
ASBUILT_INSTANCE_ID, ASBUILT_DATA_DIR)."""

from __future__ import annotations

from typing import Annotated

from pydantic import AliasChoices, Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def _env(name: str) -> AliasChoices:
    return AliasChoices(name, name.lower())


class BusSettings(BaseSettings):
    """How a process reaches the zenoh network."""

    model_config = SettingsConfigDict(env_prefix="ASBUILT_", extra="ignore", populate_by_name=True)

    zenoh_connect: Annotated[list[str], NoDecode] = Field(
        default_factory=lambda: [DEFAULT_ROUTER], validation_alias=_env("ASBUILT_ZENOH_CONNECT")
    )
    zenoh_mode: str = Field("client", validation_alias=_env("ASBUILT_ZENOH_MODE"))
    connect_timeout_s: float = Field(5.0, gt=0, validation_alias=_env("ASBUILT_CONNECT_TIMEOUT_S"))
    request_timeout_s: float = Field(30.0, gt=0, validation_alias=_env("ASBUILT_REQUEST_TIMEOUT_S"))

    @field_validator("zenoh_connect", mode="before")
    @classmethod
    def _split(cls, v: object) -> object:
        if isinstance(v, str):
            v = [s.strip() for s in v.split(",") if s.strip()]
        if not v:
            raise ValueError("ASBUILT_ZENOH_CONNECT needs at least one endpoint, e.g. tcp/127.0.0.1:7447")
        return v

    @field_validator("zenoh_mode")
    @classmethod
    def _mode(cls, v: str) -> str:
        if v not in ("client", "peer"):
            raise ValueError("ASBUILT_ZENOH_MODE must be 'client' or 'peer'")
        return v


class ServiceSettings(BusSettings):
    """Settings every service shares; a service adds its own fields under its own env prefix."""

    log_level: str = Field("INFO", validation_alias=_env("ASBUILT_LOG_LEVEL"))
    instance_id: str = Field("", validation_alias=_env("ASBUILT_INSTANCE_ID"))
    data_dir: str = Field(".asbuilt", validation_alias=_env("ASBUILT_DATA_DIR"))
