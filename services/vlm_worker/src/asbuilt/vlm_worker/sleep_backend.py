"""The `sleep` backend, a benchmark stand-in: waits a fixed time per task, then answers with the heuristic rules."""

from __future__ import annotations

import time
from typing import Any

from asbuilt.core.messages.vlm import VlmAnswer, VlmTask

from .heuristic import HeuristicBackend


class SleepBackend:
    """Takes `settings.sleep_s` seconds per task (like a model server of fixed latency); for benchmarks only."""

    def __init__(self, settings: Any = None, *, sleep_s: float | None = None) -> None:
        self.sleep_s = float(sleep_s if sleep_s is not None else getattr(settings, "sleep_s", 0.2))
        self._rules = HeuristicBackend(embeddings="off")
        self.model = f"sleep {self.sleep_s * 1000:g} ms benchmark stand-in; {self._rules.model}"

    def answer(self, task: VlmTask, *, timeout_s: float | None = None) -> VlmAnswer:
        """Sleep, then answer with the rules (the answer's `model` names the stand-in)."""
        if self.sleep_s > 0:
            time.sleep(self.sleep_s)
        return self._rules.answer(task).model_copy(update={"model": self.model})

    def close(self) -> None:
        """Nothing to release."""
