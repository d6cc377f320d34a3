"""Settings of the vlm_broker service (env prefix ASBUILT_VLM_BROKER_)."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from asbuilt.core.settings import ServiceSettings


class VlmBrokerSettings(ServiceSettings):
    """Queue bound, dispatch limits, retries, cache and metrics of the broker."""

    model_config = SettingsConfigDict(env_prefix="ASBUILT_VLM_BROKER_", extra="ignore")

    queue_size: int = Field(256, ge=1, description="most tasks waiting for a worker slot; beyond it a submission gets Busy")
    """Most tasks waiting for a worker; one more is answered Busy at once."""
    worker_concurrency: int = Field(2, ge=1)
    """Most tasks in flight to one worker instance at a time."""
    max_attempts: int = Field(3, ge=1)
    """Attempts per task (first one included) when a worker disappears, times out or fails."""
    attempt_timeout_s: float = Field(120.0, gt=0)
    """Longest one attempt may take before the task is requeued (also capped by the task's deadline)."""
    cache_size: int = Field(1024, ge=0)
    """Answers kept for identical tasks (hash of the encoded task); 0 turns the cache off."""
    dispatch_threads: int = Field(64, ge=1)
    """Threads that carry attempts to workers (each waits for one worker reply)."""
    metrics_port: int = Field(0, ge=0, le=65535)
    """Prometheus /metrics HTTP port; 0 = no HTTP server (the bus stats endpoint is always there)."""
    metrics_host: str = "127.0.0.1"
