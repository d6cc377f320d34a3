"""Job messages between the gateway and the orchestrator."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from .base import Message
from .render import SceneRef

JobStatus = Literal["accepted", "running", "successful", "failed", "dismissed"]


class JobSubmit(Message):
    """Start (or resume) a job: process name, OGC inputs, the scan and where results go."""

    job_id: str
    process: str
    inputs: dict[str, Any] = Field(default_factory=dict)
    scene: SceneRef
    out_dir: str


class JobControl(Message):
    """Act on a running job."""

    job_id: str
    action: Literal["cancel", "status"]


class JobState(Message):
    """The orchestrator's view of a job."""

    job_id: str
    status: JobStatus
    progress: float = 0.0
    message: str = ""
    results: list[str] = Field(default_factory=list)


class JobList(Message):
    """Jobs an orchestrator instance holds."""

    jobs: list[JobState] = Field(default_factory=list)


class Empty(Message):
    """A request with no fields."""
