"""Wiring of the vlm_worker service: settings -> backend -> VLM_WORKER_TASK.at(instance=<this instance>)."""

from __future__ import annotations

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.service import run_service

from .backend import BACKENDS
from .settings import VlmWorkerSettings
from .worker import Worker


def setup(bus: Bus, settings: VlmWorkerSettings) -> Worker:
    """Build the backend and serve this instance's task key; the broker finds it by its liveliness token."""
    worker = Worker(BACKENDS.create(settings.backend, settings=settings), bus.instance)
    bus.serve(keys.VLM_WORKER_TASK.at(instance=bus.instance), worker.handle)
    return worker


def main() -> int:
    """Run one worker instance until stopped."""
    return run_service(
        "vlm_worker",
        VlmWorkerSettings,
        setup,
        backend=lambda s: s.backend,
        capabilities=["label_masks", "verify", "select_pose", "parse_instruction", "infer_targets"],
    )
