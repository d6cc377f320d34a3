"""Job messages between the gateway and the orchestrator."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from .base import Message
from .common import JobEvent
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
    last_seq: int = 0
    """Sequence number of the last event the orchestrator published for the job (0: none yet)."""


class JobList(Message):
    """Jobs an orchestrator instance holds."""

    jobs: list[JobState] = Field(default_factory=list)


class JobEventsQuery(Message):
    """Ask for the events of a job the orchestrator logged after sequence number `after` (at most `limit`)."""

    job_id: str
    after: int = 0
    limit: int = Field(default=1000, ge=1, le=10000)


class JobEventList(Message):
    """Logged events of a job, in sequence order."""

    events: list[JobEvent] = Field(default_factory=list)


class Empty(Message):
    """A request with no fields."""
