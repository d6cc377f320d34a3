"""One worker's task handling: validate the task, ask the backend, check the answer against the task."""

from __future__ import annotations

import time

from asbuilt.core.logging import get_logger
from asbuilt.core.messages.vlm import VlmRequest, VlmResponse, check_answer, validate_task

from .backend import VlmBackend

log = get_logger(__name__)


class Worker:
    """Turns a VlmRequest into a VlmResponse with `backend`; errors are typed (InputError, ModelOutputError, ...)."""

    def __init__(self, backend: VlmBackend, instance: str) -> None:
        self.backend = backend
        self.instance = instance
        self.answered = 0

    def handle(self, req: VlmRequest) -> VlmResponse:
        """Answer one request within its deadline."""
        start = time.monotonic()
        validate_task(req.task)
        answer = self.backend.answer(req.task, timeout_s=req.deadline_s)
        check_answer(req.task, answer)
        self.answered += 1
        log.debug("answered", extra={"fields": {"task_id": req.task_id, "kind": req.task.kind, "s": round(time.monotonic() - start, 4)}})
        return VlmResponse(task_id=req.task_id, answer=answer, worker=self.instance)

    def close(self) -> None:
        """Release the backend."""
        self.backend.close()
