"""Wires the orchestrator onto the bus: settings → bus-backed ports → job manager → JOB_* endpoints and events."""

from __future__ import annotations

import sys
from pathlib import Path

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.service import run_service

from .ports import BusPorts
from .service import PROCESSES, JobManager
from .settings import OrchestratorSettings


def setup(bus: Bus, settings: OrchestratorSettings) -> JobManager:
    """Serve JOB_SUBMIT / JOB_CONTROL / JOB_LIST / JOB_EVENT_LOG, publish JOB_EVENTS, resume unfinished checkpoints."""
    jobs_dir = Path(settings.jobs_dir or Path(settings.data_dir) / "jobs")
    manager = JobManager(
        BusPorts(bus),
        lambda ev: bus.publish(keys.JOB_EVENTS.at(job_id=ev.job_id), ev),
        jobs_dir=jobs_dir,
        loop_defaults=settings.loop_defaults(),
        max_concurrent=settings.max_concurrent_jobs,
        scan_dirs=[jobs_dir, settings.data_dir],
    )
    bus.serve(keys.JOB_SUBMIT, manager.submit)
    bus.serve(keys.JOB_CONTROL, manager.control)
    bus.serve(keys.JOB_LIST, manager.list_jobs, inline=True)
    bus.serve(keys.JOB_EVENT_LOG, manager.events)
    if settings.resume_on_start:
        manager.resume_all()
    return manager


def main() -> int:
    """Run the orchestrator process until SIGTERM/SIGINT."""
    return run_service("orchestrator", OrchestratorSettings, setup, capabilities=list(PROCESSES))


if __name__ == "__main__":
    sys.exit(main())
