"""The `transformers` backend: a local image-text-to-text model directory (e.g. Qwen2.5-VL), loaded lazily on first task.

Generic AutoProcessor + AutoModelForImageTextToText with the same prompts as the `openai` backend;
the reply must be JSON that fits the task, else ModelOutputError. Nothing is downloaded: the
directory holds config, weights, processor and chat template. (Qwen2-VL-family processors also
need torchvision built for the installed torch.)
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt.core.errors import BackendUnavailable, ConfigError, ModelOutputError
from asbuilt.core.logging import get_logger
from asbuilt.core.messages.vlm import VlmAnswer, VlmTask, answer_from_output

from . import prompts

log = get_logger(__name__)


def _shrink(image: np.ndarray, max_side_px: int) -> np.ndarray:
    import cv2

    h, w = image.shape[:2]
    scale = max_side_px / max(h, w)
    if scale >= 1.0:
        return np.ascontiguousarray(image)
    return cv2.resize(np.ascontiguousarray(image), (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)


class TransformersBackend:
    """One local model, one generation at a time (a lock guards the model)."""

    def __init__(self, settings: Any) -> None:
        path = Path(settings.transformers_model_dir) if settings.transformers_model_dir else None
        if path is None:
            raise ConfigError("transformers backend: set ASBUILT_VLM_TRANSFORMERS_MODEL_DIR to a local model directory")
        if not (path / "config.json").is_file():
            raise ConfigError(f"transformers backend: {path} has no config.json; ASBUILT_VLM_TRANSFORMERS_MODEL_DIR must name a model directory")
        self.settings = settings
        self.path = path
        self.model = f"transformers:{path.name}"
        self._lock = threading.Lock()
        self._processor: Any = None
        self._net: Any = None
        self.last_output = ""

    def _load(self) -> tuple[Any, Any]:
        if self._net is None:
            os.environ.setdefault("HF_HUB_OFFLINE", "1")
            os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
            try:
                import torch  # noqa: F401
                from transformers import AutoModelForImageTextToText, AutoProcessor
            except ImportError as exc:
                raise BackendUnavailable(f"transformers backend needs the vlm_worker 'transformers' extra ({exc.name})") from exc
            start = time.monotonic()
            try:
                processor = AutoProcessor.from_pretrained(str(self.path), local_files_only=True)
                dtype = self.settings.transformers_dtype
                net = AutoModelForImageTextToText.from_pretrained(str(self.path), local_files_only=True, dtype=dtype)
            except (OSError, ValueError, KeyError) as exc:
                raise ConfigError(f"transformers backend: cannot load the model in {self.path}: {exc}") from exc
            net.to(self.settings.transformers_device).eval()
            self._processor, self._net = processor, net
            log.info("model loaded", extra={"fields": {"path": str(self.path), "s": round(time.monotonic() - start, 2)}})
        return self._processor, self._net

    def generate(self, prompt: prompts.Prompt, *, timeout_s: float | None = None) -> str:
        """The model's reply text (new tokens only, special tokens dropped) for one prompt."""
        import torch

        with self._lock:
            processor, net = self._load()
            messages: list[dict[str, Any]] = []
            if prompt.system:
                messages.append({"role": "system", "content": [{"type": "text", "text": prompt.system}]})
            user = [{"type": "image"} for _ in prompt.images] + [{"type": "text", "text": prompt.user}]
            messages.append({"role": "user", "content": user})
            text = processor.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)
            images = [_shrink(img, self.settings.max_image_side_px) for img in prompt.images]
            inputs = processor(text=[text], images=images or None, return_tensors="pt").to(self.settings.transformers_device)
            kwargs: dict[str, Any] = {"max_new_tokens": self.settings.max_new_tokens}
            if self.settings.temperature > 0:
                kwargs.update(do_sample=True, temperature=self.settings.temperature)
            else:
                kwargs.update(do_sample=False)
            if timeout_s is not None:
                kwargs["max_time"] = max(0.1, float(timeout_s))
            with torch.inference_mode():
                out = net.generate(**inputs, **kwargs)
            new = out[:, inputs["input_ids"].shape[1] :]
            reply = processor.batch_decode(new, skip_special_tokens=True)[0]
            self.last_output = reply
            return reply

    def answer(self, task: VlmTask, *, timeout_s: float | None = None) -> VlmAnswer:
        """Generate and parse; ModelOutputError when the reply is not JSON that fits the task."""
        reply = self.generate(prompts.build(task), timeout_s=timeout_s)
        try:
            return answer_from_output(task, prompts.parse_json_reply(reply), self.model)
        except ModelOutputError as exc:
            exc.detail.setdefault("output", reply[:500])
            raise

    def close(self) -> None:
        """Drop the model."""
        with self._lock:
            self._net = None
            self._processor = None
