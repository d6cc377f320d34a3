"""The worker as its own process: serves its instance key and health, answers typed errors, refuses bad settings."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.errors import InputError
from asbuilt.core.messages.jobs import Empty
from asbuilt.core.messages.vlm import LabelMasksTask, VlmRequest


def test_worker_process_answers_on_its_own_key(zenoh_router):
    env = {**os.environ, "ASBUILT_INSTANCE_ID": "vlmw-solo", "ASBUILT_VLM_EMBEDDINGS": "off", "ASBUILT_LOG_LEVEL": "WARNING"}
    proc = subprocess.Popen([sys.executable, "-m", "asbuilt.vlm_worker"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    bus = Bus("test-caller")
    try:
        deadline = time.monotonic() + 20
        while "vlmw-solo" not in bus.alive("vlm_worker").get("vlm_worker", []):
            assert time.monotonic() < deadline and proc.poll() is None, "worker did not come up"
            time.sleep(0.05)
        health = bus.request(keys.INSTANCE_HEALTH.at(service="vlm_worker", instance="vlmw-solo"), Empty(), timeout_s=5)
        assert health.backend == "heuristic" and "label_masks" in health.capabilities
        features = {3: {"extent": [2.1, 0.9, 0.01], "normal": [0.0, 1.0, 0.0], "planarity": 0.99, "vertical_span_m": 2.1,
                        "horizontal_span_m": 0.9, "height_above_floor_m": 0.0, "top_above_floor_m": 2.1, "below_ceiling_m": 0.9}}
        task = LabelMasksTask(image=np.zeros((8, 8, 3), np.uint8), mask_ids=[3], vocabulary=["door", "wall"], features=features)
        endpoint = keys.VLM_WORKER_TASK.at(instance="vlmw-solo")
        resp = bus.request(endpoint, VlmRequest(task=task, task_id="x"), timeout_s=5)
        assert resp.worker == "vlmw-solo" and resp.task_id == "x"
        assert resp.answer.labels[0].label == "door" and resp.answer.labels[0].probability >= 0.9
        assert resp.answer.model == "heuristic (no language model)"
        with pytest.raises(InputError, match="no mask_ids"):
            bus.request(endpoint, VlmRequest(task=task.model_copy(update={"mask_ids": []})), timeout_s=5)
    finally:
        bus.close()
        proc.terminate()
        proc.wait(10)


def test_worker_refuses_to_start_without_its_backend_settings(zenoh_router):
    env = {**os.environ, "ASBUILT_VLM_BACKEND": "openai", "ASBUILT_VLM_OPENAI_BASE_URL": ""}
    out = subprocess.run([sys.executable, "-m", "asbuilt.vlm_worker"], env=env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 2 and "ASBUILT_VLM_OPENAI_BASE_URL" in out.stderr
    env = {**os.environ, "ASBUILT_VLM_BACKEND": "gpt"}
    out = subprocess.run([sys.executable, "-m", "asbuilt.vlm_worker"], env=env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 2 and "unknown vlm backend 'gpt'" in out.stderr


