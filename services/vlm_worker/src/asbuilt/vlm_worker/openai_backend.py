"""The `openai` backend: any OpenAI-compatible chat-completions endpoint (vLLM, Ollama, OpenAI) over httpx.

Images go inline as base64 PNG data URLs; structured output through `response_format` json_schema;
429 / 5xx / connection failures are retried with exponential backoff (Retry-After honoured);
a reply that is not JSON or does not fit the task is a ModelOutputError, never a guess.
"""

from __future__ import annotations

import base64
import random
import time
from email.utils import parsedate_to_datetime
from typing import Any

import httpx

from asbuilt.core.errors import BackendUnavailable, ConfigError, DeadlineExceeded, InputError, ModelOutputError
from asbuilt.core.logging import get_logger
from asbuilt.core.messages.vlm import VlmAnswer, VlmTask, answer_from_output, output_schema

from . import prompts

log = get_logger(__name__)
RETRY_STATUS = {408, 409, 425, 429, 500, 502, 503, 504}


def retry_after_s(value: str | None) -> float | None:
    """Seconds to wait from a Retry-After header (delta-seconds or HTTP date), or None."""
    if not value:
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        return max(0.0, parsedate_to_datetime(value).timestamp() - time.time())
    except (TypeError, ValueError):
        return None


def data_url(image: Any, max_side_px: int) -> str:
    """A data:image/png;base64 URL of an (H, W, 3) uint8 RGB image."""
    return "data:image/png;base64," + base64.b64encode(prompts.png_bytes(image, max_side_px)).decode("ascii")


class OpenAIBackend:
    """Chat completions against `settings.openai_base_url` with `settings.openai_model`."""

    def __init__(self, settings: Any, *, transport: httpx.BaseTransport | None = None) -> None:
        if not settings.openai_base_url:
            raise ConfigError("openai backend: set ASBUILT_VLM_OPENAI_BASE_URL (e.g. http://127.0.0.1:8000/v1)")
        if not settings.openai_model:
            raise ConfigError("openai backend: set ASBUILT_VLM_OPENAI_MODEL (the served model name)")
        self.settings = settings
        self.model = f"openai:{settings.openai_model}"
        headers = {"Content-Type": "application/json"}
        key = settings.openai_api_key.get_secret_value() if hasattr(settings.openai_api_key, "get_secret_value") else str(settings.openai_api_key)
        if key:
            headers["Authorization"] = f"Bearer {key}"
        self._client = httpx.Client(
            base_url=settings.openai_base_url.rstrip("/") + "/",
            headers=headers,
            timeout=httpx.Timeout(settings.openai_timeout_s, connect=min(10.0, settings.openai_timeout_s)),
            transport=transport,
        )

    def request_body(self, task: VlmTask) -> dict[str, Any]:
        """The chat-completions JSON body for one task."""
        p = prompts.build(task)
        content: list[dict[str, Any]] = [{"type": "text", "text": p.user}]
        for img in p.images:
            content.append({"type": "image_url", "image_url": {"url": data_url(img, self.settings.max_image_side_px)}})
        messages: list[dict[str, Any]] = []
        if p.system:
            messages.append({"role": "system", "content": p.system})
        messages.append({"role": "user", "content": content if p.images else p.user})
        body: dict[str, Any] = {
            "model": self.settings.openai_model,
            "messages": messages,
            "temperature": self.settings.temperature,
            "max_tokens": self.settings.max_new_tokens,
        }
        if self.settings.openai_structured_output:
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": f"{task.kind}_answer", "schema": output_schema(task), "strict": False},
            }
        return body

    def _post(self, body: dict[str, Any], deadline: float) -> dict[str, Any]:
        s = self.settings
        attempt = 0
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DeadlineExceeded(f"openai backend: no answer from {s.openai_base_url} before the task deadline")
            wait: float | None = None
            try:
                resp = self._client.post("chat/completions", json=body, timeout=min(s.openai_timeout_s, remaining))
            except httpx.TimeoutException as exc:
                problem: str = f"timed out ({type(exc).__name__})"
            except httpx.TransportError as exc:
                problem = f"unreachable ({exc})"
            else:
                if resp.status_code == 200:
                    try:
                        return resp.json()
                    except ValueError as exc:
                        raise ModelOutputError(f"openai backend: response body is not JSON: {resp.text[:200]!r}") from exc
                if resp.status_code not in RETRY_STATUS:
                    text = resp.text[:300]
                    if resp.status_code in (401, 403):
                        raise ConfigError(f"openai backend: {resp.status_code} from {s.openai_base_url}; check ASBUILT_VLM_OPENAI_API_KEY ({text})")
                    if resp.status_code == 404:
                        raise ConfigError(f"openai backend: 404 from {s.openai_base_url}; check the base URL and ASBUILT_VLM_OPENAI_MODEL ({text})")
                    raise InputError(f"openai backend: the server refused the request with {resp.status_code}: {text}")
                problem = f"HTTP {resp.status_code}"
                wait = retry_after_s(resp.headers.get("retry-after"))
            if attempt >= s.openai_max_retries:
                raise BackendUnavailable(f"openai backend: {s.openai_base_url} {problem} after {attempt + 1} attempts")
            if wait is None:
                wait = min(s.openai_max_backoff_s, s.openai_backoff_s * (2**attempt)) * (0.5 + random.random() / 2)
            if time.monotonic() + wait >= deadline:
                raise DeadlineExceeded(f"openai backend: {problem}; retrying after {wait:.1f} s would pass the task deadline")
            log.warning("openai backend: %s; retry %d in %.2f s", problem, attempt + 1, wait)
            time.sleep(wait)
            attempt += 1

    def answer(self, task: VlmTask, *, timeout_s: float | None = None) -> VlmAnswer:
        """Ask the model; the typed answer, or ModelOutputError for output that does not fit the task."""
        deadline = time.monotonic() + (timeout_s if timeout_s is not None else self.settings.openai_timeout_s * (self.settings.openai_max_retries + 1))
        reply = self._post(self.request_body(task), deadline)
        try:
            choice = reply["choices"][0]
            text = choice["message"].get("content")
        except (KeyError, IndexError, TypeError, AttributeError) as exc:
            raise ModelOutputError(f"openai backend: reply has no choices[0].message.content: {str(reply)[:200]}") from exc
        if isinstance(text, list):
            text = "".join(part.get("text", "") for part in text if isinstance(part, dict))
        if choice.get("finish_reason") == "length":
            raise ModelOutputError(f"{task.kind}: model output was cut at max_tokens={self.settings.max_new_tokens}", detail={"output": str(text)[:500]})
        return answer_from_output(task, prompts.parse_json_reply(text), self.model)

    def close(self) -> None:
        """Close the HTTP client."""
        self._client.close()
