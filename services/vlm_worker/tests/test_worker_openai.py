"""The `openai` backend against a local HTTP server that speaks the chat-completions wire format.

The server is a protocol fake: no language model can run on this machine, so the test scripts the
model's replies (valid JSON, malformed JSON, ids not asked for, 429 with Retry-After, 503) and checks
what the backend sends (prompt, inline PNG images, response_format json_schema) and how it reacts.
"""

from __future__ import annotations

import base64
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from asbuilt.core.errors import BackendUnavailable, ConfigError, DeadlineExceeded, ModelOutputError
from asbuilt.core.messages.vlm import LabelMasksTask, ParseInstructionTask, SelectPoseTask
from asbuilt.vlm_worker.openai_backend import OpenAIBackend, retry_after_s
from asbuilt.vlm_worker.settings import VlmWorkerSettings


class ChatServer:
    """Answers POST /v1/chat/completions with scripted (status, headers, content) replies, in order."""

    def __init__(self) -> None:
        self.script: list[tuple[int, dict[str, str], str | dict]] = []
        self.requests: list[dict] = []
        self.times: list[float] = []
        self.headers: list[dict[str, str]] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:
                pass

            def do_POST(self) -> None:
                n = int(self.headers.get("content-length", 0))
                outer.requests.append(json.loads(self.rfile.read(n)))
                outer.times.append(time.monotonic())
                outer.headers.append(dict(self.headers))
                if self.path != "/v1/chat/completions":
                    status, headers, content = 404, {}, {"error": {"message": "no such route"}}
                else:
                    status, headers, content = outer.script.pop(0)
                if isinstance(content, str):
                    body = {
                        "id": "chatcmpl-1", "object": "chat.completion", "model": "qwen2.5-vl",
                        "choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": content}}],
                    }
                else:
                    body = content
                data = json.dumps(body).encode()
                self.send_response(status)
                self.send_header("content-type", "application/json")
                self.send_header("content-length", str(len(data)))
                for k, v in headers.items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def server():
    s = ChatServer()
    yield s
    s.close()


def _backend(server, **kw) -> OpenAIBackend:
    settings = VlmWorkerSettings(
        backend="openai", openai_base_url=server.url, openai_model="qwen2.5-vl", openai_api_key="sk-test",
        openai_backoff_s=0.05, openai_max_retries=kw.pop("retries", 3), **kw,
    )
    return OpenAIBackend(settings)


IMG = np.zeros((30, 40, 3), np.uint8)
IMG[5:15, 5:25] = (255, 0, 0)
LABEL_TASK = LabelMasksTask(image=IMG, mask_ids=[1, 2], vocabulary=["door", "pipe"], features={1: {"extent": [2.1, 0.9, 0.01], "touches_floor": True}})


def test_label_masks_request_carries_prompt_image_and_schema(server):
    server.script.append((200, {}, json.dumps({"labels": [{"mask_id": 1, "label": "door", "probability": 0.93}, {"mask_id": 2, "label": "unknown", "probability": 0.4}]})))
    backend = _backend(server)
    ans = backend.answer(LABEL_TASK)
    assert [(lab.mask_id, lab.label, lab.probability) for lab in ans.labels] == [(1, "door", 0.93), (2, "unknown", 0.4)]
    assert ans.model == "openai:qwen2.5-vl"
    body = server.requests[0]
    assert server.headers[0]["Authorization"] == "Bearer sk-test"
    assert body["model"] == "qwen2.5-vl" and body["temperature"] == 0.0
    schema = body["response_format"]["json_schema"]["schema"]
    assert body["response_format"]["type"] == "json_schema"
    assert schema["properties"]["labels"]["items"]["properties"]["mask_id"]["enum"] == [1, 2]
    assert schema["properties"]["labels"]["items"]["properties"]["label"]["enum"] == ["door", "pipe", "unknown"]
    user = body["messages"][-1]["content"]
    text = user[0]["text"]
    assert "1, 2" in text and "door, pipe, unknown" in text and "mask 1:" in text and "set-of-marks" in body["messages"][0]["content"]
    url = user[1]["image_url"]["url"]
    assert url.startswith("data:image/png;base64,")
    png = cv2.imdecode(np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(cv2.cvtColor(png, cv2.COLOR_BGR2RGB), IMG)
    backend.close()


def test_pose_and_parse_prompts_follow_the_seeds(server):
    server.script.append((200, {}, '```json\n{"selected_id": 5}\n```'))
    backend = _backend(server)
    task = SelectPoseTask(floorplan=IMG, view=IMG, candidate_ids=[3, 5], color_map={"kitchen": "Green", "door": "Olive Green"})
    assert backend.answer(task).selected_id == 5
    text = server.requests[0]["messages"][-1]["content"][0]["text"]
    assert "A colored floorplan with candidate camera poses marked by arrows and numbered IDs." in text
    assert "kitchen: Green" in text and 'containing only the key "selected_id"' in text
    assert len(server.requests[0]["messages"][-1]["content"]) == 3
    parsed = {
        "prompt": "Open the door", "space": "", "task_solving_sequence": ["grasp the handle", "pull"], "location_context": "false",
        "spatial_relation": [], "referent_object_hierarchy": [], "acted_on_object": "handle", "acted_on_object_hierarchy": ["door", "handle"],
    }
    server.script.append((200, {}, json.dumps(parsed)))
    ans = backend.answer(ParseInstructionTask(text="Open the door"))
    assert ans.parsed["acted_on_object"] == "handle" and ans.parsed["action"] == ""
    msgs = server.requests[1]["messages"]
    assert msgs[0]["role"] == "system" and "generates JSON instructions for a robot" in msgs[0]["content"]
    assert msgs[1]["content"].startswith("How do I open the door?")
    backend.close()


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("The first mask is a door.", "not valid JSON"),
        ('{"labels": [{"mask_id": 1, "label": "door", "probability": 0.9}, {"mask_id": 3, "label": "pipe", "probability": 0.9}]}', "not asked for"),
        ('{"labels": [{"mask_id": 1, "label": "door", "probability": 0.9}, {"mask_id": 2, "label": "valve", "probability": 0.9}]}', "outside the vocabulary"),
        ('{"labels": "door"}', "does not fit"),
    ],
)
def test_malformed_model_output_is_a_model_output_error(server, content, match):
    server.script.append((200, {}, content))
    with pytest.raises(ModelOutputError, match=match):
        _backend(server).answer(LABEL_TASK)
    assert len(server.requests) == 1


def test_429_with_retry_after_is_honoured_then_answered(server):
    server.script += [
        (429, {"Retry-After": "1.0"}, {"error": {"message": "rate limited"}}),
        (503, {}, {"error": {"message": "loading"}}),
        (200, {}, '{"selected_id": 3}'),
    ]
    task = SelectPoseTask(floorplan=IMG, view=IMG, candidate_ids=[3, 5])
    assert _backend(server).answer(task).selected_id == 3
    assert len(server.requests) == 3
    assert server.times[1] - server.times[0] >= 0.95, "Retry-After is honoured"
    assert server.times[2] - server.times[1] < 0.8, "a 503 without Retry-After backs off briefly (<= 0.1 s here)"


def test_persistent_overload_and_deadline_and_config_errors(server):
    task = SelectPoseTask(floorplan=IMG, view=IMG, candidate_ids=[3, 5])
    server.script += [(503, {}, {"error": {}})] * 3
    with pytest.raises(BackendUnavailable, match="HTTP 503 after 3 attempts"):
        _backend(server, retries=2).answer(task)
    server.script.append((429, {"Retry-After": "30"}, {"error": {}}))
    start = time.monotonic()
    with pytest.raises(DeadlineExceeded, match="deadline"):
        _backend(server).answer(task, timeout_s=1.0)
    assert time.monotonic() - start < 1.0
    server.script.append((401, {}, {"error": {"message": "bad key"}}))
    with pytest.raises(ConfigError, match="API_KEY"):
        _backend(server).answer(task)
    with pytest.raises(ConfigError, match="BASE_URL"):
        OpenAIBackend(VlmWorkerSettings(backend="openai", openai_model="m"))


def test_retry_after_forms():
    assert retry_after_s("2") == 2.0
    assert retry_after_s(None) is None and retry_after_s("soon") is None
    assert 0.0 <= retry_after_s(time.strftime("%a, %d %b %Y %H:%M:%S GMT", time.gmtime(time.time() + 5))) <= 5.5
