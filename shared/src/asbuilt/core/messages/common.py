"""Messages every service uses: health, acknowledgements, error replies and job events."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from .base import Message


class Health(Message):
    """A service instance's answer to a health request."""

    service: str
    instance: str
    status: Literal["ok", "degraded"] = "ok"
    version: str = ""
    backend: str = ""
    capabilities: list[str] = Field(default_factory=list)
    uptime_s: float = 0.0


class Ack(Message):
    """A plain acknowledgement with an optional note."""

    ok: bool = True
    note: str = ""


class ErrorReply(Message):
    """Typed error reply sent instead of a result; `code` is one of asbuilt.core.errors codes."""

    code: str
    message: str
    service: str = ""
    detail: dict[str, Any] = Field(default_factory=dict)


class JobEvent(Message):
    """One event of a job: progress, a trace step, or a status change; `seq` orders them per job."""

    job_id: str
    seq: int
    kind: Literal["progress", "trace", "status"]
    progress: float = 0.0
    status: str = ""
    message: str = ""
    data: dict[str, Any] = Field(default_factory=dict)
    ts: float = 0.0


class CapabilityRequest(Message):
    """Generic request for a capability whose typed contract is not fixed yet (OGC-style inputs)."""

    inputs: dict[str, Any] = Field(default_factory=dict)
