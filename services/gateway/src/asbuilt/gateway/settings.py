"""Settings of the gateway service (env prefix ASBUILT_GATEWAY_; tokens from ASBUILT_TOKENS)."""

from __future__ import annotations

import ipaddress
from pathlib import Path

from pydantic import AliasChoices, Field, field_validator, model_validator
from pydantic_settings import SettingsConfigDict

from asbuilt.core.settings import ServiceSettings

LOOPBACK_NAMES = ("localhost",)


def is_loopback(host: str) -> bool:
    """True when `host` names only this machine (127.0.0.0/8, ::1, localhost)."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class GatewaySettings(ServiceSettings):
    """The gateway's HTTP, storage, auth and job-supervision settings."""

    model_config = SettingsConfigDict(env_prefix="ASBUILT_GATEWAY_", extra="ignore", populate_by_name=True)

    host: str = "127.0.0.1"
    port: int = Field(8080, ge=0, le=65535)
    tokens: str = Field("", validation_alias=AliasChoices("ASBUILT_TOKENS", "tokens"))
    """Bearer tokens and their projects: "tokenA=projectA,tokenB=projectB"; empty = no auth, loopback only."""
    max_upload_bytes: int = Field(8 * 1024**3, gt=0)
    """Largest accepted scan upload (all parts together), bytes; beyond it the upload gets 413."""
    upload_chunk_bytes: int = Field(1024 * 1024, gt=0)
    queue_limit: int = Field(32, ge=1)
    """Most jobs accepted or running at once; further submissions get 429 with Retry-After."""
    retry_after_s: int = Field(30, ge=1)
    reconcile_interval_s: float = Field(5.0, gt=0)
    """How often accepted/running jobs are checked against the orchestrator."""
    unknown_grace_s: float = Field(10.0, ge=0)
    """How long the orchestrator may not know an active job before it is submitted again."""
    max_submit_attempts: int = Field(3, ge=1)
    """Submissions (first one included) before a job the orchestrator never holds is marked failed."""
    submit_timeout_s: float = Field(5.0, gt=0)
    sse_poll_s: float = Field(0.2, gt=0)
    sse_ping_s: float = Field(15.0, gt=0)

    @field_validator("tokens")
    @classmethod
    def _tokens(cls, v: str) -> str:
        parse_tokens(v)
        return v

    @model_validator(mode="after")
    def _auth_or_loopback(self) -> "GatewaySettings":
        if not self.tokens.strip() and not is_loopback(self.host):
            raise ValueError(
                f"ASBUILT_GATEWAY_HOST={self.host} is not a loopback address and no tokens are configured: "
                "set ASBUILT_TOKENS (e.g. 'tokenA=projectA') to serve other machines, or bind to 127.0.0.1"
            )
        return self

    @property
    def token_map(self) -> dict[str, str]:
        """Bearer token -> project name."""
        return parse_tokens(self.tokens)

    @property
    def root(self) -> Path:
        """The gateway's folder under the data dir (database, scans, job folders)."""
        return Path(self.data_dir).resolve() / "gateway"


def parse_tokens(text: str) -> dict[str, str]:
    """Parse "tokenA=projectA,tokenB=projectB" into {token: project}; raises ValueError naming the bad item."""
    out: dict[str, str] = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        token, sep, project = (p.strip() for p in item.partition("="))
        if not sep or not token or not project:
            raise ValueError(f"ASBUILT_TOKENS item {item[:4]}... must be 'token=project'")
        if len(token) < 8:
            raise ValueError(f"ASBUILT_TOKENS: a token for project {project} is shorter than 8 characters")
        out[token] = project
    return out
