"""The backend contract of the VLM worker and the registry that imports only the chosen backend."""

from __future__ import annotations

from typing import Protocol

from asbuilt.core.messages.vlm import VlmAnswer, VlmTask
from asbuilt.core.registry import Registry


class VlmBackend(Protocol):
    """Answers one typed task; `model` names what answered (it goes into every answer's `model`)."""

    model: str

    def answer(self, task: VlmTask, *, timeout_s: float | None = None) -> VlmAnswer:
        """The typed answer to `task`; raises ModelOutputError for output that does not fit, never guesses."""
        ...

    def close(self) -> None:
        """Release clients, models and threads."""
        ...


BACKENDS: Registry[VlmBackend] = Registry(
    "vlm",
    {
        "heuristic": "asbuilt.vlm_worker.heuristic:HeuristicBackend",
        "openai": "asbuilt.vlm_worker.openai_backend:OpenAIBackend",
        "transformers": "asbuilt.vlm_worker.transformers_backend:TransformersBackend",
        "sleep": "asbuilt.vlm_worker.sleep_backend:SleepBackend",
    },
)
"""Each factory takes `settings=VlmWorkerSettings`."""
